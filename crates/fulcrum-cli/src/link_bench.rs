//! `fulcrum link bench`: one-way latency of the link's commands and feedback between two processes
//! on loopback, through Zenoh as `fulcrum master` and `fulcrum slave` use it, beside a raw UDP
//! socket measured in the same run the same way, at the same time.
//!
//! This process sends `--count` sealed commands at `--rate`, each stamped with the wall clock
//! when sent; a second process (this program again, `--peer`) stamps each on arrival, on the
//! receiving thread of the transport (Zenoh's callback; a thread blocked on the UDP socket), and
//! answers each with a sealed feedback frame, which this process stamps the same way. One machine,
//! one clock: arrival less send time is the one-way latency, encoding and authentication
//! included. Before the measured frames, frames are sent until the first answer comes back (the
//! session is up), and are not counted.

use std::net::SocketAddr;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use clap::Args;
use fulcrum_kinematics::se3::Se3;
use fulcrum_link::auth::{Key, OVERHEAD};
use fulcrum_link::net::{Arrival, NetLink, NetOptions, wall_clock};
use fulcrum_link::{Direction, Feedback, Frame, MasterCommand, Message};
use fulcrum_sim::remote::quantile;
use serde::{Deserialize, Serialize};

use crate::rt::Runner;

#[derive(Args)]
pub struct LinkBenchArgs {
    /// Commands measured, each way.
    #[arg(long, default_value_t = 10_000, value_name = "N")]
    count: u64,
    /// Commands a second.
    #[arg(long, default_value_t = 1000.0, value_name = "HZ")]
    rate: f64,
    /// One JSON document on stdout.
    #[arg(long)]
    json: bool,
    /// (The second process of the bench: `zenoh` or `udp`.)
    #[arg(long, hide = true, value_name = "TRANSPORT")]
    peer: Option<String>,
    /// (The second process: where the first listens.)
    #[arg(long, hide = true, value_name = "ENDPOINT")]
    endpoint: Option<String>,
    /// (The second process: the bench's pairing secret.)
    #[arg(long, hide = true, value_name = "FILE")]
    secret: Option<PathBuf>,
}

/// One direction's latencies.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Latency {
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    received: u64,
    lost: u64,
}

/// One transport: both directions, and their samples together.
#[derive(Serialize)]
struct TransportReport {
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    lost: u64,
    commands: Latency,
    feedback: Latency,
}

#[derive(Serialize)]
struct Report {
    count: u64,
    rate_hz: f64,
    frame_bytes: [usize; 2],
    zenoh: TransportReport,
    udp: TransportReport,
    p99_ratio: f64,
    p999_under_period: bool,
}

/// What the second process measured, on its stdout.
#[derive(Serialize, Deserialize)]
struct PeerOutput {
    /// `(seq, latency in µs)` of every measured command.
    commands: Vec<(u64, f64)>,
}

/// The two transports behind one face.
enum End {
    Zenoh(Box<NetLink>),
    Udp { socket: UdpSocket, peer: Arc<OnceLock<SocketAddr>>, incoming: Receiver<Arrival> },
}

impl End {
    fn send(&self, f: &Frame) {
        match self {
            Self::Zenoh(l) => {
                l.send(f);
            }
            Self::Udp { socket, peer, .. } => {
                if let Some(p) = peer.get() {
                    let _ = socket.send_to(f.as_bytes(), p);
                }
            }
        }
    }

    fn receive(&self, timeout: Duration) -> Option<Arrival> {
        match self {
            Self::Zenoh(l) => l.receive_timeout(timeout),
            Self::Udp { incoming, .. } => incoming.recv_timeout(timeout).ok(),
        }
    }

    fn close(self) {
        if let Self::Zenoh(l) = self {
            l.close();
        }
    }

    fn try_receive(&self) -> Option<Arrival> {
        match self {
            Self::Zenoh(l) => l.try_receive(),
            Self::Udp { incoming, .. } => incoming.try_recv().ok(),
        }
    }
}

/// A UDP end: a socket with a thread blocked on it that stamps each datagram on arrival, and
/// learns the peer's address from the first one when it is not given.
fn udp(peer: Option<SocketAddr>) -> Result<End, String> {
    let socket = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("udp 127.0.0.1:0: {e}"))?;
    let rx_socket = socket.try_clone().map_err(|e| e.to_string())?;
    let (tx, incoming) = sync_channel(fulcrum_link::net::QUEUE);
    let known = Arc::new(OnceLock::new());
    if let Some(p) = peer {
        let _ = known.set(p);
    }
    let learn = known.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        while let Ok((n, from)) = rx_socket.recv_from(&mut buf) {
            let at = wall_clock();
            let _ = learn.set(from);
            if let Some(frame) = Frame::new(&buf[..n]) {
                let _ = tx.try_send(Arrival { frame, at });
            }
        }
    });
    Ok(End::Udp { socket, peer: known, incoming })
}

fn command(seq: u64) -> Frame {
    let c = MasterCommand {
        seq,
        time: wall_clock(),
        servo_cp: Se3::identity(),
        grip: 0.5,
        engage: true,
        session: 1,
        request: None,
        clock_offset: 0.0,
        wave: None,
        hand_force: None,
        goal: None,
    };
    Frame::new(&c.encode()).expect("a command fits a frame")
}

fn feedback(seq: u64, acknowledged: u64) -> Frame {
    let f = Feedback {
        seq,
        time: wall_clock(),
        acknowledged,
        state: fulcrum_control::OperatingState::Enabled,
        is_homed: true,
        is_busy: false,
        teleop_engaged: true,
        engage_refusals: 0,
        measured_cp: Se3::identity(),
        setpoint_cp: Se3::identity(),
        request_applied: 0,
        acknowledged_sent: 0.0,
        acknowledged_received: 0.0,
        measured_cf: [0.0; 6],
        wave: [0.0; 3],
        tactile: [0.0; 16],
        goal_reached: false,
    };
    Frame::new(&f.encode()).expect("a feedback fits a frame")
}

/// A frame opened and decoded, with its one-way latency (µs).
fn latency(key: &Key, a: &Arrival) -> Option<(Message, f64)> {
    let plain = key.open(a.frame.as_bytes()).ok()?;
    let m = Message::decode(plain.as_bytes()).ok()?;
    Some((m, (a.at - m.time()) * 1e6))
}

fn stats(mut samples: Vec<f64>, expected: u64) -> Latency {
    samples.sort_by(f64::total_cmp);
    let received = samples.len() as u64;
    Latency {
        p50_us: quantile(&samples, 0.5),
        p99_us: quantile(&samples, 0.99),
        p999_us: quantile(&samples, 0.999),
        max_us: samples.last().copied().unwrap_or(0.0),
        received,
        lost: expected.saturating_sub(received),
    }
}

/// The second process: answers every command with a feedback, and reports the commands'
/// latencies when they stop coming.
fn peer(a: &LinkBenchArgs, transport: &str) -> Result<(), String> {
    let endpoint = a.endpoint.as_deref().ok_or("--peer needs --endpoint")?;
    let key = Key::load(a.secret.as_deref().ok_or("--peer needs --secret")?)?;
    let end = match transport {
        "zenoh" => End::Zenoh(Box::new(
            NetLink::open(
                &NetOptions { connect: vec![endpoint.to_string()], ..NetOptions::default() },
                "bench",
                Direction::Feedback,
            )
            .map_err(|e| e.to_string())?,
        )),
        "udp" => udp(Some(endpoint.parse().map_err(|e| format!("--endpoint {endpoint}: {e}"))?))?,
        t => return Err(format!("--peer {t}: zenoh or udp")),
    };
    let mut out = PeerOutput { commands: Vec::with_capacity(a.count as usize + 16) };
    let mut seq = 0;
    let mut waited = Instant::now();
    // UDP has no session: say hello until the first command comes.
    loop {
        let Some(arr) = end.receive(Duration::from_millis(10)) else {
            if let End::Udp { .. } = end {
                end.send(&key.seal(&feedback(0, 0)));
            }
            if waited.elapsed() > Duration::from_secs(if out.commands.is_empty() { 20 } else { 1 }) {
                break;
            }
            continue;
        };
        waited = Instant::now();
        if let Some((Message::Command(c), us)) = latency(&key, &arr) {
            seq += 1;
            end.send(&key.seal(&feedback(seq, c.seq)));
            // Warm-up commands carry the sequence 0.
            if c.seq > 0 {
                out.commands.push((c.seq, us));
            }
        }
    }
    end.close();
    println!("{}", serde_json::to_string(&out).map_err(|e| e.to_string())?);
    Ok(())
}

/// The bench's second process on one transport, stopped if the bench ends before it has read its
/// measurements (the other transport failed to open, or this one never answered), rather than left
/// to wait out its own timeout.
struct Peer(Option<std::process::Child>);

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// One transport under measurement: this process's end, the second process on it, and the
/// feedback's latencies taken so far.
struct Measured {
    transport: &'static str,
    end: End,
    peer: Peer,
    feedback: Vec<f64>,
}

impl Measured {
    /// This process's end opened on `transport`, the second process started on it, and frames
    /// sent until the first answer (the session is up, the peer known).
    fn open(a: &LinkBenchArgs, key: &Key, key_file: &std::path::Path, transport: &'static str) -> Result<Self, String> {
        let (end, endpoint) = match transport {
            "zenoh" => {
                let port = std::net::TcpListener::bind("127.0.0.1:0")
                    .and_then(|l| l.local_addr())
                    .map_err(|e| e.to_string())?
                    .port();
                let ep = format!("tcp/127.0.0.1:{port}");
                let opts = NetOptions { listen: vec![ep.clone()], ..NetOptions::default() };
                (
                    End::Zenoh(Box::new(NetLink::open(&opts, "bench", Direction::Command).map_err(|e| e.to_string())?)),
                    ep,
                )
            }
            _ => {
                let end = udp(None)?;
                let End::Udp { socket, .. } = &end else { unreachable!("a UDP end") };
                let ep = socket.local_addr().map_err(|e| e.to_string())?.to_string();
                (end, ep)
            }
        };
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let peer = Command::new(exe)
            .args(["link", "bench", "--peer", transport, "--endpoint", &endpoint, "--secret"])
            .arg(key_file)
            .args(["--count", &a.count.to_string()])
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| format!("could not start the bench's second process: {e}"))?;
        let peer = Peer(Some(peer));
        let period = Duration::from_secs_f64(1.0 / a.rate);
        let up = Instant::now();
        loop {
            end.send(&key.seal(&command(0)));
            if end.receive(period).is_some() {
                break;
            }
            if up.elapsed() > Duration::from_secs(20) {
                return Err(format!("{transport}: the second process did not answer within 20 s"));
            }
        }
        while end.try_receive().is_some() {}
        Ok(Self { transport, end, peer, feedback: Vec::with_capacity(a.count as usize) })
    }

    /// The measured feedback that has arrived.
    fn take(&mut self, key: &Key) {
        while let Some(arr) = self.end.try_receive() {
            if let Some((Message::Feedback(f), us)) = latency(key, &arr)
                && f.acknowledged > 0
            {
                self.feedback.push(us);
            }
        }
    }

    /// The end closed, the second process's measurements read, both directions' latencies.
    fn finish(self, a: &LinkBenchArgs) -> Result<TransportReport, String> {
        let Self { transport, end, mut peer, feedback } = self;
        end.close();
        let child = peer.0.take().ok_or_else(|| format!("{transport}: the second process is gone"))?;
        let out = child.wait_with_output().map_err(|e| e.to_string())?;
        if !out.status.success() {
            return Err(format!("{transport}: the bench's second process failed ({})", out.status));
        }
        let peer: PeerOutput = serde_json::from_slice(&out.stdout).map_err(|e| format!("{transport}: {e}"))?;
        let commands: Vec<f64> = peer.commands.iter().filter(|(s, _)| *s >= 1 && *s <= a.count).map(|c| c.1).collect();
        let answered = commands.len() as u64;
        let mut both = commands.clone();
        both.extend_from_slice(&feedback);
        let all = stats(both, 2 * a.count);
        Ok(TransportReport {
            p50_us: all.p50_us,
            p99_us: all.p99_us,
            p999_us: all.p999_us,
            lost: all.lost,
            commands: stats(commands, a.count),
            feedback: stats(feedback, answered),
        })
    }
}

/// Both transports measured at once, interleaved: each sends its commands at `--rate`, Zenoh's
/// on the period and UDP's half a period later, so that the two see the same host over the same
/// seconds (measured one after the other, a host busy in one half and quiet in the other made
/// the ratio anything from 0.8 to 6) and their frames, each answered in well under half a
/// period, seldom overlap.
fn measure(a: &LinkBenchArgs, key_file: &std::path::Path) -> Result<(TransportReport, TransportReport), String> {
    let key = Key::load(key_file)?;
    let mut zenoh = Measured::open(a, &key, key_file, "zenoh")?;
    let mut udp = Measured::open(a, &key, key_file, "udp")?;
    let mut runner = Runner::new(Duration::from_secs_f64(0.5 / a.rate));
    for seq in 1..=a.count {
        for t in [&mut zenoh, &mut udp] {
            t.end.send(&key.seal(&command(seq)));
            t.take(&key);
            runner.wait();
        }
    }
    let tail = Instant::now();
    while tail.elapsed() < Duration::from_millis(500) {
        zenoh.take(&key);
        udp.take(&key);
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok((zenoh.finish(a)?, udp.finish(a)?))
}

pub fn run(a: &LinkBenchArgs) -> Result<(), String> {
    // As `fulcrum master` and `fulcrum slave` run: real time asked for before any transport's
    // threads start, so that they inherit it.
    let rt = crate::rt::request_realtime();
    if let Some(t) = &a.peer {
        return peer(a, t);
    }
    eprintln!("link bench: {rt}");
    if !(a.rate > 0.0 && a.rate <= 20_000.0) {
        return Err(format!("--rate {}: must be within (0, 20000] Hz", a.rate));
    }
    if a.count == 0 || a.count > 10_000_000 {
        return Err(format!("--count {}: must be within 1..=10000000", a.count));
    }
    let dir = std::env::temp_dir().join(format!("fulcrum-link-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let key_file = dir.join("secret");
    let _ = std::fs::remove_file(&key_file);
    fulcrum_link::auth::pair(&key_file)?;
    eprintln!(
        "link bench: {} commands at {} Hz each way, through Zenoh and raw UDP at once, half a period apart",
        a.count, a.rate
    );
    let result = measure(a, &key_file);
    let _ = std::fs::remove_dir_all(&dir);
    let (zenoh, udp) = result?;
    let period_us = 1e6 / a.rate;
    let report = Report {
        count: a.count,
        rate_hz: a.rate,
        frame_bytes: [command(1).as_bytes().len() + OVERHEAD, feedback(1, 1).as_bytes().len() + OVERHEAD],
        p99_ratio: zenoh.p99_us / udp.p99_us.max(1e-9),
        p999_under_period: zenoh.p999_us < period_us,
        zenoh,
        udp,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!(
        "one-way latency at {} Hz, {} commands each way, sealed frames of {} and {} bytes",
        a.rate, a.count, report.frame_bytes[0], report.frame_bytes[1]
    );
    println!("{:<8} {:>9} {:>9} {:>9} {:>6}", "", "p50 us", "p99 us", "p99.9 us", "lost");
    for (name, t) in [("zenoh", &report.zenoh), ("udp", &report.udp)] {
        println!("{name:<8} {:>9.1} {:>9.1} {:>9.1} {:>6}", t.p50_us, t.p99_us, t.p999_us, t.lost);
    }
    println!(
        "p99 ratio zenoh/udp {:.2} (target: within 2); zenoh p99.9 {} one servo period ({period_us:.0} us)",
        report.p99_ratio,
        if report.p999_under_period { "under" } else { "over" }
    );
    Ok(())
}
