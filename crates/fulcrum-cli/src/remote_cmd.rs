//! `fulcrum master` and `fulcrum slave`: the two sides of the workstation as two processes, joined
//! by the link over Zenoh, each under the real-time runner on the wall clock.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;
use fulcrum_control::OperatingState;
use fulcrum_kinematics::Robot;
use fulcrum_link::auth::Key;
use fulcrum_link::net::{NetLink, NetOptions, wall_clock};
use fulcrum_link::sim::{Impairment, SimLink};
use fulcrum_link::{Direction, Frame};
use fulcrum_safety::Check;
use fulcrum_sim::bimanual::{ArmGuard, ArmState};
use fulcrum_sim::metrics::max_nan;
use fulcrum_sim::record::{McapRecorder, QueueFull, Recorder};
use fulcrum_sim::remote::{
    MAX_FRAMES_PER_CYCLE, REPORTS, Reporter, ScriptedOperator, master_tick, quantile, slave_tick, slave_tick_with,
    take_arrived,
};
use fulcrum_sim::safety::SafeWorkstation;
use fulcrum_sim::scenario::{self, Scenario};
use fulcrum_sim::workstation::OperatorInput;
use fulcrum_sim::{Workstation, jigsaws::Hand};
use nalgebra::Vector3;
use serde::Serialize;

use crate::rt::{Runner, request_realtime, stop_flag};
use crate::sim_cmd::{HandArg, ImpairmentArgs};

/// How an end joins the network: the arm, the endpoints, the pairing secret.
#[derive(Args, Clone, Debug)]
pub struct NetArgs {
    /// The arm: key expressions are `fulcrum/<ARM>/<name>`.
    #[arg(long, default_value = "arm1", value_name = "NAME")]
    arm: String,
    /// Listen on a Zenoh endpoint, e.g. `tcp/0.0.0.0:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Connect to a Zenoh endpoint, e.g. `tcp/192.168.1.20:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A whole Zenoh configuration (JSON5): routers, TLS, ... (`--listen` and `--connect` are
    /// added to it).
    #[arg(long = "link", value_name = "FILE.json5")]
    link_file: Option<PathBuf>,
    /// The pairing secret both sides share (`fulcrum link pair --out FILE`); readable by its
    /// owner only.
    #[arg(long, value_name = "FILE")]
    secret: PathBuf,
}

impl NetArgs {
    /// The secret and the network options, checked.
    fn open(&self) -> Result<(Key, NetOptions), String> {
        let key = Key::load(&self.secret)?;
        if self.listen.is_empty() && self.connect.is_empty() && self.link_file.is_none() {
            return Err(
                "give --listen ENDPOINT, --connect ENDPOINT or --link FILE.json5 (e.g. the slave --listen tcp/127.0.0.1:7447, the master --connect tcp/127.0.0.1:7447)".into(),
            );
        }
        let net = NetOptions {
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            config_file: self.link_file.clone(),
        };
        Ok((key, net))
    }
}

/// How a side joins the network, and what both sides share.
#[derive(Args, Clone, Debug)]
pub struct SideArgs {
    #[command(flatten)]
    net: NetArgs,
    /// Stop after this many seconds of wall-clock time (default: the master, at the end of its
    /// scenario; the slave, at Ctrl-C).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    duration: Option<f64>,
    /// Seed of the sensor noise and of the impairment.
    #[arg(long, default_value_t = 1, value_name = "N")]
    seed: u64,
    /// Print one JSON document on exit.
    #[arg(long)]
    json: bool,
    /// Impairment of what this side sends (for experiments).
    #[command(flatten)]
    impairment: ImpairmentArgs,
    /// Run this side's clock this far ahead of the machine's (ms; for experiments: two machines
    /// whose clocks disagree, which the master measures and corrects for, `docs/link.md`).
    #[arg(long, value_name = "MS", default_value_t = 0.0, allow_hyphen_values = true)]
    clock_offset_ms: f64,
    /// Force feedback, in place of the robot file's (`control.force_feedback.architecture`), as
    /// `fulcrum sim --architecture`. The master alone renders position-error, pp, pf and tdpa; wave
    /// variables need both sides to say `wave` (the slave moves by the waves); under
    /// four-channel the slave takes the hand's force only when both sides say it.
    #[arg(long, value_name = "NAME", value_parser = crate::sim_cmd::parse_architecture)]
    architecture: Option<fulcrum_control::force_feedback::Architecture>,
    /// A setup of several arms, as `fulcrum sim --setup` (docs/bimanual.md): the slave runs the
    /// setup's arm `--arm` (its robot, its master's motion mapped through the setup's
    /// endoscope); the master drives every arm of the setup at once, each on its own key
    /// expressions `fulcrum/<arm>/...` and with its master's hand of the scenario.
    #[arg(long, value_name = "NAME|FILE")]
    setup: Option<String>,
}

/// The setup a side runs (`--setup`), refused with `--robot` (the setup names each arm's robot).
fn side_setup(a: &SideArgs, robot_given: bool) -> Result<Option<fulcrum_sim::setup::Setup>, String> {
    let Some(spec) = &a.setup else { return Ok(None) };
    if robot_given {
        return Err(format!("--robot with --setup {spec}: the setup names each arm's robot (its arm[k].robot)"));
    }
    fulcrum_sim::setup::Setup::resolve(spec).map(Some).map_err(|e| format!("--setup {spec}: {e}"))
}

impl SideArgs {
    /// This side's clock: the machine's wall clock, shifted by `--clock-offset-ms`.
    fn clock(&self) -> f64 {
        wall_clock() + self.clock_offset_ms * 1e-3
    }
}

/// `fulcrum slave`.
#[derive(Args)]
pub struct SlaveArgs {
    #[command(flatten)]
    side: SideArgs,
    /// Write an MCAP log of every servo cycle.
    #[arg(long, value_name = "OUT.mcap")]
    log: Option<PathBuf>,
    /// Place the tissue block that a scenario places (`palpation`: the robot file's block under
    /// the tool, `plant.environment.tissue`), so that a master running that scenario presses on
    /// it and feels it; default: no tissue.
    #[arg(long, value_name = "SCENARIO")]
    tissue: Option<String>,
}

/// `fulcrum master`.
#[derive(Args)]
pub struct MasterArgs {
    #[command(flatten)]
    side: SideArgs,
    /// A built-in scenario (suturing, knot-tying), a script (.toml) or a JIGSAWS recording (.txt).
    #[arg(long, default_value = scenario::DEFAULT, value_name = "NAME|FILE")]
    scenario: String,
    /// Replay: which hand of the recording.
    #[arg(long, value_enum, default_value = "right")]
    hand: HandArg,
}

/// What both sides check before they open anything: the duration, the impairment, the secret, the
/// network options.
fn prepare(robot: &Robot, a: &SideArgs) -> Result<(Impairment, Key, NetOptions), String> {
    if let Some(d) = a.duration
        && !(d > 0.0 && d <= fulcrum_sim::run::MAX_MOTION_S)
    {
        return Err(format!("--duration {d}: must be longer than 0 and at most {} s", fulcrum_sim::run::MAX_MOTION_S));
    }
    if !(a.clock_offset_ms.abs() <= 3.6e6) {
        return Err(format!("--clock-offset-ms {}: must be within [-3600000, 3600000] (an hour)", a.clock_offset_ms));
    }
    let imp = a.impairment.impairment()?;
    a.impairment.check_staleness(robot, &imp)?;
    let (key, net) = a.net.open()?;
    Ok((imp, key, net))
}

/// The commands the slave counted, by what became of them.
#[derive(Serialize)]
struct Commands {
    received: u64,
    accepted: u64,
    rejected: BTreeMap<&'static str, u64>,
}

#[derive(Serialize)]
struct LinkReport {
    pauses: u64,
    faults: u64,
    longest_gap_ms: f64,
}

/// `fulcrum slave --json`.
#[derive(Serialize)]
struct SlaveReport {
    cycles: u64,
    overruns: u64,
    commands: Commands,
    link: LinkReport,
    state: OperatingState,
    max_tip_motion_while_disengaged_mm: f64,
    /// The largest change of the pose setpoint's position from one cycle to the next (mm): a
    /// jump (an accepted forged command, an engagement without re-anchoring) shows here.
    max_setpoint_step_mm: f64,
    /// The largest force of the tissue on the tool (N; `null` without `--tissue`).
    max_contact_force_n: Option<f64>,
    /// Log messages dropped because the log's writer fell behind (`null` without `--log`).
    log_dropped_messages: Option<u64>,
    /// The guard between the arms, in a setup (`null` without `--setup`).
    guard: Option<GuardReport>,
    realtime: String,
}

/// What the guard between the arms of a setup did in one arm's slave.
#[derive(Serialize)]
struct GuardReport {
    /// Each other arm's reports this slave took, by arm and report (`measured_js`,
    /// `setpoint_js`): accepted, and refused by reason (as the commands).
    heard: BTreeMap<String, BTreeMap<&'static str, Commands>>,
    /// The least distance of this arm's measured bodies to another arm's (mm; `null` if no other
    /// arm was ever known), and the two parts.
    min_distance_mm: Option<f64>,
    closest_parts: String,
    /// Cycles whose setpoint the guard held (clamped at the warning distance).
    clamped_cycles: u64,
    /// The guard's events: `setpoint_proximity` (clamp), `proximity` and `arm_silent` (pause).
    events: BTreeMap<String, u64>,
}

/// A receiver's counts, as the report gives them: `received` and `accepted` are the frames, the
/// rejections by reason with the receiving end's oversize (malformed) and overflow.
fn counts(r: &fulcrum_link::Receiver, d: &fulcrum_link::net::Dropped) -> Commands {
    let oversize = d.oversize.load(Ordering::Relaxed);
    let x = &r.rejected;
    Commands {
        received: r.received + oversize,
        accepted: r.accepted,
        rejected: BTreeMap::from([
            ("authentication", x.authentication),
            ("replayed", x.replayed),
            ("reordered", x.reordered),
            ("stale", x.stale),
            ("malformed", x.malformed + oversize),
            ("session", x.session),
            ("overflow", d.overflow.load(Ordering::Relaxed)),
        ]),
    }
}

/// `fulcrum slave`: the robot side, its plant the simulation on the wall clock.
pub fn slave(robot: &Robot, robot_given: bool, a: &SlaveArgs) -> Result<(), String> {
    let side = &a.side;
    // In a setup, this arm's robot and mapping.
    let setup = side_setup(side, robot_given)?;
    let arm = match &setup {
        Some(st) => Some(st.arms.iter().find(|x| x.name == side.net.arm).ok_or_else(|| {
            let names: Vec<&str> = st.arms.iter().map(|x| x.name.as_str()).collect();
            format!("--arm {}: the setup {} has the arms {}", side.net.arm, st.name, names.join(", "))
        })?),
        None => None,
    };
    let robot = arm.map_or(robot, |x| &x.robot);
    let (imp, key, net) = prepare(robot, side)?;
    let mut sw = SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    if let Some(x) = arm {
        sw.ws.remap(x.r_fm);
    }
    if let Some(arch) = side.architecture {
        sw.ws.control.force_feedback.architecture = arch;
    }
    sw.ws.link = SimLink { command: Impairment::default(), feedback: imp };
    sw.ws.link_key = Some(key);
    if let Some(name) = &a.tissue {
        let sc =
            Scenario::resolve(name, Hand::Right, None, &robot.master).map_err(|e| format!("--tissue {name}: {e}"))?;
        let t =
            sc.tissue().ok_or_else(|| format!("--tissue {name}: the scenario places no tissue (palpation does)"))?;
        sw.place(Some(t));
    }
    let mut log = match &a.log {
        Some(p) => {
            let file = File::create(p).map_err(|e| format!("--log {}: {e}", p.display()))?;
            let mut meta = BTreeMap::from([
                ("robot".to_string(), robot.description.robot.name.clone()),
                ("side".to_string(), "slave".to_string()),
                ("arm".to_string(), side.net.arm.clone()),
            ]);
            meta.extend(fulcrum_sim::identify::geometry(&robot.description));
            // On wall-clock time the loop never waits on the disk: a full queue drops and counts.
            Some(McapRecorder::new(BufWriter::new(file), &meta).map_err(|e| e.to_string())?.when_full(QueueFull::Drop))
        }
        None => None,
    };
    // Real time first: Zenoh's threads, started with the session, take this thread's scheduling.
    let rt = request_realtime();
    let mut link = NetLink::open(&net, &side.net.arm, Direction::Feedback).map_err(|e| e.to_string())?;
    let topics = REPORTS
        .iter()
        .map(|r| link.add_topic(&fulcrum_link::net::key(&side.net.arm, r)))
        .collect::<Result<Vec<usize>, _>>()
        .map_err(|e| e.to_string())?;
    let mut reporter = Reporter::default();
    // In a setup, the guard between the arms: every other arm's `measured_js` and `setpoint_js`,
    // each on its own queue and judged by its own receiver.
    let mut guard = match (&setup, arm) {
        (Some(st), Some(x)) => {
            let me = st.arms.iter().position(|y| y.name == x.name).expect("the arm is the setup's");
            Some(ArmGuard::new(st.clone(), me).map_err(|e| e.to_string())?)
        }
        _ => None,
    };
    // Each: the arm's index, the report's name, its subscription, its receiver.
    let mut neighbours: Vec<(usize, &str, usize, fulcrum_link::Receiver)> = Vec::new();
    if let (Some(st), Some(x)) = (&setup, arm) {
        for (k, other) in st.arms.iter().enumerate().filter(|(_, y)| y.name != x.name) {
            for name in ["measured_js", "setpoint_js"] {
                let sub = link.subscribe(&fulcrum_link::net::key(&other.name, name)).map_err(|e| e.to_string())?;
                neighbours.push((k, name, sub, fulcrum_link::Receiver::default()));
            }
        }
    }
    let stop = stop_flag()?;
    eprintln!("slave {}: {rt}", side.net.arm);
    eprintln!("slave {}: waiting for the master on fulcrum/{}/servo_cp", side.net.arm, side.net.arm);
    let mut arm_state = ArmState { safe: sw.initial_state(side.seed, None), guard: Default::default() };
    let mut events = Vec::with_capacity(256);
    let (mut mark, mut safety_mark) = (0, 0);
    let mut runner = Runner::new(Duration::from_secs_f64(sw.ws.dt));
    let start = Instant::now();
    let end = side.duration.map(Duration::from_secs_f64);
    let (mut anchor, mut max_motion): (Option<Vector3<f64>>, f64) = (None, 0.0);
    let mut was_engaged = false;
    let mut last_setpoint = arm_state.safe.ws.slave.setpoint_cp.p;
    let mut max_step: f64 = 0.0;
    let mut max_force: f64 = 0.0;
    let mut shown = (arm_state.safe.ws.slave.machine.state, false);
    let (mut told, mut told_safety) = (0, 0);
    let mut arrived = Vec::with_capacity(MAX_FRAMES_PER_CYCLE);
    let mut heard = Vec::with_capacity(MAX_FRAMES_PER_CYCLE);
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| start.elapsed() < e) {
        take_arrived(&mut arrived, &mut || link.try_receive().map(|a| a.frame));
        let now = side.clock();
        let send = &mut |f: &Frame| {
            link.send(f);
        };
        match &mut guard {
            Some(g) => {
                // What the other arms reported since the last cycle, then the guard's snapshot.
                for (k, _, sub, rx) in &mut neighbours {
                    take_arrived(&mut heard, &mut || link.try_receive_from(*sub).map(|a| a.frame));
                    for f in &heard {
                        if let Ok(m) = sw.ws.take(rx, f, Direction::Feedback, now) {
                            g.hear(*k, &m);
                        }
                    }
                }
                g.prepare(&arm_state, now);
                slave_tick_with(&sw.ws, &g.stage(&sw), &mut arm_state, now, &arrived, send, &mut events);
            }
            None => slave_tick(&sw, &mut arm_state.safe, now, &arrived, send, &mut events),
        }
        let s = &mut arm_state.safe;
        for e in &events[told..] {
            if let fulcrum_sim::workstation::Event::EngageRefused { reason } = &e.event {
                eprintln!("slave {}: engagement refused: {reason}", side.net.arm);
            }
        }
        told = events.len();
        // The guard's events, as they happen: what stopped the arm, and why.
        for e in &s.events[told_safety..] {
            if e.check.is_between_arms() {
                eprintln!(
                    "slave {}: {:.3} s: {:?} {}: {:.4} against {:.4} ({:?})",
                    side.net.arm,
                    start.elapsed().as_secs_f64(),
                    e.check,
                    e.what,
                    e.value,
                    e.limit,
                    e.response
                );
            }
        }
        told_safety = s.events.len();
        reporter.reports(&sw.ws, &mut s.ws, now, &mut |k, f| {
            link.send_on(topics[k], f);
        });
        // The tip's motion while teleoperation is off, once it has been on: what a killed master
        // or a cut link can do to the patient.
        let engaged = s.ws.slave.machine.teleop_engaged;
        was_engaged |= engaged;
        if engaged {
            anchor = None;
        } else if was_engaged {
            let a = *anchor.get_or_insert(s.tip);
            max_motion = max_nan(max_motion, (s.tip - a).norm());
        }
        max_step = max_nan(max_step, (s.ws.slave.setpoint_cp.p - last_setpoint).norm());
        let f = &s.ws.slave.measured_cf;
        max_force = max_nan(max_force, (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        last_setpoint = s.ws.slave.setpoint_cp.p;
        let now = (s.ws.slave.machine.state, engaged);
        if now != shown {
            eprintln!(
                "slave {}: {:.3} s: {:?}{}",
                side.net.arm,
                start.elapsed().as_secs_f64(),
                now.0,
                if now.1 { ", teleoperation engaged" } else { "" }
            );
            shown = now;
        }
        if let Some(rec) = &mut log {
            rec.record(&sw.ws, &s.ws, &events[mark..]).map_err(|e| e.to_string())?;
            rec.record_safety(&s.events[safety_mark..]).map_err(|e| e.to_string())?;
            mark = events.len();
            safety_mark = s.events.len();
        }
        runner.wait();
    }
    // Counted before the end's flush, which waits for the writer (no deadline then).
    let log_dropped_messages = log.as_ref().map(McapRecorder::dropped_messages);
    if let Some(rec) = log {
        rec.finish().map_err(|e| e.to_string())?;
    }
    let s = &arm_state.safe;
    let r = &s.ws.slave.receiver;
    let guard = match (&guard, &setup) {
        (Some(g), Some(st)) => {
            let mut heard: BTreeMap<String, BTreeMap<&str, Commands>> = BTreeMap::new();
            for (k, name, sub, rx) in &neighbours {
                let c = counts(rx, link.dropped_from(*sub).expect("a subscription of the link"));
                heard.entry(st.arms[*k].name.clone()).or_default().insert(name, c);
            }
            let (d, parts) = g.closest();
            // By the checks' names in the log (`arm_silent`, ...), none left out.
            let name = |c: Check| serde_json::to_value(c).ok().and_then(|v| v.as_str().map(str::to_string));
            let mut events: BTreeMap<String, u64> =
                Check::BETWEEN_ARMS.iter().filter_map(|c| Some((name(*c)?, 0))).collect();
            for e in s.events.iter().filter(|e| e.check.is_between_arms()) {
                *events.entry(name(e.check).unwrap_or_default()).or_default() += 1;
            }
            Some(GuardReport {
                heard,
                min_distance_mm: d.is_finite().then_some(d * 1e3),
                closest_parts: parts.to_string(),
                clamped_cycles: arm_state.guard.clamped_cycles,
                events,
            })
        }
        _ => None,
    };
    let commands = counts(r, &link.dropped);
    link.close();
    let report = SlaveReport {
        cycles: s.ws.cycle,
        overruns: runner.overruns,
        commands,
        link: LinkReport {
            pauses: s.ws.slave.link_pauses,
            faults: s.ws.slave.link_faults,
            longest_gap_ms: r.longest_gap * 1e3,
        },
        state: s.ws.slave.machine.state,
        max_tip_motion_while_disengaged_mm: max_motion * 1e3,
        max_setpoint_step_mm: max_step * 1e3,
        max_contact_force_n: a.tissue.is_some().then_some(max_force),
        log_dropped_messages,
        guard,
        realtime: rt,
    };
    print_report(&report, side.json, || {
        format!(
            "slave {}: {} cycles, {} overruns; commands {} received, {} accepted; link pauses {}, faults {}; state {:?}",
            side.net.arm,
            report.cycles,
            report.overruns,
            report.commands.received,
            report.commands.accepted,
            report.link.pauses,
            report.link.faults,
            report.state
        ) + &report.max_contact_force_n.map_or(String::new(), |f| format!("; tissue force at most {f:.3} N"))
            + &report
                .log_dropped_messages
                .filter(|&n| n > 0)
                .map_or(String::new(), |n| format!("; {n} log messages dropped (the disk fell behind)"))
    })
}

fn print_report<T: Serialize>(r: &T, json: bool, text: impl FnOnce() -> String) -> Result<(), String> {
    if json {
        println!("{}", serde_json::to_string_pretty(r).map_err(|e| e.to_string())?);
    } else {
        println!("{}", text());
    }
    Ok(())
}

#[derive(Serialize)]
struct RoundTrip {
    p50: f64,
    p99: f64,
    p999: f64,
}

/// `fulcrum master --json`.
#[derive(Serialize)]
struct MasterReport {
    cycles: u64,
    sent: u64,
    feedback_received: u64,
    round_trip_ms: RoundTrip,
    clock: ClockReport,
    overruns: u64,
    /// The slave's state as the console last heard of it (`null`: never heard).
    state: Option<OperatingState>,
    teleop_engaged: bool,
    /// Engagements the slave refused (wrapping at 256; the slave's standard error and log say why).
    engage_refusals: u8,
    /// The largest force feedback's force on the hand (N; CRTK `servo_cf`).
    max_hand_force_n: f64,
    realtime: String,
}

/// The master's measure of the slave's clock (`fulcrum_link::clock`).
#[derive(Serialize)]
struct ClockReport {
    /// The slave's clock less the master's, as the master corrects for it (ms).
    offset_ms: f64,
    /// What the exchanges prove about it (ms; `null` before any).
    bounds_ms: Option<[f64; 2]>,
    /// Exchanges measured.
    samples: u64,
}

/// Cycles the master sends with the clutch released before it leaves (20 ms at 1 kHz).
const RELEASE_CYCLES: u32 = 20;

/// One arm's master side in the console process: its workstation's master half, its scenario,
/// its link, and what it has seen.
struct MasterArm {
    name: String,
    ws: Workstation,
    s: fulcrum_sim::WorkstationState,
    sc: Scenario,
    link: NetLink,
    operator: ScriptedOperator,
    sent: u64,
    last_echo: f64,
    rtts: Vec<f64>,
    shown: Option<(OperatingState, bool, bool)>,
    refusals: u8,
    max_hand: f64,
    arrived: Vec<Frame>,
}

impl MasterArm {
    /// One servo cycle: the hand, the command sent, the feedback taken; `engage: false` lets go
    /// of the clutch.
    fn tick(&mut self, side: &SideArgs, release: bool) {
        let t = self.ws.time(&self.s);
        let mut input = fulcrum_sim::run::operator_input(&self.ws, &self.sc, t);
        if release {
            input = OperatorInput { engage: false, ..input };
        } else {
            self.operator.operate(&self.ws, &mut self.s, &mut input, t);
        }
        let link = &self.link;
        take_arrived(&mut self.arrived, &mut || link.try_receive().map(|a| a.frame));
        let now = side.clock();
        let sent = &mut self.sent;
        master_tick(&self.ws, &mut self.s, &input, now, &self.arrived, &mut |f: &Frame| {
            if link.send(f) {
                *sent += 1;
            }
        });
        if release {
            return;
        }
        let f = &self.s.master.servo_cf;
        self.max_hand = max_nan(self.max_hand, (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        // The round trip of each exchange the master side measured the clocks on: a command of
        // its own that the slave's feedback echoed, once.
        if let Some((t1, t4)) = self.s.master.clock.last_exchange
            && t1 > self.last_echo
        {
            self.rtts.push((t4 - t1) * 1e3);
            self.last_echo = t1;
        }
        if let Some(fb) = self.s.master.feedback {
            let view = Some((fb.state, fb.is_homed, fb.teleop_engaged));
            if view != self.shown {
                eprintln!(
                    "master {}: slave {:?}{}{}",
                    self.name,
                    fb.state,
                    if fb.is_homed { ", homed" } else { "" },
                    if fb.teleop_engaged { ", teleoperation engaged" } else { "" }
                );
                self.shown = view;
            }
            if fb.engage_refusals != self.refusals {
                self.refusals = fb.engage_refusals;
                eprintln!("master {}: the slave refused to engage (its standard error and log say why)", self.name);
            }
        }
    }

    fn report(mut self, overruns: u64, rt: &str) -> MasterReport {
        self.link.close();
        self.rtts.sort_by(f64::total_cmp);
        let (s, rtts) = (&self.s, &self.rtts);
        let fb = s.master.feedback;
        MasterReport {
            cycles: s.cycle,
            sent: self.sent,
            feedback_received: s.master.receiver.accepted,
            round_trip_ms: RoundTrip {
                p50: quantile(rtts, 0.5),
                p99: quantile(rtts, 0.99),
                p999: quantile(rtts, 0.999),
            },
            clock: ClockReport {
                offset_ms: s.master.clock.offset() * 1e3,
                bounds_ms: s.master.clock.bounds().map(|(lo, hi)| [lo * 1e3, hi * 1e3]),
                samples: s.master.clock.samples,
            },
            overruns,
            state: fb.map(|f| f.state),
            teleop_engaged: fb.is_some_and(|f| f.teleop_engaged),
            engage_refusals: fb.map_or(0, |f| f.engage_refusals),
            max_hand_force_n: self.max_hand,
            realtime: rt.to_string(),
        }
    }
}

/// `fulcrum master --setup --json`: every arm's report.
#[derive(Serialize)]
struct MastersReport {
    setup: String,
    arms: BTreeMap<String, MasterReport>,
}

/// `fulcrum master`: the console, driven by a scenario as `fulcrum sim` is; with `--setup`, one
/// master side per arm of the setup, all in this process on one servo clock.
pub fn master(robot: &Robot, robot_given: bool, a: &MasterArgs) -> Result<(), String> {
    let side = &a.side;
    let setup = side_setup(side, robot_given)?;
    // (name, robot, mapping, scenario) of each arm this console drives.
    let mut plan: Vec<(String, Robot, Option<nalgebra::Matrix3<f64>>, Scenario)> = Vec::new();
    match &setup {
        None => {
            let hand = match a.hand {
                HandArg::Left => Hand::Left,
                HandArg::Right => Hand::Right,
            };
            let sc = Scenario::resolve(&a.scenario, hand, None, &robot.master).map_err(|e| e.to_string())?;
            plan.push((side.net.arm.clone(), robot.clone(), None, sc));
        }
        Some(st) => {
            use fulcrum_sim::setup::HandName;
            let base =
                |h| st.arms.iter().find(|x| x.hand == h).map_or(nalgebra::Matrix3::identity(), |x| x.master_base.r);
            let hands =
                Scenario::hands(&a.scenario, &st.arms[0].robot.master, [base(HandName::Left), base(HandName::Right)])
                    .map_err(|e| format!("--scenario: {e}"))?;
            for x in &st.arms {
                let sc = hands[(x.hand == HandName::Right) as usize].clone();
                plan.push((x.name.clone(), x.robot.clone(), Some(x.r_fm), sc));
            }
        }
    }
    let rt = request_realtime();
    let mut arms = Vec::with_capacity(plan.len());
    let mut motion: f64 = 0.0;
    for (name, robot, r_fm, sc) in plan {
        let (imp, key, net) = prepare(&robot, side)?;
        let mut ws = Workstation {
            link: SimLink { command: imp, feedback: Impairment::default() },
            link_key: Some(key),
            ..Workstation::new(robot).map_err(|e| e.to_string())?
        };
        if let Some(r) = r_fm {
            ws.remap(r);
        }
        if let Some(arch) = side.architecture {
            ws.control.force_feedback.architecture = arch;
        }
        let link = NetLink::open(&net, &name, Direction::Command).map_err(|e| e.to_string())?;
        eprintln!("master {name}: {rt}");
        let mut s = ws.initial_state(side.seed);
        // A new session for every start of the console: a restarted master is a new one.
        s.master.session = rand::random();
        fulcrum_sim::run::power_up(&ws, &mut s);
        motion = motion.max(side.duration.unwrap_or_else(|| fulcrum_sim::run::motion_start(&ws) + sc.duration()));
        let cycles = (motion / ws.dt) as usize + 1;
        arms.push(MasterArm {
            name,
            ws,
            s,
            sc,
            link,
            operator: ScriptedOperator::default(),
            sent: 0,
            last_echo: f64::NEG_INFINITY,
            rtts: Vec::with_capacity(cycles),
            shown: None,
            refusals: 0,
            max_hand: 0.0,
            arrived: Vec::with_capacity(MAX_FRAMES_PER_CYCLE),
        });
    }
    let dt = arms[0].ws.dt;
    if let Some(x) = arms.iter().find(|x| (x.ws.dt - dt).abs() > 1e-12) {
        return Err(format!("{}: the arms of a setup share one servo rate", x.name));
    }
    let stop = stop_flag()?;
    let mut runner = Runner::new(Duration::from_secs_f64(dt));
    let start = Instant::now();
    while !stop.load(Ordering::Relaxed) && start.elapsed().as_secs_f64() < motion {
        for x in &mut arms {
            x.tick(side, false);
        }
        runner.wait();
    }
    // The operator lets go of the clutch before leaving: the slave disengages as after a clutch,
    // then finds the link silent.
    for _ in 0..RELEASE_CYCLES {
        for x in &mut arms {
            x.tick(side, true);
        }
        runner.wait();
    }
    let overruns = runner.overruns;
    let reports: Vec<(String, MasterReport)> =
        arms.into_iter().map(|x| (x.name.clone(), x.report(overruns, &rt))).collect();
    let line = |name: &str, r: &MasterReport| {
        format!(
            "master {}: {} commands sent, {} feedback received, round trip p50 {:.2} ms p99 {:.2} ms p99.9 {:.2} ms, slave clock {:+.3} ms from this one, {} overruns; slave {:?}",
            name,
            r.sent,
            r.feedback_received,
            r.round_trip_ms.p50,
            r.round_trip_ms.p99,
            r.round_trip_ms.p999,
            r.clock.offset_ms,
            r.overruns,
            r.state
        )
    };
    match setup {
        None => {
            let (name, report) = reports.into_iter().next().expect("one arm");
            print_report(&report, side.json, || line(&name, &report))
        }
        Some(st) => {
            let text = reports.iter().map(|(n, r)| line(n, r)).collect::<Vec<_>>().join("\n");
            let all = MastersReport { setup: st.name.clone(), arms: reports.into_iter().collect() };
            print_report(&all, side.json, || text)
        }
    }
}

/// `fulcrum link echo`.
#[derive(Args)]
pub struct EchoArgs {
    #[command(flatten)]
    net: NetArgs,
    /// What to print: a report of the slave (measured_js, setpoint_cp, operating_state,
    /// setpoint_js), its feedback (measured_cp) or the master's commands (servo_cp).
    #[arg(long, default_value = "measured_js", value_name = "NAME")]
    topic: String,
    /// Stop after this many messages.
    #[arg(long, value_name = "N")]
    count: Option<u64>,
    /// Stop after this many seconds (default: at Ctrl-C, or at --count).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    duration: Option<f64>,
}

/// `fulcrum link echo`: opens every frame of one key expression with the pairing secret and
/// prints it as a JSON line; frames that do not open or decode are counted, and the counts
/// printed to stderr at the end.
pub fn echo(a: &EchoArgs) -> Result<(), String> {
    use fulcrum_link::Message;
    use std::io::Write;
    let names: Vec<String> = REPORTS
        .iter()
        .map(|r| r.to_string())
        .chain([Direction::Feedback, Direction::Command].map(|d| fulcrum_link::net::name_of(d).to_string()))
        .collect();
    if !names.contains(&a.topic) {
        return Err(format!("--topic {}: not one of {}", a.topic, names.join(", ")));
    }
    if let Some(d) = a.duration
        && !(d > 0.0 && d.is_finite())
    {
        return Err(format!("--duration {d}: must be a positive number of seconds"));
    }
    let (key, net) = a.net.open()?;
    let name = fulcrum_link::net::key(&a.net.arm, &a.topic);
    let link = NetLink::open_listener(&net, &name).map_err(|e| e.to_string())?;
    let stop = stop_flag()?;
    eprintln!("echo: listening on {name}");
    let (start, mut printed, mut refused) = (Instant::now(), 0u64, 0u64);
    let mut out = std::io::stdout().lock();
    let end = a.duration.map(Duration::from_secs_f64);
    while !stop.load(Ordering::Relaxed)
        && a.count.is_none_or(|n| printed < n)
        && end.is_none_or(|e| start.elapsed() < e)
    {
        let Some(arr) = link.receive_timeout(Duration::from_millis(50)) else { continue };
        let Some(m) = key.open(arr.frame.as_bytes()).ok().and_then(|f| Message::decode(f.as_bytes()).ok()) else {
            refused += 1;
            continue;
        };
        // Poses as `fulcrum kin` writes them (the 4x4 homogeneous matrix, row by row); a failed
        // sensor's NaN is JSON's null.
        let body = match m {
            Message::MeasuredJs(j) => serde_json::to_value(j),
            Message::SetpointJs(j) => serde_json::to_value(j),
            Message::OperatingState(o) => serde_json::to_value(o),
            Message::SetpointCp(p) => Ok(serde_json::json!({"setpoint_cp": p.setpoint_cp.to_rows()})),
            Message::Feedback(f) => Ok(serde_json::json!({"operating_state": f.state, "is_homed": f.is_homed,
                "is_busy": f.is_busy, "teleop_engaged": f.teleop_engaged, "measured_cp": f.measured_cp.to_rows(),
                "setpoint_cp": f.setpoint_cp.to_rows()})),
            Message::Command(c) => {
                Ok(serde_json::json!({"servo_cp": c.servo_cp.to_rows(), "grip": c.grip, "engage": c.engage,
                    "clock_offset": c.clock_offset}))
            }
        };
        let mut line = serde_json::json!({"topic": a.topic, "seq": m.seq(), "time": m.time(),
            "age_ms": (arr.at - m.time()) * 1e3});
        if let (Some(l), Ok(serde_json::Value::Object(b))) = (line.as_object_mut(), body) {
            l.extend(b);
        }
        if writeln!(out, "{line}").is_err() {
            break;
        }
        printed += 1;
    }
    eprintln!("echo: {printed} printed, {refused} refused (not sealed under the secret, or not a message)");
    link.close();
    Ok(())
}
