//! The console's server: the built page over HTTP, and `/ws`, one WebSocket per page. The first
//! page connected is the operator, who commands; the pages after it observe (they see the state
//! and may press the emergency stop, as anyone in an operating room may). Beyond loopback every
//! request needs the session's access token. A message that is not a valid request, or too long,
//! is answered with an error and counted, never acted on.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Request as HttpRequest, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use futures_util::{SinkExt, StreamExt};
use rand::Rng;
use tokio::sync::broadcast;

use super::live::{Request, Stats};

/// Longest request the console reads (bytes); a longer one is refused and counted.
pub const MAX_REQUEST: usize = 4096;
/// Longest WebSocket message or frame the connection takes at all (bytes): beyond it the
/// connection is closed, and counted as an oversized message.
pub const MAX_WIRE: usize = 65536;

/// What goes from the pages to the servo loop.
pub enum ToLive {
    /// The operator's request, with when and at which servo cycle it arrived.
    Request(Request, Instant, u64),
    /// The operator's page went away.
    OperatorLost,
}

/// What the server shares between its connections and the servo loop.
pub struct App {
    token: Option<String>,
    hello: serde_json::Value,
    to_live: std::sync::mpsc::Sender<ToLive>,
    frames: broadcast::Sender<Arc<str>>,
    operator: Mutex<Option<u64>>,
    next_id: AtomicU64,
    clients: AtomicUsize,
    accepted: AtomicU64,
    malformed: AtomicU64,
    oversized: AtomicU64,
    refused: AtomicU64,
    /// The servo cycle the loop is at.
    pub cycle: AtomicU64,
}

/// A new access token: 128 bits from the operating system's generator, hexadecimal.
pub fn new_token() -> String {
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Compares in time independent of where the two differ.
fn same(a: &str, b: &str) -> bool {
    use subtle::ConstantTimeEq;
    a.as_bytes().ct_eq(b.as_bytes()).into()
}

const LOGIN_PAGE: &str = r#"<!doctype html><html><head><meta charset="utf-8"><title>fulcrum console: access token</title></head>
<body style="font-family:sans-serif;max-width:32em;margin:4em auto">
<h1>fulcrum console</h1><p>This console is served beyond loopback: give the access token that <code>fulcrum console</code> printed.</p>
<form method="get" action="/"><input name="token" id="token" size="40" autofocus> <button id="login">Open</button></form>
</body></html>"#;

impl App {
    /// The server's shared part: `token` required when given, `hello` the page's first message.
    pub fn new(token: Option<String>, hello: serde_json::Value, to_live: std::sync::mpsc::Sender<ToLive>) -> Self {
        let (frames, _) = broadcast::channel(8);
        Self {
            token,
            hello,
            to_live,
            frames,
            operator: Mutex::new(None),
            next_id: AtomicU64::new(1),
            clients: AtomicUsize::new(0),
            accepted: AtomicU64::new(0),
            malformed: AtomicU64::new(0),
            oversized: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            cycle: AtomicU64::new(0),
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> Stats {
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Stats {
            accepted: n(&self.accepted),
            malformed: n(&self.malformed),
            oversized: n(&self.oversized),
            refused: n(&self.refused),
        }
    }

    /// Pages connected.
    pub fn clients(&self) -> usize {
        self.clients.load(Ordering::Relaxed)
    }

    /// Sends a state frame to every page (a page that lags behind skips frames).
    pub fn publish(&self, frame: String) {
        let _ = self.frames.send(Arc::from(frame));
    }

    /// Passes a request on to the servo loop (it fails only once the loop has ended).
    fn to_live(&self, m: ToLive) {
        let _ = self.to_live.send(m);
    }

    fn count(&self, c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }
}

/// Serves until `stop`.
pub async fn serve(listener: tokio::net::TcpListener, app: Arc<App>, web: std::path::PathBuf, stop: Arc<AtomicBool>) {
    let router = Router::new()
        .route("/ws", get(upgrade))
        .fallback_service(tower_http::services::ServeDir::new(web))
        .layer(middleware::from_fn_with_state(app.clone(), authorise))
        .with_state(app);
    let shutdown = async move {
        while !stop.load(Ordering::SeqCst) {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    if let Err(e) = axum::serve(listener, router).with_graceful_shutdown(shutdown).await {
        eprintln!("console: the server stopped: {e}");
    }
}

/// The token's value in a query string or a cookie header.
fn find<'a>(list: impl Iterator<Item = &'a str>, key: &str) -> Option<&'a str> {
    list.map(str::trim).find_map(|kv| kv.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
}

/// Beyond loopback: a request with the token in its query is let in and given it as a cookie;
/// one with the cookie is let in; any other is answered with the page that asks for the token,
/// and nothing else. A WebSocket upgrade from a page of another site is refused wherever bound.
async fn authorise(State(app): State<Arc<App>>, req: HttpRequest, next: Next) -> Response {
    if !same_origin(req.headers()) {
        app.count(&app.refused);
        return (StatusCode::FORBIDDEN, "a page of another origin may not open the console").into_response();
    }
    let Some(token) = &app.token else {
        return next.run(req).await;
    };
    let query = find(req.uri().query().unwrap_or("").split('&'), "token");
    let cookies =
        req.headers().get_all(header::COOKIE).iter().filter_map(|v| v.to_str().ok()).flat_map(|c| c.split(';'));
    let cookie = find(cookies, "fulcrum_token");
    if query.is_some_and(|q| same(q, token)) {
        let mut resp = next.run(req).await;
        if let Ok(v) = format!("fulcrum_token={token}; HttpOnly; SameSite=Strict; Path=/").parse() {
            resp.headers_mut().append(header::SET_COOKIE, v);
        }
        return resp;
    }
    if cookie.is_some_and(|c| same(c, token)) {
        return next.run(req).await;
    }
    if query.is_some() || cookie.is_some() {
        app.count(&app.refused);
    }
    (StatusCode::UNAUTHORIZED, Html(LOGIN_PAGE)).into_response()
}

/// Whether a request's `Origin`, where it has one (a browser's WebSocket always does), is the
/// host it was sent to: a page of another site cannot drive the robot through the operator's
/// browser.
fn same_origin(h: &HeaderMap) -> bool {
    let Some(origin) = h.get(header::ORIGIN).and_then(|v| v.to_str().ok()) else {
        return true;
    };
    let host = h.get(header::HOST).and_then(|v| v.to_str().ok()).unwrap_or("");
    origin.strip_prefix("http://").or_else(|| origin.strip_prefix("https://")).is_some_and(|o| o == host)
}

async fn upgrade(ws: WebSocketUpgrade, State(app): State<Arc<App>>) -> Response {
    ws.max_message_size(MAX_WIRE).max_frame_size(MAX_WIRE).on_upgrade(move |socket| page(socket, app))
}

fn reply(kind: &str, text: &str) -> Message {
    Message::Text(serde_json::json!({ "type": kind, "message": text }).to_string().into())
}

/// One page's connection, until it closes.
async fn page(socket: WebSocket, app: Arc<App>) {
    let id = app.next_id.fetch_add(1, Ordering::Relaxed);
    let operator = match app.operator.lock() {
        Ok(mut op) if op.is_none() => {
            *op = Some(id);
            true
        }
        _ => false,
    };
    app.clients.fetch_add(1, Ordering::Relaxed);
    let mut frames = app.frames.subscribe();
    let (mut sink, mut stream) = socket.split();
    let mut hello = app.hello.clone();
    hello["role"] = serde_json::Value::from(if operator { "operator" } else { "observer" });
    if sink.send(Message::Text(hello.to_string().into())).await.is_ok() {
        loop {
            let out = tokio::select! {
                frame = frames.recv() => match frame {
                    Ok(f) => Some(Message::Text(f.as_ref().into())),
                    Err(broadcast::error::RecvError::Lagged(_)) => None,
                    Err(broadcast::error::RecvError::Closed) => break,
                },
                msg = stream.next() => match msg {
                    None | Some(Ok(Message::Close(_))) => break,
                    Some(Err(e)) => {
                        // The connection's own limit (or a broken frame): it closes.
                        let inner = e.into_inner();
                        let too_long = matches!(inner.downcast_ref::<tungstenite::Error>(), Some(tungstenite::Error::Capacity(_)));
                        app.count(if too_long { &app.oversized } else { &app.malformed });
                        break;
                    }
                    Some(Ok(Message::Text(t))) => handle(&app, operator, t.as_str()),
                    Some(Ok(Message::Binary(_))) => {
                        app.count(&app.malformed);
                        Some(reply("error", "binary messages are not console requests: send JSON text"))
                    }
                    Some(Ok(_)) => None,
                },
            };
            if let Some(m) = out
                && sink.send(m).await.is_err()
            {
                break;
            }
        }
    }
    app.clients.fetch_sub(1, Ordering::Relaxed);
    if operator {
        if let Ok(mut op) = app.operator.lock() {
            *op = None;
        }
        app.to_live(ToLive::OperatorLost);
    }
}

/// One text message: applied, answered or refused.
fn handle(app: &App, operator: bool, text: &str) -> Option<Message> {
    if text.len() > MAX_REQUEST {
        app.count(&app.oversized);
        return Some(reply("error", &format!("a request of {} bytes: at most {MAX_REQUEST}", text.len())));
    }
    match Request::parse(text) {
        Err(e) => {
            app.count(&app.malformed);
            Some(reply("error", &e))
        }
        Ok(Request::Ping { id }) => {
            Some(Message::Text(serde_json::json!({ "type": "pong", "id": id }).to_string().into()))
        }
        Ok(r) if operator || r == Request::Stop => {
            app.count(&app.accepted);
            app.to_live(ToLive::Request(r, Instant::now(), app.cycle.load(Ordering::Acquire)));
            None
        }
        Ok(_) => {
            app.count(&app.refused);
            Some(reply("refused", "this page observes: only the operator's page (the first connected) commands"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_new_each_time_and_compared_whole() {
        let (a, b) = (new_token(), new_token());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
        assert!(same(&a, &a.clone()));
        assert!(!same(&a, &b) && !same(&a, &a[..31]) && !same(&a, ""));
    }

    #[test]
    fn a_request_of_another_origin_is_not_the_same_origin() {
        let mut h = HeaderMap::new();
        assert!(same_origin(&h), "no origin: not a browser's cross-site request");
        h.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
        h.insert(header::ORIGIN, "http://127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h));
        h.insert(header::ORIGIN, "http://evil.example".parse().unwrap());
        assert!(!same_origin(&h));
    }

    #[test]
    fn the_token_is_found_in_a_query_or_a_cookie_header() {
        assert_eq!(find("a=1&token=abc".split('&'), "token"), Some("abc"));
        assert_eq!(find("tokens=abc".split('&'), "token"), None);
        assert_eq!(find("x=1; fulcrum_token=zz".split(';'), "fulcrum_token"), Some("zz"));
    }
}
