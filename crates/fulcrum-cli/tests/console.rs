//! `fulcrum console`'s server, as a page meets it: a real process on loopback, real WebSockets.
//! The page itself is tested in a browser (`console/tests`); here a stand-in page folder is served.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// A console process, stopped when dropped.
struct Console {
    child: Child,
    url: String,
    port: u16,
    token: Option<String>,
}

impl Drop for Console {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A page folder of two files: the server's tests need no built page.
fn web(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fulcrum-console-web-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("index.html"), "<!doctype html><title>stand-in</title>").unwrap();
    std::fs::write(dir.join("app.js"), "// stand-in\n").unwrap();
    dir
}

fn console(bind: &str, tag: &str) -> Console {
    let web = web(tag);
    let mut child = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["console", "--port", "0", "--json", "--duration", "120", "--bind", bind, "--web"])
        .arg(&web)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("fulcrum console starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
    Console {
        child,
        url: v["url"].as_str().unwrap().to_string(),
        port: v["port"].as_u64().unwrap() as u16,
        token: v["token"].as_str().map(String::from),
    }
}

/// One HTTP/1.1 GET on loopback: the status line and the headers and body.
fn get(port: u16, path: &str, headers: &str) -> (u16, String) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n{headers}\r\n").unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    let status = out.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, out)
}

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn open(port: u16, query: &str) -> Result<Socket, tungstenite::Error> {
    let req = format!("ws://127.0.0.1:{port}/ws{query}").into_client_request().unwrap();
    tokio_tungstenite::connect_async(req).await.map(|(s, _)| s)
}

/// The next message of a type, within a deadline.
async fn next_of(s: &mut Socket, kind: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let m = tokio::time::timeout(left, s.next())
            .await
            .unwrap_or_else(|_| panic!("no `{kind}` message within 10 s"))
            .expect("the connection stays open")
            .expect("a message");
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["type"] == kind {
                return v;
            }
        }
    }
}

/// The first state frame whose counts satisfy `ok`.
async fn stats_until(s: &mut Socket, ok: impl Fn(&Value) -> bool) -> Value {
    loop {
        let f = next_of(s, "state").await;
        if ok(&f["stats"]) {
            return f;
        }
    }
}

async fn send(s: &mut Socket, text: &str) {
    s.send(Message::Text(text.into())).await.unwrap();
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

#[test]
fn malformed_and_oversized_messages_are_refused_and_counted_never_acted_on() {
    let c = console("127.0.0.1", "malformed");
    assert!(c.token.is_none() && c.url.starts_with("http://127.0.0.1:"), "{}", c.url);
    runtime().block_on(async {
        let mut s = open(c.port, "").await.unwrap();
        assert_eq!(next_of(&mut s, "hello").await["role"], "operator");
        for bad in [
            "not json",
            "{}",
            r#"{"op":"launch"}"#,
            r#"{"op":"move","v":[1,0,0]}"#,
            r#"{"op":"grip","value":-1}"#,
            r#"{"op":"scale","value":"big"}"#,
        ] {
            send(&mut s, bad).await;
            let e = next_of(&mut s, "error").await;
            assert!(!e["message"].as_str().unwrap().is_empty(), "{bad}: {e}");
        }
        let e = {
            send(&mut s, r#"{"op":"move","v":[0.3,0,0]}"#).await;
            next_of(&mut s, "error").await
        };
        assert!(e["message"].as_str().unwrap().contains("move.v"), "{e}");
        s.send(Message::Binary(vec![1, 2, 3].into())).await.unwrap();
        next_of(&mut s, "error").await;
        // Too long for a request, short enough for the connection: refused, the page stays.
        send(&mut s, &format!(r#"{{"op":"ping","id":1,"pad":"{}"}}"#, "x".repeat(5000))).await;
        assert!(next_of(&mut s, "error").await["message"].as_str().unwrap().contains("at most 4096"));
        let f = stats_until(&mut s, |st| st["malformed"] == 8 && st["oversized"] == 1).await;
        assert_eq!(f["stats"]["accepted"], 0, "{f}");
        assert_eq!(f["state"], "DISABLED");
        // Beyond the connection's own bound: that page is closed; another page sees it counted.
        let mut other = open(c.port, "").await.unwrap();
        s.send(Message::Text("y".repeat(70_000).into())).await.ok();
        let closed = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                match s.next().await {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                    _ => {}
                }
            }
        })
        .await;
        assert!(closed.is_ok(), "the oversized page was not closed");
        stats_until(&mut other, |st| st["oversized"] == 2).await;
        // And the console still serves: a ping is answered.
        send(&mut other, r#"{"op":"ping","id":7}"#).await;
        assert_eq!(next_of(&mut other, "pong").await["id"], 7);
    });
}

#[test]
fn the_first_page_commands_the_second_observes_and_any_page_may_stop_the_slave() {
    let c = console("127.0.0.1", "roles");
    runtime().block_on(async {
        let mut operator = open(c.port, "").await.unwrap();
        assert_eq!(next_of(&mut operator, "hello").await["role"], "operator");
        let mut observer = open(c.port, "").await.unwrap();
        let hello = next_of(&mut observer, "hello").await;
        assert_eq!(hello["role"], "observer");
        assert_eq!(hello["joints"][0], "l0");
        send(&mut observer, r#"{"op":"enable"}"#).await;
        assert!(next_of(&mut observer, "refused").await["message"].as_str().unwrap().contains("observes"));
        send(&mut operator, r#"{"op":"enable"}"#).await;
        let enabled = loop {
            let f = next_of(&mut observer, "state").await;
            if f["state"] == "ENABLED" {
                break f;
            }
        };
        assert_eq!(enabled["stats"]["refused"], 1, "{enabled}");
        assert_eq!(enabled["clients"], 2);
        // The observer's emergency stop cuts the power within a cycle of its arrival.
        send(&mut observer, r#"{"op":"stop"}"#).await;
        let stopped = loop {
            let f = next_of(&mut operator, "state").await;
            if f["state"] == "FAULT" {
                break f;
            }
        };
        assert_eq!(stopped["powered"], false, "{stopped}");
        assert!(stopped["stop"]["cycles_after_arrival"].as_u64().unwrap() <= 1, "{stopped}");
        assert!(stopped["safety"].as_array().unwrap().iter().any(|e| e["check"] == "emergency_stop"), "{stopped}");
        // The operator leaves: the next page to connect commands (once the server has seen the
        // first one go).
        drop(operator);
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut next = loop {
            let mut page = open(c.port, "").await.unwrap();
            if next_of(&mut page, "hello").await["role"] == "operator" {
                break page;
            }
            assert!(Instant::now() < deadline, "no page became the operator after the first left");
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        send(&mut next, r#"{"op":"restart"}"#).await;
        let fresh = loop {
            let f = next_of(&mut next, "state").await;
            if f["session"] == 2 {
                break f;
            }
        };
        assert_eq!(fresh["state"], "DISABLED");
    });
}

#[test]
fn beyond_loopback_nothing_is_served_without_the_token() {
    let c = console("0.0.0.0", "token");
    let token = c.token.clone().expect("a token is printed when bound beyond loopback");
    assert!(c.url.ends_with(&format!("?token={token}")), "{}", c.url);
    let (status, body) = get(c.port, "/", "");
    assert_eq!(status, 401);
    assert!(body.contains("access token") && !body.contains("stand-in"), "{body}");
    assert_eq!(get(c.port, "/app.js", "").0, 401);
    assert_eq!(get(c.port, "/?token=wrong", "").0, 401);
    assert_eq!(get(c.port, "/", "Cookie: fulcrum_token=wrong\r\n").0, 401);
    let (status, body) = get(c.port, &format!("/?token={token}"), "");
    assert_eq!(status, 200, "{body}");
    assert!(body.contains("stand-in") && body.contains(&format!("fulcrum_token={token}")), "{body}");
    assert_eq!(get(c.port, "/app.js", &format!("Cookie: fulcrum_token={token}\r\n")).0, 200);
    runtime().block_on(async {
        assert!(open(c.port, "").await.is_err(), "a WebSocket without the token opened");
        assert!(open(c.port, "?token=nope").await.is_err());
        let mut s = open(c.port, &format!("?token={token}")).await.expect("the token opens the WebSocket");
        assert_eq!(next_of(&mut s, "hello").await["role"], "operator");
        let f = stats_until(&mut s, |st| st["refused"].as_u64() >= Some(3)).await;
        assert_eq!(f["stats"]["accepted"], 0);
    });
}

#[test]
fn a_page_of_another_site_cannot_open_the_console() {
    let c = console("127.0.0.1", "origin");
    runtime().block_on(async {
        let mut req = format!("ws://127.0.0.1:{}/ws", c.port).into_client_request().unwrap();
        req.headers_mut().insert("Origin", "http://attacker.example".parse().unwrap());
        assert!(tokio_tungstenite::connect_async(req).await.is_err());
        let mut req = format!("ws://127.0.0.1:{}/ws", c.port).into_client_request().unwrap();
        req.headers_mut().insert("Origin", format!("http://127.0.0.1:{}", c.port).parse().unwrap());
        assert!(tokio_tungstenite::connect_async(req).await.is_ok());
    });
}

#[test]
fn the_console_refuses_a_missing_page_and_a_bad_duration_by_name() {
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["console", "--port", "0", "--web", "/nonexistent-console-dir"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent-console-dir") && err.contains("npm --prefix console"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["console", "--port", "0", "--duration=-1", "--web"])
        .arg(web("duration"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--duration -1"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// The first state frame that satisfies `ok`.
async fn state_until(s: &mut Socket, what: &str, ok: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let f = next_of(s, "state").await;
        if ok(&f) {
            return f;
        }
        assert!(Instant::now() < deadline, "{what}: not within 30 s; last {f}");
    }
}

#[test]
fn the_console_drives_a_slave_process_over_zenoh_and_its_stop_crosses_the_link() {
    let dir = std::env::temp_dir().join(format!("fulcrum-console-remote-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let secret = dir.join("secret");
    let out =
        Command::new(env!("CARGO_BIN_EXE_fulcrum")).args(["link", "pair", "--out"]).arg(&secret).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut slave = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["slave", "--listen", &endpoint, "--duration", "90", "--secret"])
        .arg(&secret)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(slave.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("waiting for the master") {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "the slave ended before it listened");
    }
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    let web = web("remote");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["console", "--port", "0", "--json", "--duration", "90", "--slave", &endpoint, "--secret"])
        .arg(&secret)
        .arg("--web")
        .arg(&web)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    let v: Value = serde_json::from_str(&first).unwrap_or_else(|e| panic!("{e}: {first}"));
    let c = Console {
        child,
        url: v["url"].as_str().unwrap().into(),
        port: v["port"].as_u64().unwrap() as u16,
        token: None,
    };
    runtime().block_on(async {
        let mut s = open(c.port, "").await.unwrap();
        assert_eq!(next_of(&mut s, "hello").await["role"], "operator");
        // The slave's own feedback: its state, homed, engaged, as it reports them.
        send(&mut s, r#"{"op":"enable"}"#).await;
        send(&mut s, r#"{"op":"home"}"#).await;
        // A loaded machine can hold a process back past the link's pause bound: the slave pauses,
        // as it must, and the operator resumes and homes again (once a pause).
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut was_paused = false;
        loop {
            let f = next_of(&mut s, "state").await;
            if f["state"] == "ENABLED" && f["homed"] == true && f["busy"] == false {
                break;
            }
            if f["state"] == "PAUSED" && !was_paused {
                send(&mut s, r#"{"op":"resume"}"#).await;
                send(&mut s, r#"{"op":"home"}"#).await;
            }
            was_paused = f["state"] == "PAUSED";
            assert!(Instant::now() < deadline, "enabled and homed: not within 30 s; last {f}");
        }
        send(&mut s, r#"{"op":"engage"}"#).await;
        let engaged = state_until(&mut s, "engaged", |f| f["engaged"] == true).await;
        let tip = |f: &Value| [0, 1, 2].map(|k| f["tip"][k].as_f64().unwrap());
        let before = tip(&engaged);
        let end = Instant::now() + Duration::from_millis(1500);
        while Instant::now() < end {
            send(&mut s, r#"{"op":"move","v":[0,0.03,0],"w":[0,0,0]}"#).await;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let moved = state_until(&mut s, "moved", |f| {
            let t = tip(f);
            (0..3).map(|k| (t[k] - before[k]).powi(2)).sum::<f64>().sqrt() > 5e-3
        })
        .await;
        assert!(moved["link_rtt_ms"].as_f64().is_some(), "{moved}");
        // The stop crosses the link as a request and faults the slave; its power is cut.
        send(&mut s, r#"{"op":"stop"}"#).await;
        let stopped = state_until(&mut s, "stopped", |f| f["state"] == "FAULT").await;
        assert_eq!(stopped["powered"], false);
        assert_eq!(stopped["engaged"], false);
    });
    drop(c);
    let _ = slave.kill();
    let _ = slave.wait();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_setup_s_log_is_played_back_by_arm_and_an_unknown_arm_is_refused_naming_the_arms() {
    let dir = std::env::temp_dir().join(format!("fulcrum-console-setup-log-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["sim", "--setup", "bimanual", "--scenario", "bimanual-suturing", "--duration", "0.5", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = dir.join("run.mcap");
    let run = |arm: &str| {
        Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args(["console", "--port", "0", "--json", "--duration", "0.3", "--arm", arm, "--replay"])
            .arg(&log)
            .arg("--web")
            .arg(web("setup-log"))
            .output()
            .unwrap()
    };
    let bad = run("arm9");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("the log holds the arms arm1, arm2") && err.contains("--arm"), "{err}");
    let good = run("arm2");
    assert!(good.status.success(), "{}", String::from_utf8_lossy(&good.stderr));
    let summary: Value = serde_json::from_str(String::from_utf8_lossy(&good.stdout).lines().last().unwrap()).unwrap();
    assert!(summary["cycles"].as_u64().unwrap() > 0, "{summary}");
    std::fs::remove_dir_all(&dir).ok();
}
