//! The two sides as two real processes (`fulcrum slave`, `fulcrum master`) over a real Zenoh
//! session on loopback, with a third process (this test) on the network where an attack needs
//! one.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

/// A folder of its own for a test, with a pairing secret in it.
struct Dir(PathBuf);

impl Dir {
    fn new(name: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "fulcrum-remote-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args(["link", "pair", "--out"])
            .arg(d.join("secret"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        Self(d)
    }

    fn secret(&self) -> PathBuf {
        self.0.join("secret")
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A free TCP port on loopback.
fn port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A running side, its standard error read line by line as it comes.
struct Side {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

fn start(args: &[&str], secret: &Path) -> Side {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(args)
        .arg("--secret")
        .arg(secret)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    Side { child, lines, seen: Vec::new() }
}

impl Side {
    /// Waits for a line of standard error containing `text`.
    fn wait_for(&mut self, text: &str, within: Duration) {
        let end = Instant::now() + within;
        while !self.seen.iter().any(|l| l.contains(text)) {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => self.seen.push(l),
                Err(_) => panic!("no `{text}` within {within:?}; saw {:?}", self.seen),
            }
        }
    }

    fn signal(&self, s: Signal) {
        kill(Pid::from_raw(self.child.id() as i32), s).unwrap();
    }

    /// Its JSON report, once it has ended, and every line of its standard error.
    fn report(mut self) -> (Value, Vec<String>) {
        let mut out = String::new();
        std::io::Read::read_to_string(self.child.stdout.as_mut().unwrap(), &mut out).unwrap();
        let status = self.child.wait().unwrap();
        // The reader thread ends with the process's standard error.
        self.seen.extend(self.lines.iter());
        assert!(status.success(), "{status}: {:?}", self.seen);
        (serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out:?}")), self.seen)
    }
}

fn slave(endpoint: &str, dir: &Dir, extra: &[&str]) -> Side {
    let mut args = vec!["slave", "--listen", endpoint];
    args.extend_from_slice(extra);
    let mut s = start(&args, &dir.secret());
    s.wait_for("waiting for the master", Duration::from_secs(20));
    s
}

fn master(endpoint: &str, dir: &Dir, extra: &[&str]) -> Side {
    let mut args = vec!["master", "--connect", endpoint];
    args.extend_from_slice(extra);
    start(&args, &dir.secret())
}

fn n(v: &Value, path: &str) -> f64 {
    path.split('.').fold(v, |v, k| &v[k]).as_f64().unwrap_or_else(|| panic!("{path} in {v}"))
}

#[test]
fn commands_and_feedback_flow_and_the_master_shows_the_slave_s_state() {
    let dir = Dir::new("flow");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "6"]);
    let mut m = master(&ep, &dir, &["--duration", "4"]);
    m.wait_for("slave Enabled, homed, teleoperation engaged", Duration::from_secs(10));
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    // The master sent a command every cycle and heard the slave's feedback as often.
    let cycles = n(&mr, "cycles");
    assert!(cycles >= 3900.0, "{mr}");
    assert_eq!(n(&mr, "sent"), cycles);
    assert!(n(&mr, "feedback_received") >= 0.95 * cycles, "{mr}");
    assert_eq!(mr["state"], "ENABLED");
    assert!(n(&mr, "round_trip_ms.p50") < 5.0, "{mr}");
    // Every command the slave received was authentic, in order and fresh.
    assert_eq!(n(&sr, "commands.received"), n(&mr, "sent"), "{sr}");
    assert_eq!(n(&sr, "commands.accepted"), n(&sr, "commands.received"), "{sr}");
    // The master left: the clutch released, then the link fell silent, paused and faulted.
    assert_eq!((n(&sr, "link.pauses"), n(&sr, "link.faults")), (1.0, 1.0), "{sr}");
    assert_eq!(sr["state"], "FAULT");
    assert!(n(&sr, "max_tip_motion_while_disengaged_mm") < 0.5, "{sr}");
}

#[test]
fn a_master_killed_mid_run_leaves_the_slave_holding_still_then_in_fault() {
    let dir = Dir::new("kill");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &[]);
    let mut m = master(&ep, &dir, &[]);
    m.wait_for("teleoperation engaged", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1500));
    m.child.kill().unwrap();
    m.child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    s.signal(Signal::SIGTERM);
    let (sr, _) = s.report();
    assert_eq!((n(&sr, "link.pauses"), n(&sr, "link.faults")), (1.0, 1.0), "{sr}");
    assert_eq!(sr["state"], "FAULT");
    // Held where it was, then unpowered: the tip moved less than a millimetre.
    assert!(n(&sr, "max_tip_motion_while_disengaged_mm") < 1.0, "{sr}");
}

#[test]
fn a_link_cut_and_restored_pauses_the_slave_and_the_console_resumes_and_re_engages() {
    let dir = Dir::new("cut");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "6"]);
    let mut m = master(&ep, &dir, &["--duration", "8"]);
    m.wait_for("teleoperation engaged", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1000));
    // The console's computer stops sending for 0.4 s: past the pause bound, short of the fault's.
    m.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(400));
    m.signal(Signal::SIGCONT);
    m.wait_for("slave Paused", Duration::from_secs(5));
    let (sr, said) = s.report();
    assert_eq!((n(&sr, "link.pauses"), n(&sr, "link.faults")), (1.0, 0.0), "{sr}");
    assert!(n(&sr, "link.longest_gap_ms") >= 400.0, "{sr}");
    // Resumed and engaged again by its end; while off, the slave held still.
    assert_eq!(sr["state"], "ENABLED", "{sr}");
    assert!(n(&sr, "max_tip_motion_while_disengaged_mm") < 0.5, "{sr}");
    let paused = said.iter().position(|l| l.ends_with(": Paused")).expect("paused");
    assert!(said[paused..].iter().any(|l| l.ends_with("Enabled, teleoperation engaged")), "{said:?}");
    let (mr, _) = m.report();
    assert!(n(&mr, "overruns") >= 1.0, "the stop is an overrun: {mr}");
}
