//! The network transport: the link's frames over Zenoh, between two processes on one machine or
//! on two.
//!
//! Each side publishes its frames on one key expression and subscribes to the other's:
//!
//! | key expression | from | frames |
//! |---|---|---|
//! | `fulcrum/<arm>/servo_cp` | master side | its commands ([`crate::MasterCommand`]), sealed |
//! | `fulcrum/<arm>/measured_cp` | slave side | its feedback ([`crate::Feedback`]: `operating_state`, `measured_cp`, `setpoint_cp`), sealed |
//! | `fulcrum/<arm>/measured_js` | slave side | its joints ([`crate::MeasuredJs`]), every cycle, sealed |
//! | `fulcrum/<arm>/setpoint_cp` | slave side | its tool's setpoint ([`crate::SetpointCp`]), every cycle, sealed |
//! | `fulcrum/<arm>/operating_state` | slave side | its state ([`crate::OperatingStateReport`]) on every change and every 100 ms: the slave's heartbeat for a tool that watches it, sealed |
//! | `fulcrum/<arm>/setpoint_js` | slave side | its servos' setpoints ([`crate::SetpointJs`]), every cycle, sealed |
//!
//! The master takes only `measured_cp`; the four reports are for other tools (`fulcrum link
//! echo` prints them) and, in a setup of several arms, for the other arms' slaves: each takes the
//! others' `measured_js` and `setpoint_js` for the guard between the arms
//! ([`NetLink::subscribe`]).
//!
//! The frames are the same bytes as on the in-process link; the two streams, one frame a servo
//! cycle each way, are each other's heartbeat.
//!
//! Encryption of the transport itself is QUIC's TLS 1.3 (`quic/` endpoints, certificates under
//! `transport/link/tls`); `tls/` endpoints are refused (see [`config`]).
//!
//! Settings chosen for latency (`docs/link.md` says why): a peer-to-peer session with multicast
//! scouting off (the endpoints are given), Zenoh's low-latency unicast transport (so QoS off),
//! express publication (no batching), `CongestionControl::Drop` (a late frame is worth less than
//! the next one) and a callback subscriber: the frame is stamped with its arrival time on Zenoh's
//! own receiving thread and put on a bounded channel, which the servo loop drains at its
//! deadline. No thread wakes up to hand the frame on.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};

use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

use crate::{Direction, Frame};

/// Frames a direction holds between two drains before it drops: a second at 1 kHz, and the
/// bound on what a flood can make the servo loop look at.
pub const QUEUE: usize = 1024;

/// Why the network link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The Zenoh configuration was refused.
    #[error("link configuration: {0}")]
    Config(String),
    /// The Zenoh session could not be opened.
    #[error("could not open the Zenoh session: {0}")]
    Open(String),
    /// A publisher or subscriber could not be declared.
    #[error("could not declare `{key}`: {reason}")]
    Declare {
        /// The key expression.
        key: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// The arm's name cannot be part of a key expression.
    #[error("--arm `{0}`: an arm's name is letters, digits, `_` and `-`")]
    Arm(String),
}

/// Where a side listens and whom it connects to, or a whole Zenoh configuration file.
#[derive(Clone, Debug, Default)]
pub struct NetOptions {
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5), taken whole; `listen` and `connect` are added to it.
    pub config_file: Option<std::path::PathBuf>,
}

/// A frame as it arrived: its bytes and the wall clock at its arrival (Unix time, s).
#[derive(Clone, Copy, Debug)]
pub struct Arrival {
    /// The frame.
    pub frame: Frame,
    /// When it arrived (s).
    pub at: f64,
}

/// What a side's receiving end dropped before the servo loop saw it.
#[derive(Debug, Default)]
pub struct Dropped {
    /// Longer than any frame of the link.
    pub oversize: AtomicU64,
    /// The queue was full (a flood, or a loop that stopped draining).
    pub overflow: AtomicU64,
}

/// One side's end of the link over Zenoh.
pub struct NetLink {
    session: zenoh::Session,
    publisher: Option<zenoh::pubsub::Publisher<'static>>,
    topics: Vec<zenoh::pubsub::Publisher<'static>>,
    subscriber: zenoh::pubsub::Subscriber<()>,
    incoming: Receiver<Arrival>,
    /// What was dropped on arrival.
    pub dropped: Arc<Dropped>,
    /// More key expressions received on ([`NetLink::subscribe`]), each on its own queue.
    subscriptions: Vec<Subscription>,
}

/// A key expression an end receives on, and its queue.
struct Subscription {
    subscriber: zenoh::pubsub::Subscriber<()>,
    incoming: Receiver<Arrival>,
    dropped: Arc<Dropped>,
}

impl Subscription {
    /// A callback subscriber on `key` that stamps each frame with its arrival and queues it.
    fn declare(session: &zenoh::Session, key: &str) -> Result<Self, NetError> {
        let (tx, incoming): (SyncSender<Arrival>, _) = sync_channel(QUEUE);
        let dropped = Arc::new(Dropped::default());
        let d = dropped.clone();
        let subscriber = session
            .declare_subscriber(key.to_string())
            .callback(move |sample| {
                let at = wall_clock();
                let bytes = sample.payload().to_bytes();
                match Frame::new(&bytes) {
                    Some(frame) => {
                        if let Err(TrySendError::Full(_)) = tx.try_send(Arrival { frame, at }) {
                            d.overflow.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    None => {
                        d.oversize.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .wait()
            .map_err(|e| NetError::Declare { key: key.to_string(), reason: e.to_string() })?;
        Ok(Self { subscriber, incoming, dropped })
    }
}

/// The wall clock (Unix time, s): the link's clock in the two-process mode.
pub fn wall_clock() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// The key expression of one of an arm's names: `fulcrum/<arm>/<name>`.
pub fn key(arm: &str, name: &str) -> String {
    format!("fulcrum/{arm}/{name}")
}

/// The CRTK name a direction's frames travel under.
pub fn name_of(d: Direction) -> &'static str {
    match d {
        Direction::Command => "servo_cp",
        Direction::Feedback => "measured_cp",
    }
}

/// The key expression a direction's frames travel on.
pub fn key_of(arm: &str, d: Direction) -> String {
    key(arm, name_of(d))
}

/// The Zenoh configuration of a side: the file's if given, else a peer with the low-latency
/// settings of this module; the endpoints added. A `tls/` endpoint is refused: Zenoh 1.10's
/// TCP-TLS link is unsound (eclipse-zenoh/zenoh#2557) and crashed the slave when its master
/// left; `quic/` carries TLS 1.3 with the same certificates.
pub fn config(o: &NetOptions) -> Result<zenoh::Config, NetError> {
    let cfg = |e: zenoh::Error| NetError::Config(e.to_string());
    let mut c = match &o.config_file {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| NetError::Config(format!("{}: {e}", p.display())))?,
        None => {
            let mut c = zenoh::Config::default();
            for (k, v) in [
                ("mode", r#""peer""#),
                ("scouting/multicast/enabled", "false"),
                ("transport/unicast/lowlatency", "true"),
                ("transport/unicast/qos/enabled", "false"),
            ] {
                c.insert_json5(k, v).map_err(cfg)?;
            }
            c
        }
    };
    let list = |v: &[String]| serde_json_list(v);
    if !o.listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(&o.listen)).map_err(cfg)?;
    }
    if !o.connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(&o.connect)).map_err(cfg)?;
    }
    for key in ["listen/endpoints", "connect/endpoints"] {
        let endpoints = c.get_json(key).unwrap_or_default();
        if endpoints.contains("\"tls/") {
            return Err(NetError::Config(format!(
                "{key} {endpoints}: a `tls/` endpoint is not taken; use `quic/` (TLS 1.3 inside QUIC, with the same `transport/link/tls` certificates): Zenoh's TCP-TLS link reads and writes one TLS stream from two threads (eclipse-zenoh/zenoh#2557), which crashed this project's processes when a peer left"
            )));
        }
    }
    Ok(c)
}

/// `["a", "b"]`, each string escaped.
fn serde_json_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", items.join(", "))
}

impl NetLink {
    /// Opens a side's end: publishes `sends`' frames and receives the other direction's, on the
    /// arm's key expressions.
    pub fn open(o: &NetOptions, arm: &str, sends: Direction) -> Result<Self, NetError> {
        if arm.is_empty() || !arm.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
            return Err(NetError::Arm(arm.to_string()));
        }
        let session = zenoh::open(config(o)?).wait().map_err(|e| NetError::Open(e.to_string()))?;
        let receives = match sends {
            Direction::Command => Direction::Feedback,
            Direction::Feedback => Direction::Command,
        };
        Self::on(session, &key_of(arm, sends), &key_of(arm, receives))
    }

    /// An end on an open session that publishes on `out` and receives on `inn`: also what a
    /// third party on the network uses to listen to or write on a link.
    pub fn on(session: zenoh::Session, out: &str, inn: &str) -> Result<Self, NetError> {
        let publisher = Self::publisher(&session, out)?;
        let mut link = Self::listen(session, inn)?;
        link.publisher = Some(publisher);
        Ok(link)
    }

    fn publisher(session: &zenoh::Session, out: &str) -> Result<zenoh::pubsub::Publisher<'static>, NetError> {
        session
            .declare_publisher(out.to_string())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| NetError::Declare { key: out.to_string(), reason: e.to_string() })
    }

    /// Opens a session with the options and an end on it that only receives, on the key
    /// expression `inn` (a tool that watches a link).
    pub fn open_listener(o: &NetOptions, inn: &str) -> Result<Self, NetError> {
        let session = zenoh::open(config(o)?).wait().map_err(|e| NetError::Open(e.to_string()))?;
        Self::listen(session, inn)
    }

    /// An end on an open session that only receives, on `inn` (a tool that watches a link).
    pub fn listen(session: zenoh::Session, inn: &str) -> Result<Self, NetError> {
        let Subscription { subscriber, incoming, dropped } = Subscription::declare(&session, inn)?;
        Ok(Self {
            session,
            publisher: None,
            topics: Vec::new(),
            subscriber,
            incoming,
            dropped,
            subscriptions: Vec::new(),
        })
    }

    /// Receives on one more key expression, on a queue of its own (bounded as the first):
    /// returns its number for [`NetLink::try_receive_from`] and [`NetLink::dropped_from`].
    pub fn subscribe(&mut self, key: &str) -> Result<usize, NetError> {
        self.subscriptions.push(Subscription::declare(&self.session, key)?);
        Ok(self.subscriptions.len() - 1)
    }

    /// The next frame that arrived on the key expression `subscription` of
    /// [`NetLink::subscribe`], if any, without waiting.
    pub fn try_receive_from(&self, subscription: usize) -> Option<Arrival> {
        self.subscriptions.get(subscription).and_then(|s| s.incoming.try_recv().ok())
    }

    /// What the queue of `subscription` dropped on arrival.
    pub fn dropped_from(&self, subscription: usize) -> Option<&Dropped> {
        self.subscriptions.get(subscription).map(|s| &*s.dropped)
    }

    /// Declares one more key expression this end publishes on, with the same settings; returns
    /// its number for [`NetLink::send_on`].
    pub fn add_topic(&mut self, key: &str) -> Result<usize, NetError> {
        let p = Self::publisher(&self.session, key)?;
        self.topics.push(p);
        Ok(self.topics.len() - 1)
    }

    /// Puts a frame on the network; a frame Zenoh cannot send now is dropped, as a lost one (and
    /// an end that only listens sends nothing).
    pub fn send(&self, frame: &Frame) -> bool {
        self.publisher.as_ref().is_some_and(|p| p.put(frame.as_bytes().to_vec()).wait().is_ok())
    }

    /// Puts a frame on the topic `topic` of [`NetLink::add_topic`].
    pub fn send_on(&self, topic: usize, frame: &Frame) -> bool {
        self.topics.get(topic).is_some_and(|p| p.put(frame.as_bytes().to_vec()).wait().is_ok())
    }

    /// The next frame that arrived, if any, without waiting.
    pub fn try_receive(&self) -> Option<Arrival> {
        self.incoming.try_recv().ok()
    }

    /// The next frame, waiting at most `timeout`.
    pub fn receive_timeout(&self, timeout: std::time::Duration) -> Option<Arrival> {
        self.incoming.recv_timeout(timeout).ok()
    }

    /// The session (for its identity).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Closes the session, its links and its tasks: before the process exits, so that none of
    /// Zenoh's threads is still at work while the process tears down.
    pub fn close(self) {
        let _ = self.subscriber.undeclare().wait();
        for s in self.subscriptions {
            let _ = s.subscriber.undeclare().wait();
        }
        if let Some(p) = self.publisher {
            let _ = p.undeclare().wait();
        }
        for p in self.topics {
            let _ = p.undeclare().wait();
        }
        let _ = self.session.close().wait();
    }
}
