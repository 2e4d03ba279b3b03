//! A session on the workstation, as the paper's experiments ran it (Sec. V): power on, home,
//! engage, the surgeon's motion, and the measurements of eq. (44).
//!
//! Timeline: at `t = 0` the operator presses enable and home on the console; homing takes
//! `control.homing_duration`; after [`SETTLE_S`] more (and the time the presses take to cross an
//! impaired link, [`motion_start`]) the scenario's motion starts and the clutch
//! follows the scenario. A replay's first pose is reached during this prelude along a
//! minimum-jerk move from the master's zero configuration.

use std::collections::BTreeMap;

use fulcrum_kinematics::se3::{Se3, exp3, log3};
use fulcrum_link::StateCommand;
use fulcrum_plant::master_device::HandIntent;
use nalgebra::Matrix3;
use serde::Serialize;

use crate::metrics::{JointTracking, Measure, Trace, joint_tracking, unit};
use crate::record::{RecordError, Recorder};
use crate::scenario::{HandSample, Motion, Scenario};
use crate::workstation::{OperatorInput, TimedEvent, Workstation, WorkstationState};

/// Time between the end of homing and the start of the motion (s).
pub const SETTLE_S: f64 = 0.2;

/// Longest latency searched (s).
pub const MAX_LATENCY_S: f64 = 0.4;

/// The paper's eq. (44) and the latencies of Sec. V: joint, RMS error (mm or deg), latency (ms;
/// `None`: "less than 5 ms").
pub const PAPER: [(&str, f64, Option<f64>); 6] = [
    ("l0", 1.0, None),
    ("l1", 1.0, None),
    ("l2", 1.0, None),
    ("theta0", 1.1, None),
    ("theta1", 10.2, Some(135.0)),
    ("theta2", 0.2, None),
];

/// The bound the paper gives on every latency but the roll's (ms).
pub const PAPER_LATENCY_BOUND_MS: f64 = 5.0;

/// Options of a run.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    /// Length of the motion (s); `None`: the scenario's own.
    pub duration: Option<f64>,
    /// Seed of the sensor noise.
    pub seed: u64,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self { duration: None, seed: 1 }
    }
}

/// The paper's value for one joint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PaperValue {
    /// RMS error (mm or deg).
    pub rms_error: f64,
    /// Latency (ms), where the paper gives one.
    pub latency_ms: Option<f64>,
    /// Upper bound on the latency (ms), where the paper gives a bound.
    pub latency_below_ms: Option<f64>,
}

/// One joint of the summary, in the units of eq. (44). The tracking is measured as the paper
/// measured it, against the joint as the robot's own sensors see it (`measured_js`); the
/// `true_` fields measure it against the joint's true position.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct JointSummary {
    /// RMS tracking error, setpoint minus the measured joint.
    pub rms_error: f64,
    /// `mm` or `deg`.
    pub unit: &'static str,
    /// Latency (ms), measured from the setpoint and the measured joint.
    pub latency_ms: f64,
    /// Largest error, setpoint minus the measured joint.
    pub max_error: f64,
    /// RMS error left after aligning by the latency, against the measured joint.
    pub rms_error_aligned: f64,
    /// RMS tracking error, setpoint minus the joint's true position.
    pub true_rms_error: f64,
    /// Latency (ms), from the setpoint and the joint's true position.
    pub true_latency_ms: f64,
    /// RMS motion asked of the joint.
    pub motion_rms: f64,
    /// The paper's value, for the six joints of eq. (44).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper: Option<PaperValue>,
}

/// The summary of a run (`summary.json`, `fulcrum sim --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Robot name.
    pub robot: String,
    /// Scenario name.
    pub scenario: String,
    /// Simulated time of the whole run, prelude included (s).
    pub duration_s: f64,
    /// Simulated seconds per wall-clock second of the simulation loop (recording included; the
    /// measurements and the plots after it are not). The one field that differs between two runs.
    pub realtime_factor: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Servo cycles.
    pub cycles: u64,
    /// Time teleoperation was engaged (s).
    pub engaged_s: f64,
    /// The six joints of eq. (44).
    pub joints: BTreeMap<&'static str, JointSummary>,
    /// The gripper (jaw travel, mm).
    pub gripper: Option<JointSummary>,
    /// Servo cycles whose setpoint was clamped to the reachable set.
    pub clamped_setpoints: u64,
    /// The link between the two sides: its impairment and what crossed it.
    pub link: LinkSummary,
    /// What happened.
    pub events: Vec<TimedEvent>,
    /// Whether the safety system (watchdog, monitor, force limiter) ran: the default of
    /// `fulcrum sim`; `--no-safety` runs the paper's Fig. 12 as built.
    pub safety: bool,
    /// The safety system's events, when it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub safety_events: Option<Vec<fulcrum_safety::SafetyEvent>>,
    /// The fault injected, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault: Option<crate::safety::Fault>,
    /// Force feedback, in a run with it: its fields sit at the summary's top level.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub force_feedback: Option<ForceFeedbackSummary>,
    /// The supervisory mode, in a run of it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supervisory: Option<SupervisorySummary>,
}

/// A run of the supervisory mode in the summary (`docs/teleoperation.md`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SupervisorySummary {
    /// Goals the console sent (`move_cp`).
    pub goals_sent: u64,
    /// RMS over the commands the slave took while engaged of the distance between the setpoint
    /// it reached and the position the console had predicted for it (mm; this and the three
    /// below NaN, `null` in the JSON, when the run gave no sample).
    pub prediction_rms_mm: f64,
    /// The largest such distance (mm).
    pub prediction_max_mm: f64,
    /// RMS over the cycles of the distance by which the predicted position was ahead of the
    /// position the slave had confirmed (mm): what the prediction shows that the delay hides.
    pub lead_rms_mm: f64,
    /// The largest such distance (mm).
    pub lead_max_mm: f64,
}

impl Summary {
    /// The safety system's events that paused or stopped the slave.
    pub fn safety_stops(&self) -> usize {
        self.safety_events
            .iter()
            .flatten()
            .filter(|e| matches!(e.response, fulcrum_safety::Response::Stop | fulcrum_safety::Response::Pause))
            .count()
    }
}

/// A force-feedback run in the summary (`docs/teleoperation.md`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ForceFeedbackSummary {
    /// `control.force_feedback.architecture`.
    pub architecture: &'static str,
    /// Slave displacement per master displacement.
    pub motion_scale: f64,
    /// Hand force per tool force.
    pub force_scale: f64,
    /// The least energy that had entered the teleoperator through its two ports at any time of
    /// the run (J; negative: it made energy), the hand's weighted by motion over force scale.
    pub min_port_energy_j: f64,
    /// That energy at the end of the run (J).
    pub port_energy_j: f64,
    /// The least energy that had entered through the hand's port alone, the master's passivity
    /// observer's (J, unweighted; the lesser of its translation and rotation channels): all
    /// beyond the master's motors (link, slave, tissue) as one port, the time-domain passivity
    /// approach's measure. Negative: the hand got back more than it gave.
    pub min_master_port_energy_j: f64,
    /// The energy the passivity controller's damping took out of the hand's motion (J; zero
    /// but under `tdpa`).
    pub passivity_dissipated_j: f64,
    /// The largest kinetic energy the master (with the hand, weighted as the hand's port) and the
    /// slave held at once (J): a passive teleoperator's port energy stays above minus this.
    pub max_kinetic_energy_j: f64,
    /// `min_port_energy_j >= -max_kinetic_energy_j`: the teleoperator gave back no more than it
    /// could have stored.
    pub passive: bool,
    /// The largest force the master applied to the hand (N).
    pub max_hand_force_n: f64,
    /// The largest force of the tissue on the tool (N).
    pub max_contact_force_n: f64,
}

/// The link in a run's summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinkSummary {
    /// The impairment (s and probabilities, each direction).
    pub impairment: fulcrum_link::sim::SimLink,
    /// Commands (master to slave): what the link did.
    pub commands: fulcrum_link::sim::DirectionStats,
    /// Feedback (slave to master): what the link did.
    pub feedback: fulcrum_link::sim::DirectionStats,
    /// Commands the slave accepted.
    pub commands_accepted: u64,
    /// Commands the slave dropped, by reason.
    pub commands_rejected: fulcrum_link::receiver::Rejected,
    /// Times the link's silence paused the slave.
    pub pauses: u64,
    /// Times it put the slave in FAULT.
    pub faults: u64,
    /// The longest time between two accepted commands (ms).
    pub longest_gap_ms: f64,
}

/// Everything a run produces.
#[derive(Clone, Debug)]
pub struct RunOutput {
    /// The summary.
    pub summary: Summary,
    /// The tracking trace.
    pub trace: Trace,
    /// The final state.
    pub state: WorkstationState,
}

/// The longest motion a run takes (s): an hour of surgery. A run keeps its tracking trace in
/// memory, about 120 bytes a servo cycle (430 MB for an hour at 1 kHz).
pub const MAX_MOTION_S: f64 = 3600.0;

/// The motion's length (s), refused when it is longer than [`MAX_MOTION_S`] or not positive; says
/// where the length came from (`--duration` or the scenario).
pub fn motion_duration(scenario: &Scenario, opts: &RunOptions) -> Result<f64, String> {
    let (d, from) = match opts.duration {
        Some(d) => (d, format!("--duration {d}")),
        None => (scenario.duration(), format!("scenario `{}` lasts {} s", scenario.name, scenario.duration())),
    };
    if !(d > 0.0 && d <= MAX_MOTION_S) {
        return Err(format!(
            "{from}: a run's motion must be longer than 0 and at most {MAX_MOTION_S} s (its trace is kept in memory, about 120 bytes a servo cycle)"
        ));
    }
    Ok(d)
}

/// Number of servo cycles of a run.
pub fn total_cycles(ws: &Workstation, scenario: &Scenario, opts: &RunOptions) -> u64 {
    let motion = opts.duration.unwrap_or_else(|| scenario.duration());
    ((motion_start(ws) + motion) / ws.dt).round() as u64
}

/// When the motion starts (s): after homing and [`SETTLE_S`], and after the console's two presses
/// (enable, then home once enable is acknowledged) have crossed an impaired link: twice the
/// command direction's worst delay and once the feedback's.
pub fn motion_start(ws: &Workstation) -> f64 {
    let worst = |i: &fulcrum_link::sim::Impairment| i.delay + i.jitter;
    ws.control.homing_duration + SETTLE_S + 2.0 * worst(&ws.link.command) + worst(&ws.link.feedback)
}

/// The hand at time `t` of the run.
pub fn hand_at(ws: &Workstation, scenario: &Scenario, t: f64) -> HandSample {
    let t0 = motion_start(ws);
    if t >= t0 {
        let h = scenario.sample(&ws.handle_home, t - t0);
        if !matches!(scenario.motion, Motion::Script(..)) {
            return h;
        }
        // A script's rotations are the wrist's, from the instrument's straight-wrist pose: turn
        // them into the handle orientation that asks for it, and its rate by a difference.
        let dt = 1e-4;
        let later = scenario.sample(&ws.handle_home, t - t0 + dt);
        let (r, r_later) = (straight_wrist_handle(ws, &h.pose), straight_wrist_handle(ws, &later.pose));
        let w = r * log3(&(r.transpose() * r_later)) / dt;
        return HandSample { pose: Se3::new(r, h.pose.p), angular_velocity: w, ..h };
    }
    // Prelude: from the master's zero configuration to the scenario's first pose.
    let start = scenario.start_pose(&ws.handle_home);
    let home = ws.handle_home;
    let (s, ds) = crate::scenario::min_jerk(t / t0);
    let ds = ds / t0;
    let w = log3(&(home.r.transpose() * start.r));
    let r = if w.norm() > 0.0 { home.r * exp3(&(w / w.norm()), w.norm() * s) } else { home.r };
    let first = scenario.sample(&ws.handle_home, 0.0);
    HandSample {
        pose: Se3::new(r, home.p + (start.p - home.p) * s),
        velocity: (start.p - home.p) * ds,
        angular_velocity: home.r * w * ds,
        grip: first.grip * s,
        engaged: false,
        phase: 0,
    }
}

/// The handle orientation that asks for the tool at its home orientation carried by the slave's
/// arm to the mapped position, turned by the script's wrist rotation `R_delta` (`pose.r = home.r
/// R_delta`) about the tool's own axes: the stylus's roll turns about the gripper's axis, the
/// handle's yaw about the wrist's yaw axis. The arm
/// swings from its home direction without twist (the rotation about the common normal of the two
/// directions), carrying the tool's home orientation with it. The position mapping is the one of an engagement at the home poses.
pub fn straight_wrist_handle(ws: &Workstation, pose: &Se3) -> Matrix3<f64> {
    let t = &ws.teleop;
    let r_delta = ws.handle_home.r.transpose() * pose.r;
    let p_s = ws.home_pose.p + t.r_fm * (pose.p - ws.handle_home.p) * t.position_scale;
    let n = p_s.normalize();
    // The arm's direction at home: from the fulcrum to the tool frame.
    let z = ws.home_pose.p.normalize();
    let axis = z.cross(&n);
    let r_arm = if axis.norm() > 1e-12 {
        exp3(&axis.normalize(), z.dot(&n).clamp(-1.0, 1.0).acos()) * ws.home_pose.r
    } else {
        ws.home_pose.r
    };
    // The wrist's rotation about the tool's own axes (the stylus about the gripper's axis), then
    // the handle that asks for it: R_tool = r_fm R_h r_ht.
    let r_tool = r_arm * ws.handle_to_tool * r_delta * ws.handle_to_tool.transpose();
    t.r_fm.transpose() * r_tool * t.r_handle_tool.transpose()
}

/// The operator's input at time `t` of a run: the scenario's hand, grip and clutch.
pub fn operator_input(ws: &Workstation, scenario: &Scenario, t: f64) -> OperatorInput {
    let h = hand_at(ws, scenario, t);
    OperatorInput {
        hand: HandIntent { pose: h.pose, velocity: h.velocity, angular_velocity: h.angular_velocity },
        grip: h.grip,
        engage: h.engaged,
        mark_goal: false,
    }
}

/// The operator powers the slave and homes it from the console, as at the start of every run:
/// the two presses cross the link; refusals are the slave's events.
pub fn power_up(ws: &Workstation, s: &mut WorkstationState) {
    ws.request(s, StateCommand::Enable);
    ws.request(s, StateCommand::Home);
}

/// Runs a scenario, recording every cycle; `progress(done, total)` is called every 1000 cycles.
pub fn run<R: Recorder>(
    ws: &Workstation,
    scenario: &Scenario,
    opts: &RunOptions,
    recorder: &mut R,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, RecordError> {
    let mut s = ws.initial_state(opts.seed);
    let events = Vec::with_capacity(64);
    power_up(ws, &mut s);
    let cycle = |s: &mut _, input: &_, ev: &mut _| ws.cycle(s, input, ev);
    let (events, trace, wall) = drive(ws, scenario, opts, &mut s, events, |s| (s, &[]), cycle, recorder, progress)?;
    let mut summary = summarise(ws, scenario, opts, &s, &trace, events);
    summary.realtime_factor = summary.duration_s / wall.max(1e-9);
    Ok(RunOutput { summary, trace, state: s })
}

/// How a session is run: with the safety system (the default) or without it, a fault injected,
/// the in-process link's impairment.
#[derive(Clone, Copy, Debug)]
pub struct SessionOptions {
    /// Run the heartbeat watchdog, the safety monitor and the force limiter.
    pub safety: bool,
    /// A fault injected (only with the safety system).
    pub fault: Option<crate::safety::Fault>,
    /// The in-process link's impairment, both directions.
    pub link: fulcrum_link::sim::SimLink,
    /// The force feedback's architecture in place of the robot file's
    /// (`control.force_feedback.architecture`).
    pub architecture: Option<fulcrum_control::force_feedback::Architecture>,
}

impl SessionOptions {
    /// Sets a workstation's link impairment and force feedback as the session asks.
    pub fn apply(&self, ws: &mut Workstation) {
        ws.link = self.link;
        if let Some(a) = self.architecture {
            ws.control.force_feedback.architecture = a;
        }
    }
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self { safety: true, fault: None, link: Default::default(), architecture: None }
    }
}

/// A session as `fulcrum sim` runs it: the workstation built from `robot` (with its safety system
/// unless `session.safety` is false), the scenario run, every cycle recorded. An attack on the
/// link seals the in-process link under a pairing secret drawn from the seed, as between the two
/// processes. A scenario that places tissue runs with it in the workspace (the safety system's
/// stage models the contact, so such a scenario needs it). Every front end (the command line,
/// Python) runs a session through here.
pub fn simulate<R: Recorder>(
    robot: &fulcrum_kinematics::Robot,
    scenario: &Scenario,
    opts: &RunOptions,
    session: &SessionOptions,
    recorder: &mut R,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, String> {
    motion_duration(scenario, opts)?;
    if session.safety {
        let mut sw = crate::safety::SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
        session.apply(&mut sw.ws);
        sw.place(scenario.tissue());
        if session.fault.is_some_and(|f| f.kind.is_attack()) {
            sw.ws.link_key = Some(crate::safety::simulated_pairing(opts.seed));
        }
        run_safe(&sw, scenario, opts, session.fault, recorder, progress).map_err(|e| e.to_string())
    } else {
        if session.fault.is_some() {
            return Err("a fault is injected only with the safety system running".into());
        }
        if scenario.tissue().is_some() {
            return Err(format!(
                "scenario `{}` presses on tissue, whose contact the safety system's stage models: run it with the safety system",
                scenario.name
            ));
        }
        let ws = session_workstation(robot, session)?;
        run(&ws, scenario, opts, recorder, progress).map_err(|e| e.to_string())
    }
}

/// The workstation a session of [`simulate`] runs on (its servo period and link, for the number of
/// cycles and the progress bar).
pub fn session_workstation(robot: &fulcrum_kinematics::Robot, session: &SessionOptions) -> Result<Workstation, String> {
    let mut ws = Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
    session.apply(&mut ws);
    Ok(ws)
}

/// Runs a scenario on the workstation with its safety system (watchdog, monitor, force limiter),
/// with `fault` injected if given; the safety events go to the recorder and the summary.
pub fn run_safe<R: Recorder>(
    sw: &crate::safety::SafeWorkstation,
    scenario: &Scenario,
    opts: &RunOptions,
    fault: Option<crate::safety::Fault>,
    recorder: &mut R,
    progress: impl FnMut(u64, u64),
) -> Result<RunOutput, RecordError> {
    let ws = &sw.ws;
    let mut s = sw.initial_state(opts.seed, fault);
    let events = Vec::with_capacity(64);
    power_up(ws, &mut s.ws);
    let cycle = |s: &mut _, input: &_, ev: &mut _| sw.cycle(s, input, ev);
    let (events, trace, wall) =
        drive(ws, scenario, opts, &mut s, events, |s| (&s.ws, &s.events), cycle, recorder, progress)?;
    let mut summary = summarise(ws, scenario, opts, &s.ws, &trace, events);
    summary.realtime_factor = summary.duration_s / wall.max(1e-9);
    summary.safety = true;
    summary.safety_events = Some(s.events);
    summary.fault = fault;
    Ok(RunOutput { summary, trace, state: s.ws })
}

/// The loop of a run, with or without the safety system, after power-up (whose `events` the
/// first record carries): per cycle the operator's input, one cycle, the record of its events
/// (the workstation's and, through `view`, the safety system's) and the trace. Returns the
/// workstation's events, the trace and the wall time of the loop (s).
#[allow(clippy::too_many_arguments)]
fn drive<S, R: Recorder>(
    ws: &Workstation,
    scenario: &Scenario,
    opts: &RunOptions,
    s: &mut S,
    mut events: Vec<TimedEvent>,
    view: impl for<'a> Fn(&'a S) -> (&'a WorkstationState, &'a [fulcrum_safety::SafetyEvent]),
    mut cycle: impl FnMut(&mut S, &OperatorInput, &mut Vec<TimedEvent>),
    recorder: &mut R,
    mut progress: impl FnMut(u64, u64),
) -> Result<(Vec<TimedEvent>, Trace, f64), RecordError> {
    let total = total_cycles(ws, scenario, opts);
    let mut trace = new_trace(ws);
    let (mut mark, mut safety_mark) = (0, 0);
    let start = std::time::Instant::now();
    for _ in 0..total {
        let t = ws.time(view(s).0);
        let input = operator_input(ws, scenario, t);
        cycle(s, &input, &mut events);
        let (w, safety) = view(s);
        recorder.record(ws, w, &events[mark..])?;
        recorder.record_safety(&safety[safety_mark..])?;
        mark = events.len();
        safety_mark = safety.len();
        trace_cycle(ws, w, t, &mut trace);
        if w.cycle.is_multiple_of(1000) {
            progress(w.cycle, total);
        }
    }
    let wall = start.elapsed().as_secs_f64();
    progress(total, total);
    Ok((events, trace, wall))
}

/// An empty trace for a run on `ws` (with the ports' signals when it runs force feedback).
pub(crate) fn new_trace(ws: &Workstation) -> Trace {
    let mut trace = Trace::default();
    let ff = &ws.control.force_feedback;
    if ff.on() {
        trace.ports = Some(crate::metrics::PortTrace::new(ws.control.teleop.position_scale, ff.force_scale));
    }
    if ff.architecture == fulcrum_control::force_feedback::Architecture::Supervisory {
        trace.prediction = Some(Default::default());
    }
    trace
}

/// The trace of one cycle that began at `t`: tracking, and the ports' signals.
pub(crate) fn trace_cycle(ws: &Workstation, w: &WorkstationState, t: f64, trace: &mut Trace) {
    trace.push(t, w.slave.setpoint, w.slave.measured, w.slave.actual, w.slave.machine.teleop_engaged);
    if let Some(p) = &mut trace.ports {
        let kinetic = (ws.plant.master.kinetic_energy(&w.master.device), ws.plant.kinetic_energy(&w.slave.plant));
        p.push(&w.master.servo_cf, &w.master.measured_cv, &w.slave.measured_cf, &w.slave.measured_cv, ws.dt, kinetic);
    }
    if let Some(p) = &mut trace.prediction {
        let (m, sl) = (&w.master, &w.slave);
        let confirmed = m.feedback.as_ref().map(|fb| fb.measured_cp.p);
        p.push(
            (m.seq, m.predicted_cp.map(|g| g.p), confirmed),
            (sl.receiver.last_seq, sl.machine.teleop_engaged.then_some(sl.setpoint_cp.p)),
        );
    }
}

/// The summary of a finished run (the real-time factor left at 0: [`run`] times its loop).
pub fn summarise(
    ws: &Workstation,
    scenario: &Scenario,
    opts: &RunOptions,
    s: &WorkstationState,
    trace: &Trace,
    events: Vec<TimedEvent>,
) -> Summary {
    let max_lag = (MAX_LATENCY_S / ws.dt).round() as usize;
    let empty = JointTracking { rms: 0.0, max: 0.0, latency: 0.0, rms_aligned: 0.0, motion_rms: 0.0 };
    let entry = |k: usize, paper: Option<PaperValue>| {
        let jt = joint_tracking(trace, Measure::Sensors, k, ws.dt, max_lag).unwrap_or(empty);
        let truth = joint_tracking(trace, Measure::Truth, k, ws.dt, max_lag).unwrap_or(empty);
        let (u, f) = unit(k);
        JointSummary {
            rms_error: jt.rms * f,
            unit: u,
            latency_ms: jt.latency * 1e3,
            max_error: jt.max * f,
            rms_error_aligned: jt.rms_aligned * f,
            true_rms_error: truth.rms * f,
            true_latency_ms: truth.latency * 1e3,
            motion_rms: jt.motion_rms * f,
            paper,
        }
    };
    let joints = PAPER
        .iter()
        .enumerate()
        .map(|(k, (name, rms, lat))| {
            let paper = PaperValue {
                rms_error: *rms,
                latency_ms: *lat,
                latency_below_ms: if lat.is_none() { Some(PAPER_LATENCY_BOUND_MS) } else { None },
            };
            (*name, entry(k, Some(paper)))
        })
        .collect();
    Summary {
        robot: ws.robot.description.robot.name.clone(),
        scenario: scenario.name.clone(),
        duration_s: s.cycle as f64 * ws.dt,
        realtime_factor: 0.0,
        seed: opts.seed,
        cycles: s.cycle,
        engaged_s: trace.engaged_cycles() as f64 * ws.dt,
        joints,
        gripper: (trace.engaged_cycles() > 0).then(|| entry(6, None)),
        clamped_setpoints: s.slave.teleop.clamped,
        link: LinkSummary {
            impairment: ws.link,
            commands: s.link.stats[0],
            feedback: s.link.stats[1],
            commands_accepted: s.slave.receiver.accepted,
            commands_rejected: s.slave.receiver.rejected,
            pauses: s.slave.link_pauses,
            faults: s.slave.link_faults,
            longest_gap_ms: s.slave.receiver.longest_gap * 1e3,
        },
        events,
        safety: false,
        safety_events: None,
        fault: None,
        supervisory: trace.prediction.as_ref().map(|p| {
            // No sample is no measure: NaN (null in the JSON), not a perfect 0.
            let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt() * 1e3;
            let max = |v: &[f64]| {
                if v.is_empty() { f64::NAN } else { v.iter().copied().fold(0.0, crate::metrics::max_nan) * 1e3 }
            };
            SupervisorySummary {
                goals_sent: s.master.goals_sent,
                prediction_rms_mm: rms(&p.errors),
                prediction_max_mm: max(&p.errors),
                lead_rms_mm: rms(&p.leads),
                lead_max_mm: max(&p.leads),
            }
        }),
        force_feedback: trace.ports.as_ref().map(|p| {
            // NaN (a signal that failed) wins: the summary does not hide it.
            let max = |k: usize| p.forces.iter().map(|f| f[k]).fold(0.0, crate::metrics::max_nan);
            ForceFeedbackSummary {
                architecture: ws.control.force_feedback.architecture.name(),
                motion_scale: p.energy.motion_scale,
                force_scale: p.energy.force_scale,
                min_port_energy_j: p.energy.min,
                port_energy_j: p.energy.energy,
                min_master_port_energy_j: s.master.passivity.min,
                passivity_dissipated_j: s.master.passivity.dissipated,
                max_kinetic_energy_j: p.kinetic_max,
                passive: p.energy.min >= -p.kinetic_max,
                max_hand_force_n: max(0),
                max_contact_force_n: max(1),
            }
        }),
    }
}
