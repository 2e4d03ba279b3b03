//! The independent safety monitor of Fig. 11 and Sec. VI-B: its own path to the sensors (the
//! encoder lines decoded with its own copy of the transmissions, the analog lines through its own
//! calibration, and redundant joint-side sensors), its own copy of the limits, and its own
//! forward kinematics. It does not trust the controller's numbers: it reads the controller's
//! setpoints only to judge them.
//!
//! Every servo cycle it checks, and answers with a graded response:
//!
//! | check | response |
//! |---|---|
//! | setpoint NaN or beyond a joint limit; setpoint spike | clamp (to the range; rate-limited) |
//! | setpoint tip outside the workspace or in a forbidden region | clamp (the last safe setpoint) |
//! | setpoint whose forward kinematics fails, or whose passive joints pass their limits | clamp (the last safe setpoint) |
//! | measured tip outside the workspace or in a forbidden region | pause |
//! | measured passive joint (insertion, universal, ball joint) beyond its limit | pause |
//! | the monitor's own forward kinematics of the measured joints fails (warm and cold) | pause |
//! | tracking error beyond its bound (sustained) | pause |
//! | trocar force beyond its bound | pause |
//! | the force limiter cannot compute its correction (raised by the workstation) | pause |
//! | joint position beyond its limit; velocity; acceleration | stop |
//! | amplifier current (sustained); line pressure; pressure lost or blocked (sustained) | stop |
//! | sensor NaN, out of range, stuck, two sensors disagreeing (sustained) | stop |
//! | controller cycle overrun | stop |
//! | the simulated plant cannot compute a physical quantity (raised by the twin) | stop |
//! | no valid command over the link for `link.pause_after` / `link.fault_after` (raised by the slave's supervision) | pause / stop |
//!
//! Every bound is tested so that a non-finite value fails it (`!(x <= bound)`, never `x > bound`):
//! a check whose input is NaN trips; no check is skipped because its input could not be computed.
//!
//! Pause holds position, disengages teleoperation and puts the slave in PAUSED; stop cuts the
//! power stage and puts it in FAULT (latched). The heartbeat is the watchdog's
//! ([`crate::watchdog`]), not the monitor's: it must work when the computer running both fails.

use fulcrum_kinematics::slave::{NewtonOptions, SlaveModel};
use fulcrum_kinematics::{KinematicsError, SlaveJoints};
use nalgebra::Vector3;
use serde::Serialize;

use crate::description::SafetyDescription;

/// The joints, in the monitor's order.
pub const JOINTS: [&str; 7] = ["l0", "l1", "l2", "theta0", "theta1", "theta2", "gripper"];

/// The joint (index into [`JOINTS`]) of each amplifier of [`MonitorInput::currents`].
pub const AMPLIFIERS: [usize; 5] = [0, 1, 2, 3, 5];

/// Cycles of speed history kept for the acceleration.
pub const RING: usize = 4;

/// Cycles between the two filtered speeds whose difference is the acceleration.
pub const ACCEL_LAG: usize = 2;

/// Number of checks.
pub const CHECKS: usize = 28;

/// Every check, in the order of [`Check`]'s discriminants.
pub const ALL_CHECKS: [Check; CHECKS] = [
    Check::SetpointRange,
    Check::SetpointSpike,
    Check::SetpointWorkspace,
    Check::SetpointForbidden,
    Check::SetpointKinematics,
    Check::Workspace,
    Check::Forbidden,
    Check::PassiveJoint,
    Check::Kinematics,
    Check::TrackingError,
    Check::TrocarForce,
    Check::ForceLimiter,
    Check::JointPosition,
    Check::Velocity,
    Check::Acceleration,
    Check::Current,
    Check::Pressure,
    Check::PressureDeviation,
    Check::SensorNan,
    Check::SensorRange,
    Check::SensorStuck,
    Check::SensorDisagreement,
    Check::Overrun,
    Check::PlantModel,
    Check::LinkSilent,
    Check::LinkLost,
    Check::LinkRefused,
    Check::Heartbeat,
];

/// What a check found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, PartialOrd, Ord, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Check {
    /// The controller's setpoint is NaN or beyond a limit.
    SetpointRange,
    /// The controller's setpoint jumped.
    SetpointSpike,
    /// The setpoint's tip is outside the workspace.
    SetpointWorkspace,
    /// The setpoint's tip is in a forbidden region.
    SetpointForbidden,
    /// The setpoint's forward kinematics fails, or its passive joints pass their limits.
    SetpointKinematics,
    /// The measured tip is outside the workspace.
    Workspace,
    /// The measured tip is in a forbidden region.
    Forbidden,
    /// A measured passive joint (insertion, universal joint, ball joint) is beyond its limit.
    PassiveJoint,
    /// The monitor's own forward kinematics of the measured joints failed: the tip is unknown.
    Kinematics,
    /// Tracking error.
    TrackingError,
    /// Force on the trocar.
    TrocarForce,
    /// The force limiter could not compute its correction (its kinematics failed).
    ForceLimiter,
    /// A joint beyond its range.
    JointPosition,
    /// A joint too fast.
    Velocity,
    /// A joint accelerating too hard.
    Acceleration,
    /// Amplifier current.
    Current,
    /// Line pressure beyond its bound.
    Pressure,
    /// Line pressure far from its command (leak or blockage).
    PressureDeviation,
    /// A sensor reads NaN or infinity.
    SensorNan,
    /// A sensor reads outside its range.
    SensorRange,
    /// A sensor is stuck.
    SensorStuck,
    /// Two sensors of one joint disagree.
    SensorDisagreement,
    /// The controller's cycle overran.
    Overrun,
    /// The simulated plant could not compute a physical quantity (the twin's own failure).
    PlantModel,
    /// No valid command from the master side for `link.pause_after` (raised by the slave's link
    /// supervision).
    LinkSilent,
    /// No valid command for `link.fault_after`.
    LinkLost,
    /// Frames refused by the slave's receiver (failed authentication, malformed, replayed, out of
    /// order, stale, or of a new session while engaged): counted where a spell of one kind begins,
    /// never acted on (the frames are dropped; raised by the slave's link supervision).
    LinkRefused,
    /// The heartbeat was lost (the watchdog's).
    Heartbeat,
    /// The setpoint brings the arm's bodies within the warning distance of another arm's
    /// (a setup of several arms; raised by the guard between the arms).
    SetpointProximity,
    /// The measured bodies of two arms are within the pause distance.
    Proximity,
    /// Another arm of the setup has not reported where it is and where it is going for
    /// `link.pause_after` (an arm in its own process: its guard cannot judge the distance).
    ArmSilent,
    /// The operator pressed the emergency stop (the console's button or key).
    EmergencyStop,
}

/// A graded response.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Response {
    /// Nothing to do.
    None,
    /// Replace the controller's setpoint by the last safe one.
    Clamp,
    /// Hold position, disengage teleoperation, PAUSED.
    Pause,
    /// Cut the power stage, FAULT.
    Stop,
}

impl Check {
    /// The checks of the guard between the arms of a setup, raised by it and by no other part.
    pub const BETWEEN_ARMS: [Check; 3] = [Check::SetpointProximity, Check::Proximity, Check::ArmSilent];

    /// Whether the guard between the arms raised this check ([`Check::BETWEEN_ARMS`]).
    pub fn is_between_arms(self) -> bool {
        Check::BETWEEN_ARMS.contains(&self)
    }

    /// The response this check calls for.
    pub fn response(self) -> Response {
        use Check::*;
        match self {
            SetpointRange | SetpointSpike | SetpointWorkspace | SetpointForbidden | SetpointKinematics
            | SetpointProximity => Response::Clamp,
            Workspace | Forbidden | PassiveJoint | Kinematics | TrackingError | TrocarForce | ForceLimiter
            | LinkSilent | Proximity | ArmSilent => Response::Pause,
            _ => Response::Stop,
        }
    }
}

/// One trip of a check: logged with the time, the measured value, the bound and the response.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SafetyEvent {
    /// Time (s).
    pub time_s: f64,
    /// The check.
    pub check: Check,
    /// The joint (or line, or region) concerned.
    pub what: String,
    /// What was measured.
    pub value: f64,
    /// The bound.
    pub limit: f64,
    /// The response taken.
    pub response: Response,
}

/// What the monitor reads in one cycle, through its own path.
#[derive(Clone, Copy, Debug)]
pub struct MonitorInput {
    /// Time (s).
    pub t: f64,
    /// Servo period (s).
    pub dt: f64,
    /// The joints from the primary sensors (encoder lines, analog lines), decoded by the monitor.
    pub primary: [f64; 7],
    /// The joints from the redundant sensors (NaN where there is none).
    pub redundant: [f64; 7],
    /// The analog lines' voltages (roll, gripper), and their valid range.
    pub analog_volts: [f64; 2],
    /// Valid range of the analog lines (V).
    pub analog_range: [f64; 2],
    /// Amplifier currents `l0 l1 l2 theta0 theta2` (A).
    pub currents: [f64; 5],
    /// Commanded and measured differential pressures of the roll and gripper lines (Pa).
    pub pressure_command: [f64; 2],
    /// Measured differential pressures at the bladders' manifold side (Pa).
    pub pressure_measured: [f64; 2],
    /// Lateral force on the trocar (N), from the port's force sensor.
    pub trocar_force: f64,
    /// The controller's setpoint this cycle.
    pub setpoint: [f64; 7],
    /// How long the controller's cycle took (s).
    pub controller_cycle: f64,
    /// The force limiter could not compute its correction this cycle (its kinematics failed).
    pub force_limiter_failed: bool,
    /// The simulated plant could not compute a physical quantity in the last cycle (the tissue's
    /// contact force); always false on hardware.
    pub plant_failed: bool,
    /// Whether the slave's actuators are powered (ENABLED or PAUSED): unpowered, the setpoint is
    /// not judged.
    pub powered: bool,
}

/// The monitor's model.
#[derive(Clone, Debug)]
pub struct SafetyMonitor {
    /// Its limits.
    pub d: SafetyDescription,
    /// Its own kinematics.
    pub slave: SlaveModel,
    /// Newton options of its forward kinematics.
    pub newton: NewtonOptions,
}

/// The monitor's state.
#[derive(Clone, Debug, PartialEq)]
pub struct MonitorState {
    /// The last setpoint judged safe.
    pub safe_setpoint: Option<[f64; 7]>,
    /// Previous primary readings, setpoint and their time.
    pub previous: Option<(f64, [f64; 7], [f64; 7])>,
    /// Which checks tripped last cycle (events are logged on the rising edge).
    pub active: [bool; CHECKS],
    /// The joint speeds, low-passed over the acceleration window.
    pub speed: [f64; 7],
    /// The last filtered speeds, one per cycle, for the acceleration.
    pub ring: [[f64; 7]; RING],
    /// Speeds stored in the ring so far.
    pub ring_len: usize,
    /// Since when each persistent condition holds: tracking (7), current (5), pressure (2),
    /// disagreement (7), stuck (7).
    pub since: Since,
    /// Warm start of the forward kinematics.
    pub theta_f: Option<[f64; 4]>,
    /// The measured tip (F, m).
    pub tip: Vector3<f64>,
    /// The worst response so far (latched for Stop).
    pub latched: Response,
}

/// Onsets of the persistent conditions.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Since {
    /// Tracking error per joint.
    pub tracking: [Option<f64>; 7],
    /// Over-current per amplifier.
    pub current: [Option<f64>; 5],
    /// Pressure deviation per line.
    pub pressure: [Option<f64>; 2],
    /// Disagreement per joint.
    pub disagreement: [Option<f64>; 7],
    /// Unchanged reading while commanded to move, per joint.
    pub stuck: [Option<f64>; 7],
}

impl Default for MonitorState {
    fn default() -> Self {
        Self {
            safe_setpoint: None,
            previous: None,
            active: [false; CHECKS],
            speed: [0.0; 7],
            ring: [[0.0; 7]; RING],
            ring_len: 0,
            since: Since::default(),
            theta_f: None,
            tip: Vector3::zeros(),
            latched: Response::None,
        }
    }
}

/// The monitor's verdict for a cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Verdict {
    /// The strongest response called for this cycle.
    pub response: Response,
    /// The setpoint to pass on (the controller's, or the last safe one when clamped).
    pub setpoint: [f64; 7],
}

/// Keeps `since` at the onset of a condition that holds, clears it when it does not; true once it
/// has held for `span`.
#[inline]
fn sustained(since: &mut Option<f64>, holds: bool, t: f64, span: f64) -> bool {
    if !holds {
        *since = None;
        return false;
    }
    let t0 = *since.get_or_insert(t);
    t - t0 >= span
}

impl SafetyMonitor {
    /// The monitor with its own copy of the slave's kinematics.
    pub fn new(d: SafetyDescription, slave: SlaveModel) -> Self {
        Self { d, slave, newton: NewtonOptions::default() }
    }

    /// How far a tip point is outside the workspace (m; 0 or negative inside): the larger of the
    /// distance bounds' and the cone's excess.
    pub fn workspace_excess(&self, tip: &Vector3<f64>) -> f64 {
        let d = tip.norm();
        let [lo, hi] = self.d.tip_distance;
        let cone = self.d.cone_half_angle_deg.to_radians();
        let angle = (tip.z / d.max(1e-12)).clamp(-1.0, 1.0).acos();
        // Distance to the cone's surface at this radius: positive outside.
        let cone_excess = d * (angle - cone).clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2).sin();
        (lo - d).max(d - hi).max(cone_excess)
    }

    /// How far a tip point is inside the deepest forbidden region (m; negative outside all) and
    /// which one.
    pub fn forbidden_depth(&self, tip: &Vector3<f64>) -> (f64, usize) {
        self.d
            .forbidden
            .iter()
            .enumerate()
            .map(|(i, f)| (f.radius - (tip - Vector3::from(f.centre)).norm(), i))
            .fold((f64::NEG_INFINITY, 0), |a, b| if b.0 > a.0 { b } else { a })
    }

    /// The gripper tip of joints `j` by the monitor's own forward kinematics, warm-started and,
    /// when the warm start fails, started cold; then the passive joints against their limits.
    pub fn tip(&self, j: &[f64; 7], warm: Option<&[f64; 4]>) -> Result<(Vector3<f64>, [f64; 4]), KinematicsError> {
        let sj = SlaveJoints { l0: j[0], l1: j[1], l2: j[2], theta0: j[3], theta1: j[4], theta2: j[5] };
        let fk = self.slave.fk_retrying(&sj, warm, &self.newton)?;
        self.slave.check_passive(&fk.theta_f)?;
        Ok((self.slave.tip(&fk.g_ft), fk.theta_f))
    }

    /// One cycle of checks. Trips are appended to `events`; a latched stop stays.
    // Each loop walks several per-joint arrays (readings, limits, onsets) by joint index.
    #[allow(clippy::needless_range_loop)]
    pub fn step(&self, s: &mut MonitorState, u: &MonitorInput, events: &mut Vec<SafetyEvent>) -> Verdict {
        // Stopped: the power is cut and stays cut until an operator resets; nothing more to judge.
        if s.latched == Response::Stop {
            return Verdict { response: Response::Stop, setpoint: s.safe_setpoint.unwrap_or(u.primary) };
        }
        let d = &self.d;
        let t = u.t;
        // This cycle's trips; events are logged on a check's rising edge only.
        // What tripped: a joint's, a line's or a forbidden region's name.
        let mut tripped: [Option<(&str, f64, f64)>; CHECKS] = [None; CHECKS];
        let mut trip = |check: Check, what, value: f64, limit: f64| {
            tripped[check as usize].get_or_insert((what, value, limit));
        };
        // Sensors first: nothing else can be judged on a bad reading.
        let mut sane = true;
        for k in 0..7 {
            if !u.primary[k].is_finite() {
                trip(Check::SensorNan, JOINTS[k], u.primary[k], 0.0);
                sane = false;
            }
        }
        let [vlo, vhi] = u.analog_range;
        for (i, v) in u.analog_volts.iter().enumerate() {
            let what = ["theta1 sensor", "gripper sensor"][i];
            if !v.is_finite() {
                trip(Check::SensorNan, what, *v, 0.0);
                sane = false;
            } else if !(*v > vlo && *v < vhi) {
                // A line at the rail is open, shorted or saturated: the ADC's ends are not valid.
                trip(Check::SensorRange, what, *v, if *v <= vlo { vlo } else { vhi });
                sane = false;
            }
        }
        for k in 0..7 {
            let r = u.redundant[k];
            if d.redundant_sensors.present[k] && r.is_finite() && u.primary[k].is_finite() {
                // Less the coupling's stretch under its motor's current. A rigid coupling's check
                // does not hang on its current (a NaN one is the current check's).
                let stretch = match AMPLIFIERS.iter().position(|&j| j == k) {
                    Some(a) if d.disagreement_per_amp[a] != 0.0 => d.disagreement_per_amp[a] * u.currents[a],
                    _ => 0.0,
                };
                let diff = (u.primary[k] - r - stretch).abs();
                if sustained(&mut s.since.disagreement[k], !(diff <= d.disagreement_max[k]), t, d.disagreement_time) {
                    trip(Check::SensorDisagreement, JOINTS[k], diff, d.disagreement_max[k]);
                    sane = false;
                }
            } else if d.redundant_sensors.present[k] && !r.is_finite() {
                trip(Check::SensorNan, JOINTS[k], r, 0.0);
                sane = false;
            }
        }
        // Speeds (and a stuck sensor: unchanged while the controller drives it).
        let mut speed = [0.0; 7];
        if let Some((t_prev, prev, prev_sp)) = s.previous
            && t > t_prev
        {
            let alpha = (t - t_prev) / (d.acceleration_window + (t - t_prev));
            for k in 0..7 {
                // A reading that is not finite tripped SensorNan above; it must not poison the
                // filtered speed of the cycles after it.
                if u.primary[k].is_finite() && prev[k].is_finite() {
                    s.speed[k] += alpha * ((u.primary[k] - prev[k]) / (t - t_prev) - s.speed[k]);
                }
                speed[k] = s.speed[k];
                // Stuck: the reading does not change while the setpoint moves and has left it.
                let asked = (u.setpoint[k] - prev_sp[k]).abs() / (t - t_prev) > d.stuck_rate[k]
                    && (u.setpoint[k] - u.primary[k]).abs() > d.disagreement_max[k];
                if sustained(&mut s.since.stuck[k], u.primary[k] == prev[k] && asked, t, d.stuck_time) {
                    trip(Check::SensorStuck, JOINTS[k], (u.setpoint[k] - u.primary[k]).abs(), d.disagreement_max[k]);
                    sane = false;
                }
            }
        }
        s.previous = Some((t, u.primary, u.setpoint));
        if sane {
            for k in 0..7 {
                let [lo, hi] = d.joint_limits[k];
                let x = u.primary[k];
                if !(x >= lo && x <= hi) {
                    trip(Check::JointPosition, JOINTS[k], x, if x < lo { lo } else { hi });
                }
                if !(speed[k].abs() <= d.velocity_max[k]) {
                    trip(Check::Velocity, JOINTS[k], speed[k], d.velocity_max[k]);
                }
            }
            // Acceleration: the filtered speed now against its value ACCEL_LAG cycles ago (a short
            // lag sees more of a sudden change through the filter than a long one).
            let lag = ACCEL_LAG;
            let slot = s.ring_len % RING;
            s.ring[slot] = speed;
            if s.ring_len >= lag {
                let old = s.ring[(s.ring_len - lag) % RING];
                for k in 0..7 {
                    let a = (speed[k] - old[k]) / (lag as f64 * u.dt);
                    if !(a.abs() <= d.acceleration_max[k]) {
                        trip(Check::Acceleration, JOINTS[k], a, d.acceleration_max[k]);
                    }
                }
            }
            s.ring_len += 1;
            // The measured pose: no pose, no workspace check passed.
            match self.tip(&u.primary, s.theta_f.as_ref()) {
                Ok((tip, tf)) => {
                    s.theta_f = Some(tf);
                    s.tip = tip;
                    let ex = self.workspace_excess(&tip);
                    if !(ex <= 0.0) {
                        trip(Check::Workspace, "tip", ex, 0.0);
                    }
                    let (depth, i) = self.forbidden_depth(&tip);
                    if !(depth <= 0.0) {
                        trip(
                            Check::Forbidden,
                            d.forbidden.get(i).map_or("forbidden region", |f| f.name.as_str()),
                            depth,
                            0.0,
                        );
                    }
                }
                Err(KinematicsError::OutOfLimit { joint, value, min, max }) => {
                    trip(Check::PassiveJoint, joint, value, if value < min { min } else { max });
                }
                Err(e) => {
                    let (value, limit) = kinematics_values(&e);
                    trip(Check::Kinematics, "measured pose", value, limit);
                }
            }
        }
        for (k, i) in u.currents.iter().enumerate() {
            if sustained(&mut s.since.current[k], !(i.abs() <= d.current_max), t, d.current_time) {
                trip(Check::Current, JOINTS[AMPLIFIERS[k]], *i, d.current_max);
            }
        }
        for k in 0..2 {
            let what = ["theta1 line", "gripper line"][k];
            let p = u.pressure_measured[k];
            if !(p.abs() <= d.pressure_max) {
                trip(Check::Pressure, what, p, d.pressure_max);
            }
            let dev = (p - u.pressure_command[k]).abs();
            if sustained(&mut s.since.pressure[k], !(dev <= d.pressure_deviation_max), t, d.pressure_time) {
                trip(Check::PressureDeviation, what, dev, d.pressure_deviation_max);
            }
        }
        if !(u.trocar_force <= d.trocar_force_max) {
            trip(Check::TrocarForce, "trocar", u.trocar_force, d.trocar_force_max);
        }
        if !(u.controller_cycle <= d.overrun_factor * u.dt) {
            trip(Check::Overrun, "controller", u.controller_cycle, d.overrun_factor * u.dt);
        }
        if u.force_limiter_failed {
            trip(Check::ForceLimiter, "force limiter", f64::NAN, 0.0);
        }
        if u.plant_failed {
            trip(Check::PlantModel, "tissue contact", f64::NAN, 0.0);
        }
        // The controller's setpoint: in range (else clamped to it), no faster than the spike
        // bound (else rate-limited), its pose computable, its passive joints and tip inside the
        // allowed region (else the last safe one). Each reason is a check of its own, logged when
        // it starts. Unpowered, the setpoint follows the measurements (with their noise) and moves
        // nothing: it is not judged, and power returns from where the slave is.
        let mut setpoint = u.setpoint;
        if u.powered {
            let base = s.safe_setpoint.unwrap_or(u.primary);
            for k in 0..7 {
                let [lo, hi] = d.joint_limits[k];
                let x = u.setpoint[k];
                if !x.is_finite() {
                    setpoint[k] = base[k];
                    trip(Check::SetpointRange, JOINTS[k], x, hi);
                } else if !(x >= lo && x <= hi) {
                    setpoint[k] = x.clamp(lo, hi);
                    trip(Check::SetpointRange, JOINTS[k], x, if x < lo { lo } else { hi });
                }
                let step = setpoint[k] - base[k];
                if !(step.abs() <= d.setpoint_step_max[k]) {
                    setpoint[k] = base[k] + step.clamp(-d.setpoint_step_max[k], d.setpoint_step_max[k]);
                    trip(Check::SetpointSpike, JOINTS[k], step.abs(), d.setpoint_step_max[k]);
                }
            }
            // The setpoint's pose: one that cannot be computed, or that puts a passive joint past its
            // limit, is not passed on.
            match self.tip(&setpoint, s.theta_f.as_ref()) {
                Ok((tip, _)) => {
                    let ex = self.workspace_excess(&tip);
                    let (depth, i) = self.forbidden_depth(&tip);
                    if !(ex <= 0.0 && depth <= 0.0) {
                        setpoint = base;
                        let c = if !(ex <= 0.0) {
                            (Check::SetpointWorkspace, "tip", ex, 0.0)
                        } else {
                            let name = d.forbidden.get(i).map_or("forbidden region", |f| f.name.as_str());
                            (Check::SetpointForbidden, name, depth, 0.0)
                        };
                        trip(c.0, c.1, c.2, c.3);
                    }
                }
                Err(e) => {
                    setpoint = base;
                    let c = match e {
                        KinematicsError::OutOfLimit { joint, value, min, max } => {
                            (Check::SetpointKinematics, joint, value, if value < min { min } else { max })
                        }
                        e => {
                            let (value, limit) = kinematics_values(&e);
                            (Check::SetpointKinematics, "setpoint pose", value, limit)
                        }
                    };
                    trip(c.0, c.1, c.2, c.3);
                }
            }
        }
        s.safe_setpoint = Some(setpoint);
        // Tracking of the setpoint passed on.
        if sane {
            for k in 0..7 {
                let e = (setpoint[k] - u.primary[k]).abs();
                if sustained(&mut s.since.tracking[k], !(e <= d.tracking_error_max[k]), t, d.tracking_error_time) {
                    trip(Check::TrackingError, JOINTS[k], e, d.tracking_error_max[k]);
                }
            }
        }
        let mut worst = Response::None;
        for (c, hit) in tripped.iter().enumerate() {
            let check = ALL_CHECKS[c];
            if let Some((what, value, limit)) = hit {
                worst = worst.max(check.response());
                if !s.active[c] {
                    events.push(SafetyEvent {
                        time_s: t,
                        check,
                        what: what.to_string(),
                        value: *value,
                        limit: *limit,
                        response: check.response(),
                    });
                }
            }
            s.active[c] = hit.is_some();
        }
        if worst == Response::Stop {
            s.latched = Response::Stop;
        }
        Verdict { response: if s.latched == Response::Stop { Response::Stop } else { worst }, setpoint }
    }
}

/// The value and bound an event reports for a kinematics failure: the solver's residual and its
/// tolerance where it did not converge, NaN and 0 otherwise.
fn kinematics_values(e: &KinematicsError) -> (f64, f64) {
    match e {
        KinematicsError::NotConverged { residual, .. } => (*residual, 0.0),
        KinematicsError::OutOfLimit { value, max, .. } => (*value, *max),
        _ => (f64::NAN, 0.0),
    }
}
