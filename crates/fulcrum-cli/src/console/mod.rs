//! `fulcrum console`: the operator console in the browser. The workstation runs live on the wall
//! clock in this process; the page (`console/`, built by npm) is served over HTTP and talks to it
//! over one WebSocket: the state about 30 times a second out, the operator's presses and hand in.
//! `docs/console.md` gives the protocol and the decisions.

pub mod live;
mod remote;
mod replay;
mod server;

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use fulcrum_kinematics::Robot;
use fulcrum_sim::safety::SafeWorkstation;
use serde::Serialize;

use crate::rt::Runner;
use live::{Live, Stats};
use replay::Replay;
use server::{App, ToLive};

/// `fulcrum console`.
#[derive(clap::Args)]
pub struct ConsoleArgs {
    /// Port to serve on (0: any free port, printed).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Address to serve on. Beyond loopback, every request needs the access token the command
    /// prints.
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    bind: IpAddr,
    /// The built page's folder (default: `console/dist` of the source tree the binary was built
    /// from, or `FULCRUM_CONSOLE_DIR`).
    #[arg(long, value_name = "DIR")]
    web: Option<PathBuf>,
    /// A scenario whose tissue the workstation works on (default: palpation's tissue block and
    /// inclusion); `none` for free space.
    #[arg(long, default_value = "palpation", value_name = "NAME|FILE|none")]
    tissue: String,
    /// Play a run's MCAP log back instead (`fulcrum sim`'s run.mcap): the page scrubs its timeline,
    /// its 3D view and plots following; the workstation is not run.
    #[arg(long, value_name = "LOG")]
    replay: Option<PathBuf>,
    /// Be the master side of a `fulcrum slave` at this Zenoh endpoint (e.g. `tcp/127.0.0.1:7447`)
    /// instead of running the workstation here: the page drives the master, the slave's feedback
    /// is what it shows.
    #[arg(long, value_name = "ENDPOINT", conflicts_with = "replay")]
    slave: Option<String>,
    /// With `--slave`: the pairing secret both sides share (`fulcrum link pair`).
    #[arg(long, value_name = "FILE", requires = "slave")]
    secret: Option<PathBuf>,
    /// With `--slave`: the arm (key expressions `fulcrum/<ARM>/...`); with `--replay` of a setup's
    /// log, the arm played back.
    #[arg(long, default_value = "arm1", value_name = "NAME")]
    arm: String,
    /// Seed of the sensors' noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Force feedback, or the supervisory mode, in place of the robot file's
    /// (`control.force_feedback.architecture`), as `fulcrum sim --architecture`; under
    /// `supervisory` the 3D view shows the console's prediction of the tool's tip (red) beside
    /// the tip the slave confirmed (blue).
    #[arg(long, value_name = "NAME", value_parser = crate::sim_cmd::parse_architecture, conflicts_with = "replay")]
    architecture: Option<fulcrum_control::force_feedback::Architecture>,
    /// The in-process link's round trip (ms), split evenly between the two directions, as `fulcrum
    /// sim --round-trip-ms` (with `--slave` the network's own delay applies).
    #[arg(long, value_name = "MS", conflicts_with_all = ["replay", "slave"])]
    round_trip_ms: Option<f64>,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// The address line and the closing summary as JSON lines on stdout.
    #[arg(long)]
    json: bool,
}

/// How often the state goes to the pages (servo cycles between frames at 1 kHz: about 30 Hz).
const FRAME_EVERY: u64 = 33;
/// A replay's frame period.
const REPLAY_FRAME: Duration = Duration::from_millis(33);

/// The page's folder: `--web`, `FULCRUM_CONSOLE_DIR`, or the source tree's `console/dist`.
fn web_dir(a: &ConsoleArgs) -> Result<PathBuf, String> {
    let dir = a
        .web
        .clone()
        .or_else(|| std::env::var_os("FULCRUM_CONSOLE_DIR").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../console/dist")));
    if !dir.join("index.html").is_file() || !dir.join("app.js").is_file() {
        return Err(format!(
            "{}: the console's page is not built there (no index.html and app.js): run `npm --prefix console ci && npm --prefix console run build` in the repository, or give --web DIR",
            dir.display()
        ));
    }
    Ok(dir)
}

/// What the console drives: the workstation in this process ([`Live`]) or the master side of a
/// `fulcrum slave` over the network ([`remote::Remote`]).
pub trait Session {
    /// Servo period (s).
    fn dt(&self) -> f64;
    /// Servo cycles done.
    fn cycle(&self) -> u64;
    /// Applies one request between servo cycles; `arrived` is when and at which cycle it came.
    fn apply(&mut self, r: live::Request, arrived: (Instant, u64));
    /// The operator's page went away.
    fn operator_lost(&mut self);
    /// One servo cycle.
    fn step(&mut self);
    /// The state for the pages, with what happened since the last frame.
    fn frame(&mut self, stats: Stats, clients: usize) -> live::StateFrame;
    /// The slave's CRTK state.
    fn state(&self) -> &'static str;
    /// Safety events so far.
    fn safety_events(&self) -> usize;
}

/// What the loop sends the pages.
#[derive(Serialize)]
#[serde(untagged)]
enum Outgoing {
    State(Box<live::StateFrame>),
    History(replay::History),
}

/// The pages' outbox: the loop hands its frames over and goes on; a thread of its own writes them
/// as JSON and gives them to every page, so that no encoding runs in the servo loop. A frame the
/// writer has not taken yet when the next comes is dropped, never waited for.
struct Outbox {
    tx: Option<std::sync::mpsc::SyncSender<Outgoing>>,
    writer: Option<std::thread::JoinHandle<()>>,
}

impl Outbox {
    fn start(app: Arc<App>) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Outgoing>(4);
        let writer = std::thread::spawn(move || {
            for m in rx {
                if let Ok(text) = serde_json::to_string(&m) {
                    app.publish(text);
                }
            }
        });
        Self { tx: Some(tx), writer: Some(writer) }
    }

    fn send(&self, m: Outgoing) {
        if let Some(tx) = &self.tx {
            let _ = tx.try_send(m);
        }
    }
}

impl Drop for Outbox {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

/// The closing summary.
#[derive(Serialize)]
struct ConsoleSummary {
    cycles: u64,
    wall_s: f64,
    overruns: u64,
    rebased: u64,
    stats: Stats,
    state: &'static str,
    safety_events: usize,
}

/// Runs the console until Ctrl-C or `--duration`.
pub fn run(robot: &Robot, a: &ConsoleArgs) -> Result<(), String> {
    if let Some(d) = a.duration
        && !(d > 0.0 && d <= 86_400.0)
    {
        return Err(format!("--duration {d}: must be longer than 0 and at most 86400 s (a day)"));
    }
    let replay = a.replay.as_deref().map(|log| Replay::open(log, &a.arm)).transpose()?;
    // A setup's log is drawn with its arm's own robot.
    let robot = replay.as_ref().and_then(|r| r.robot.as_ref()).unwrap_or(robot);
    let mut sw = SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    if let Some(a) = a.architecture {
        sw.ws.control.force_feedback.architecture = a;
    }
    if let Some(rt) = a.round_trip_ms {
        let session = fulcrum_sim::delay_sweep::round_trip_session(sw.ws.control.force_feedback.architecture, rt)
            .map_err(|e| format!("--round-trip-ms: {e}"))?;
        let worst = session.link.command.delay + session.link.command.jitter;
        crate::sim_cmd::refuse_stale(&format!("--round-trip-ms {rt}"), worst, sw.ws.link_description.staleness)?;
        sw.ws.link = session.link;
    }
    if let Some(r) = &replay {
        // The tissue of the log's scenario, where it is a built-in one that places tissue.
        let t = r.scenario.as_deref().and_then(fulcrum_sim::Scenario::built_in).and_then(|sc| sc.tissue());
        sw.place(t);
    } else if a.tissue != "none" && a.slave.is_none() {
        let sc = fulcrum_sim::Scenario::resolve(&a.tissue, fulcrum_sim::jigsaws::Hand::Right, None, &robot.master)
            .map_err(|e| format!("--tissue {}: {e}", a.tissue))?;
        let t = sc
            .tissue()
            .ok_or_else(|| format!("--tissue {}: the scenario places no tissue (`none` for free space)", a.tissue))?;
        sw.place(Some(t));
    }
    let remote = match &a.slave {
        Some(endpoint) => {
            let secret = a.secret.as_deref().ok_or_else(|| {
                format!("--slave {endpoint}: give --secret FILE, the pairing secret the slave was given")
            })?;
            Some(remote::Remote::open(robot, endpoint, &a.arm, secret, a.seed, a.architecture)?)
        }
        None => None,
    };
    // The page last: a bad flag is named before a missing build.
    let web = web_dir(a)?;
    let token = (!a.bind.is_loopback()).then(server::new_token);
    let mut hello = live::hello(&sw, "operator");
    hello.replay = replay.as_ref().map(Replay::info);
    let hello = serde_json::to_value(hello).map_err(|e| e.to_string())?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("the console's runtime: {e}"))?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(SocketAddr::new(a.bind, a.port)))
        .map_err(|e| format!("--bind {} --port {}: {e}", a.bind, a.port))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let (to_live, from_pages) = std::sync::mpsc::channel();
    let app = Arc::new(App::new(token.clone(), hello, to_live));
    let url = match &token {
        Some(t) => format!("http://{addr}/?token={t}"),
        None => format!("http://{addr}/"),
    };
    if a.json {
        println!("{}", serde_json::json!({ "url": url, "port": addr.port(), "token": token, "web": web }));
    } else {
        println!("console: {url}");
        if token.is_some() {
            println!(
                "bound beyond loopback: the page asks for the token in that address; nothing is served without it"
            );
        }
        println!("Ctrl-C stops it");
    }
    let stop = crate::rt::stop_flag()?;
    let out = Outbox::start(app.clone());
    let server = {
        let (app, stop) = (app.clone(), stop.clone());
        runtime.spawn(server::serve(listener, app, web, stop))
    };
    let summary = match (replay, remote) {
        (Some(r), _) => run_replay(&r, &sw, &app, &out, &from_pages, &stop, a.duration),
        (None, Some(m)) => run_live(m, &app, &out, &from_pages, &stop, a.duration),
        (None, None) => run_live(Live::new(sw, a.seed), &app, &out, &from_pages, &stop, a.duration),
    };
    drop(out);
    stop.store(true, Ordering::SeqCst);
    runtime.block_on(async {
        let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
    });
    runtime.shutdown_timeout(Duration::from_millis(200));
    if a.json {
        println!("{}", serde_json::to_string(&summary).map_err(|e| e.to_string())?);
    } else {
        println!(
            "console stopped after {} servo cycles ({:.1} s), {} overran; {} requests applied, {} malformed, {} oversized, {} refused; the slave {} with {} safety events",
            summary.cycles,
            summary.wall_s,
            summary.overruns,
            summary.stats.accepted,
            summary.stats.malformed,
            summary.stats.oversized,
            summary.stats.refused,
            summary.state,
            summary.safety_events
        );
    }
    Ok(())
}

/// The servo loop on the wall clock: the pages' requests applied between cycles, a frame to the
/// pages every [`FRAME_EVERY`] cycles.
fn run_live(
    mut live: impl Session,
    app: &App,
    out: &Outbox,
    from_pages: &std::sync::mpsc::Receiver<ToLive>,
    stop: &AtomicBool,
    duration: Option<f64>,
) -> ConsoleSummary {
    let dt = live.dt();
    let mut runner = Runner::new(Duration::from_secs_f64(dt));
    let start = Instant::now();
    let mut cycles = 0u64;
    while !stop.load(Ordering::SeqCst) && duration.is_none_or(|d| start.elapsed().as_secs_f64() < d) {
        while let Ok(m) = from_pages.try_recv() {
            match m {
                ToLive::Request(r, at, cycle) => live.apply(r, (at, cycle)),
                ToLive::OperatorLost => live.operator_lost(),
            }
        }
        live.step();
        cycles += 1;
        app.cycle.store(live.cycle(), Ordering::Release);
        if cycles.is_multiple_of(FRAME_EVERY) {
            out.send(Outgoing::State(Box::new(live.frame(app.stats(), app.clients()))));
        }
        runner.wait();
    }
    ConsoleSummary {
        cycles,
        wall_s: start.elapsed().as_secs_f64(),
        overruns: runner.overruns,
        rebased: runner.rebased,
        stats: app.stats(),
        state: live.state(),
        safety_events: live.safety_events(),
    }
}

/// A log played back: a frame of the log's time every [`REPLAY_FRAME`], the time advancing with
/// the wall clock while it plays; a seek sends the plots' window before the new time.
fn run_replay(
    r: &Replay,
    sw: &SafeWorkstation,
    app: &App,
    out: &Outbox,
    from_pages: &std::sync::mpsc::Receiver<ToLive>,
    stop: &AtomicBool,
    duration: Option<f64>,
) -> ConsoleSummary {
    let mut runner = Runner::new(REPLAY_FRAME);
    let start = Instant::now();
    let [t0, t1] = r.span();
    let (mut t, mut since, mut playing) = (t0, f64::NEG_INFINITY, true);
    let mut last = Instant::now();
    let mut frames = 0u64;
    let mut state = "DISABLED";
    let mut notes = Vec::new();
    while !stop.load(Ordering::SeqCst) && duration.is_none_or(|d| start.elapsed().as_secs_f64() < d) {
        let mut seeked = false;
        while let Ok(m) = from_pages.try_recv() {
            match m {
                ToLive::Request(live::Request::Seek { t: to }, ..) => {
                    t = to.clamp(t0, t1);
                    seeked = true;
                }
                ToLive::Request(live::Request::Play { playing: p }, ..) => {
                    playing = p;
                    if p && t >= t1 {
                        t = t0;
                        seeked = true;
                    }
                }
                ToLive::Request(other, ..) => {
                    notes.push(format!("{other:?}: a log played back takes only seek and play"));
                }
                ToLive::OperatorLost => {}
            }
        }
        let now = Instant::now();
        if playing && !seeked {
            t = (t + (now - last).as_secs_f64()).min(t1);
            playing = t < t1;
        }
        last = now;
        if seeked {
            out.send(Outgoing::History(r.history(t, REPLAY_FRAME.as_secs_f64())));
            since = t;
        }
        let mut f = r.frame(sw, t, since, app.stats(), app.clients());
        f.playing = Some(playing);
        f.notes.append(&mut notes);
        since = t;
        state = f.state;
        out.send(Outgoing::State(Box::new(f)));
        frames += 1;
        runner.wait();
    }
    ConsoleSummary {
        cycles: frames,
        wall_s: start.elapsed().as_secs_f64(),
        overruns: runner.overruns,
        rebased: runner.rebased,
        stats: app.stats(),
        state,
        safety_events: 0,
    }
}
