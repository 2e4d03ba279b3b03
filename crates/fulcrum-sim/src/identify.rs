//! Identification: the twin fitted to a robot's logs.
//!
//! A log of a robot (or of the twin) holds, every servo cycle, the joint setpoints the servos were
//! given (`/slave/setpoint_js`), the joints as the robot's sensors measured them
//! (`/slave/measured_js`) and the commands the servos gave the actuators (`/slave/servo_jf`: V,
//! or Pa for the hydraulic joints). [`identify`] replays the setpoints through the twin's servos and plant
//! (the slave side without teleoperation, from the moment the logged robot was homed), and fits
//! chosen robot-file parameters, by dotted key, so that the twin's measured joints and actuator
//! commands match the logged ones: nonlinear least squares by Levenberg-Marquardt (the `levenberg-marquardt` crate,
//! a port of MINPACK's `lmder`), on the parameters relative to their starting values.
//!
//! The residual of a cycle and joint is the twin's expected measurement less the log's, divided by
//! the joint's scale: the RMS of the log's own tracking error of that joint (setpoint less
//! measurement), or its sensor's noise (an encoder's count, an analog sensor's noise and ADC step)
//! if that is larger. So each joint weighs by how well
//! the log determines it, and the residual has no unit; the summary also gives each joint's RMS in
//! its own unit. The commands weigh the same way, each divided by the RMS of its logged values:
//! a servo with integral action hides a load's friction from its encoder (it pushes until the
//! count is back), but not from its command, which carries the push. Non-finite values (a failed
//! sensor) are left out.
//!
//! A parameter the log cannot determine is reported as such, not as a number: one whose change
//! does not change the replay at all (the tissue's stiffness in a log without contact, an end
//! stop never reached), one whose 95 % confidence interval is wider than half its value, and one
//! whose fitted value sits in a notch of the objective: the replay is evaluated at the interval's
//! two ends, and if the sum of squares rises at both by more than four times the linearisation's
//! prediction, the minimum is a coincidence of a jagged objective (a joint read by a coarse
//! encoder that hardly moves: the arm's roll theta0 in the scripts), not a measurement. The
//! interval is the linearised one; where the objective is jagged at its scale (Coulomb friction
//! behind a servo closing its loop on counts) it can be narrower than the true uncertainty. The
//! interval is the linearised one, `value +- 1.96 sqrt(s^2 (J^T J)^-1)` with `s^2` the residual
//! variance at the fit (Seber and Wild, *Nonlinear Regression*, 1989, Sec. 5.1).

use std::cell::RefCell;
use std::collections::BTreeMap;

use fulcrum_kinematics::RobotDescription;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::experiments::{enabled_and_homed, resting_hand};
use crate::metrics::unit;
use crate::record::JointStateRead;
use crate::workstation::Workstation;

/// The servo joints a log must name, in order.
pub const JOINTS: [&str; 7] = fulcrum_control::SERVO_JOINTS;

/// Why identification was refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The log could not be read.
    #[error("{0}")]
    Log(String),
    /// A topic the replay needs is not in the log.
    #[error(
        "the log has no {0} messages (identification replays /slave/setpoint_js and compares /slave/measured_js, from the cycle /slave/operating_state says the robot was homed)"
    )]
    MissingTopic(&'static str),
    /// The log's robot is not this robot.
    #[error("{0}")]
    OtherRobot(String),
    /// A parameter key is not one this robot file has as a number.
    #[error("--params {key}: {reason}")]
    Key {
        /// The dotted key.
        key: String,
        /// Why.
        reason: String,
    },
    /// A value the fit tried made the robot file invalid or the replay fail.
    #[error("{0}")]
    Replay(String),
}

/// A logged run to fit: every cycle from the robot's homing on.
#[derive(Clone, Debug)]
pub struct Log {
    /// Servo period of the log (s).
    pub dt: f64,
    /// The setpoints, one a cycle.
    pub setpoint: Vec<[f64; 7]>,
    /// The measurements, one a cycle.
    pub measured: Vec<[f64; 7]>,
    /// The actuator commands, one a cycle (empty when the log has none).
    pub command: Vec<[f64; 7]>,
    /// The log's metadata (`fulcrum.run`).
    pub metadata: BTreeMap<String, String>,
}

/// Reads a log for identification: its setpoints and measurements from the first cycle the slave
/// reports itself homed and enabled.
pub fn read_log(bytes: &[u8]) -> Result<Log, IdentifyError> {
    let err = |e: &dyn std::fmt::Display| IdentifyError::Log(e.to_string());
    let mut setpoint: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut measured: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut command: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut ready: BTreeMap<u64, bool> = BTreeMap::new();
    let mut names_seen: Option<Vec<String>> = None;
    let mut metadata = BTreeMap::new();
    if crate::record::is_complete(bytes) {
        let summary = mcap::Summary::read(bytes).map_err(|e| err(&e))?;
        for index in summary.iter().flat_map(|s| &s.metadata_indexes).filter(|m| m.name == "fulcrum.run") {
            // An unreadable record is refused: it would silently skip the geometry check.
            metadata = mcap::read::metadata(bytes, index).map_err(|e| err(&e))?.metadata;
        }
    } else {
        // A log cut short has no summary to index its metadata; the record is near its start.
        metadata = crate::record::read_metadata(bytes).map_err(|e| err(&e))?;
    }
    for m in crate::record::messages(bytes).map_err(|e| err(&e))? {
        let m = m.map_err(|e| err(&e))?;
        let topic = m.channel.topic.as_str();
        match topic {
            "/slave/setpoint_js" | "/slave/measured_js" => {
                let js: JointStateRead = crate::record::read_joint_state(&m).map_err(|e| err(&e))?;
                if names_seen.as_ref() != Some(&js.name) {
                    if js.name.len() != 7 || js.name.iter().zip(JOINTS).any(|(a, b)| a != b) {
                        return Err(IdentifyError::OtherRobot(format!(
                            "{topic} names the joints {:?}; this robot's servo joints are {JOINTS:?}",
                            js.name
                        )));
                    }
                    names_seen = Some(js.name.clone());
                }
                if js.position.len() != 7 {
                    return Err(IdentifyError::Log(format!(
                        "{topic} at {} ns has {} positions, expected 7",
                        m.log_time,
                        js.position.len()
                    )));
                }
                let map = if topic == "/slave/setpoint_js" { &mut setpoint } else { &mut measured };
                map.insert(m.log_time, js.position);
            }
            "/slave/servo_jf" => {
                let js: JointStateRead = crate::record::read_joint_state(&m).map_err(|e| err(&e))?;
                if js.effort.len() == 7 {
                    command.insert(m.log_time, js.effort);
                }
            }
            "/slave/operating_state" => {
                let st = crate::record::read_operating_state(&m).map_err(|e| err(&e))?;
                ready.insert(m.log_time, st.state.eq_ignore_ascii_case("enabled") && st.is_homed);
            }
            _ => {}
        }
    }
    for (topic, empty) in [
        ("/slave/setpoint_js", setpoint.is_empty()),
        ("/slave/measured_js", measured.is_empty()),
        ("/slave/operating_state", ready.is_empty()),
    ] {
        if empty {
            return Err(IdentifyError::MissingTopic(topic));
        }
    }
    let first = ready.iter().find(|(_, r)| **r).map(|(t, _)| *t).ok_or_else(|| {
        IdentifyError::Log("the log's /slave/operating_state never reports the robot enabled and homed".into())
    })?;
    let times: Vec<u64> = setpoint.keys().copied().filter(|t| *t >= first && measured.contains_key(t)).collect();
    if times.len() < 100 {
        return Err(IdentifyError::Log(format!(
            "the log has {} cycles after homing with both a setpoint and a measurement; identification needs at least 100",
            times.len()
        )));
    }
    let dt = (times[times.len() - 1] - times[0]) as f64 * 1e-9 / (times.len() - 1) as f64;
    let arr = |v: &[f64]| std::array::from_fn(|k| v[k]);
    let command = if times.iter().all(|t| command.contains_key(t)) {
        times.iter().map(|t| arr(&command[t])).collect()
    } else {
        Vec::new()
    };
    Ok(Log {
        dt,
        setpoint: times.iter().map(|t| arr(&setpoint[t])).collect(),
        measured: times.iter().map(|t| arr(&measured[t])).collect(),
        command,
        metadata,
    })
}

/// The log's robot against this one: the same name of joints (checked on reading), the same servo
/// period, and, where the log carries it (`fulcrum sim` and `fulcrum slave` write it), the same
/// kinematics: a different geometry is another robot, while its physical parameters may differ:
/// they are what is identified.
pub fn check_robot(log: &Log, robot: &RobotDescription, ws: &Workstation) -> Result<(), IdentifyError> {
    if (log.dt - ws.dt).abs() > 1e-3 * ws.dt {
        return Err(IdentifyError::OtherRobot(format!(
            "the log's servo period is {:.6} s; this robot's is {:.6} s (control.servo_rate_hz)",
            log.dt, ws.dt
        )));
    }
    for (key, ours) in geometry(robot) {
        if let Some(theirs) = log.metadata.get(&key)
            && *theirs != ours
        {
            return Err(IdentifyError::OtherRobot(format!(
                "the log's robot has another [{}] section (its kinematics) than this robot file: identification fits physical parameters to a robot of the same geometry",
                key.trim_start_matches("geometry.")
            )));
        }
    }
    Ok(())
}

/// The kinematic sections of a robot, as a log's metadata carries them: `geometry.master` and
/// `geometry.slave`, each its section as JSON.
pub fn geometry(robot: &RobotDescription) -> Vec<(String, String)> {
    vec![
        ("geometry.master".into(), serde_json::to_string(&robot.master).unwrap_or_default()),
        ("geometry.slave".into(), serde_json::to_string(&robot.slave).unwrap_or_default()),
    ]
}

/// A parameter: its dotted key and its value in the robot file.
#[derive(Clone, Debug)]
pub struct Param {
    /// Dotted key, e.g. `plant.linear_joint.load.coulomb_friction`.
    pub key: String,
    /// Value in the robot file.
    pub initial: f64,
}

/// The sections whose numbers can be fitted.
const FITTABLE: [&str; 2] = ["plant", "control"];

/// The number at a dotted key, mutable; an error names the key and why.
fn number_at<'a>(d: &'a mut RobotDescription, key: &str) -> Result<&'a mut toml::Value, IdentifyError> {
    let v =
        crate::value_at_mut(d, key, &FITTABLE).map_err(|reason| IdentifyError::Key { key: key.to_string(), reason })?;
    if v.as_float().is_none() && v.as_integer().is_none() {
        return Err(IdentifyError::Key { key: key.to_string(), reason: format!("`{v}` is not a number") });
    }
    Ok(v)
}

/// The parameters at the keys, with their values in the robot file; a key that is not a nonzero
/// number there is refused, naming it.
pub fn params(robot: &RobotDescription, keys: &[String]) -> Result<Vec<Param>, IdentifyError> {
    if keys.is_empty() {
        return Err(IdentifyError::Key { key: String::new(), reason: "name at least one parameter".into() });
    }
    let mut d = robot.clone();
    let mut out: Vec<Param> = Vec::new();
    for key in keys {
        if out.iter().any(|p| p.key == *key) {
            return Err(IdentifyError::Key { key: key.clone(), reason: "named twice".into() });
        }
        let v = number_at(&mut d, key)?;
        let initial = v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).unwrap_or(0.0);
        if initial == 0.0 || !initial.is_finite() {
            return Err(IdentifyError::Key {
                key: key.clone(),
                reason: format!(
                    "its value {initial} gives the fit no scale: the fit works relative to the starting value; put a nonzero guess in the robot file"
                ),
            });
        }
        out.push(Param { key: key.clone(), initial });
    }
    Ok(out)
}

/// The robot description with the parameters at these values.
pub fn with_values(
    robot: &RobotDescription,
    params: &[Param],
    values: &[f64],
) -> Result<RobotDescription, IdentifyError> {
    let mut d = robot.clone();
    for (p, v) in params.iter().zip(values) {
        *number_at(&mut d, &p.key)? = toml::Value::Float(*v);
    }
    Ok(d)
}

/// The twin's expected measurements ([`expected_measurement`]) when the log's setpoints are
/// replayed through it, from homed, one a logged cycle.
pub fn replay(robot: &RobotDescription, log: &Log) -> Result<Replay, IdentifyError> {
    let robot = crate::checked_robot(robot.clone()).map_err(IdentifyError::Replay)?;
    let ws = Workstation::new(robot).map_err(|e| IdentifyError::Replay(e.to_string()))?;
    Ok(replay_on(&ws, log))
}

/// What a replay gives, one a logged cycle.
#[derive(Clone, Debug, Default)]
pub struct Replay {
    /// The expected measurements ([`expected_measurement`]).
    pub measured: Vec<[f64; 7]>,
    /// The actuator commands.
    pub command: Vec<[f64; 7]>,
}

fn replay_on(ws: &Workstation, log: &Log) -> Replay {
    let mut s = enabled_and_homed(ws, 1);
    let input = resting_hand(ws);
    let mut events = Vec::new();
    let mut out =
        Replay { measured: Vec::with_capacity(log.setpoint.len()), command: Vec::with_capacity(log.setpoint.len()) };
    for sp in &log.setpoint {
        // A setpoint this robot refuses (out of its limits) leaves the last one in place, as a
        // servo_jp refused on the robot would.
        let _ = ws.servo_jp(&mut s, sp);
        // The cycle reads its sensors from the plant as it is now, before its plant steps.
        out.measured.push(expected_measurement(ws, &s));
        ws.cycle(&mut s, &input, &mut events);
        out.command.push(s.slave.command);
        events.clear();
    }
    out
}

/// What the slave's sensors read now on average: each encoder's motor angle through its
/// transmission without the count's truncation (less the half count it takes off on average), each
/// analog sensor's characteristic at the true position, compensated, without noise, drift or the
/// ADC's steps. The twin's prediction of a logged measurement: a quantised, noisy prediction would
/// make the fit's objective a staircase in the parameters (a change of a few per cent may move no
/// count at all), and the noise of a log is not the noise of a replay.
pub fn expected_measurement(ws: &Workstation, s: &crate::WorkstationState) -> [f64; 7] {
    let se = &ws.plant.description.sensors;
    let ax = &ws.plant.axes;
    let p = &s.slave.plant;
    let tau = std::f64::consts::TAU;
    let enc = |e: &fulcrum_plant::sensors::EncoderDescription, angle: f64, ratio: f64| {
        (angle - 0.5 * tau / e.counts_per_rev as f64) * ratio
    };
    [
        enc(&se.linear_encoder, p.linear[0].motor_angle, ax.linear[0].d.transmission.ratio),
        enc(&se.linear_encoder, p.linear[1].motor_angle, ax.linear[1].d.transmission.ratio),
        enc(&se.linear_encoder, p.linear[2].motor_angle, ax.linear[2].d.transmission.ratio),
        enc(&se.tool_roll_encoder, p.tool_roll.motor_angle, ax.tool_roll.d.transmission.ratio),
        ws.roll_calibration.position(se.roll_sensor.characteristic(p.roll.position)),
        enc(&se.wrist_yaw_encoder, p.wrist_yaw.motor_angle, ax.wrist_yaw.d.transmission.ratio),
        ws.gripper_calibration.position(se.gripper_sensor.characteristic(p.gripper.position)),
    ]
}

/// Each joint's sensor noise (SI): an encoder's count over sqrt(12) (its truncation's spread), an
/// analog sensor's noise and ADC step through its slope.
fn sensor_noise(ws: &Workstation) -> [f64; 7] {
    let se = &ws.plant.description.sensors;
    let ax = &ws.plant.axes;
    let tau = std::f64::consts::TAU;
    let enc = |e: &fulcrum_plant::sensors::EncoderDescription, ratio: f64| {
        tau / e.counts_per_rev as f64 * ratio.abs() / 12f64.sqrt()
    };
    let analog = |a: &fulcrum_plant::sensors::AnalogSensorDescription| {
        let q = (a.adc_range[1] - a.adc_range[0]) / ((1u64 << a.adc_bits) - 1) as f64;
        (a.noise_std.powi(2) + q * q / 12.0).sqrt() / a.gain.abs().max(f64::MIN_POSITIVE)
    };
    [
        enc(&se.linear_encoder, ax.linear[0].d.transmission.ratio),
        enc(&se.linear_encoder, ax.linear[1].d.transmission.ratio),
        enc(&se.linear_encoder, ax.linear[2].d.transmission.ratio),
        enc(&se.tool_roll_encoder, ax.tool_roll.d.transmission.ratio),
        analog(&se.roll_sensor),
        enc(&se.wrist_yaw_encoder, ax.wrist_yaw.d.transmission.ratio),
        analog(&se.gripper_sensor),
    ]
}

/// Each command's scale: the RMS of its logged values (V or Pa).
fn command_scales(log: &Log) -> [f64; 7] {
    std::array::from_fn(|k| {
        let (mut sum, mut n) = (0.0, 0usize);
        for c in &log.command {
            if c[k].is_finite() {
                sum += c[k] * c[k];
                n += 1;
            }
        }
        if n == 0 { 1.0 } else { (sum / n as f64).sqrt().max(1e-9) }
    })
}

/// Each joint's scale (SI): the RMS of the log's tracking error, or the sensor's noise if that is
/// larger.
fn scales(log: &Log, ws: &Workstation) -> [f64; 7] {
    let noise = sensor_noise(ws);
    std::array::from_fn(|k| {
        let floor = noise[k].max(1e-9);
        let (mut sum, mut n) = (0.0, 0usize);
        for (sp, m) in log.setpoint.iter().zip(&log.measured) {
            let e = sp[k] - m[k];
            if e.is_finite() {
                sum += e * e;
                n += 1;
            }
        }
        if n == 0 { floor } else { (sum / n as f64).sqrt().max(floor) }
    })
}

/// The scales of the residuals: each joint's measurement, then each command.
#[derive(Clone, Copy, Debug)]
struct Scales {
    measured: [f64; 7],
    command: [f64; 7],
}

/// The weighted residuals of a replay against the log: a cycle's seven measurements, then, when
/// the log has commands, its seven commands.
fn residuals(log: &Log, sim: &Replay, scale: &Scales) -> DVector<f64> {
    let per = if log.command.is_empty() { 7 } else { 14 };
    let mut r = DVector::zeros(per * log.measured.len());
    let mut put = |at: usize, e: f64| r[at] = if e.is_finite() { e } else { 0.0 };
    for (i, (m, s)) in log.measured.iter().zip(&sim.measured).enumerate() {
        for k in 0..7 {
            put(per * i + k, (s[k] - m[k]) / scale.measured[k]);
        }
    }
    for (i, (c, s)) in log.command.iter().zip(&sim.command).enumerate() {
        for k in 0..7 {
            put(per * i + 7 + k, (s[k] - c[k]) / scale.command[k]);
        }
    }
    r
}

/// Each joint's RMS difference of a replay from the log (SI), finite values only.
fn joint_rms(log: &Log, sim: &[[f64; 7]]) -> [f64; 7] {
    std::array::from_fn(|k| {
        let (mut sum, mut n) = (0.0, 0usize);
        for (m, s) in log.measured.iter().zip(sim) {
            let e = s[k] - m[k];
            if e.is_finite() {
                sum += e * e;
                n += 1;
            }
        }
        if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
    })
}

/// One fitted parameter.
#[derive(Clone, Debug, Serialize)]
pub struct Fitted {
    /// Dotted key.
    pub key: String,
    /// Value in the robot file the fit started from.
    pub initial: f64,
    /// Fitted value; `None` when the log cannot determine it.
    pub value: Option<f64>,
    /// 95 % confidence interval; `None` when the log cannot determine it.
    pub ci95: Option<[f64; 2]>,
    /// Whether the log determines it.
    pub identifiable: bool,
    /// Why not, when it is not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub why_not: Option<String>,
}

/// One joint's fit, in its unit (mm or deg).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct JointFit {
    /// RMS of the twin's measurement less the log's, before the fit.
    pub before: f64,
    /// The same after.
    pub after: f64,
    /// `mm` or `deg`.
    pub unit: &'static str,
}

/// What identification found (`fulcrum identify --json`).
#[derive(Clone, Debug, Serialize)]
pub struct Identification {
    /// The parameters.
    pub params: Vec<Fitted>,
    /// RMS of the weighted residual before the fit (no unit: each joint in units of its logged
    /// tracking error).
    pub residual_before: f64,
    /// The same after.
    pub residual_after: f64,
    /// Each joint's RMS difference, before and after.
    pub joints: BTreeMap<&'static str, JointFit>,
    /// Cycles fitted.
    pub cycles: usize,
    /// Replays run.
    pub replays: usize,
    /// How the optimiser ended.
    pub termination: String,
    /// Whether the log's actuator commands were fitted too (`/slave/servo_jf`).
    pub commands_fitted: bool,
    /// The twin before the fit, one a cycle (for the plot).
    #[serde(skip)]
    pub sim_before: Replay,
    /// The twin after the fit.
    #[serde(skip)]
    pub sim_after: Replay,
    /// The robot file's description with the fitted values (the others as they were).
    #[serde(skip)]
    pub fitted: Option<RobotDescription>,
}

/// The least-squares problem the optimiser sees: the fitted parameters relative to their starting
/// values.
struct Problem<'a> {
    robot: &'a RobotDescription,
    log: &'a Log,
    params: Vec<Param>,
    scale: Scales,
    x: lm::DVector<f64>,
    cache: RefCell<Option<(Vec<f64>, DVector<f64>)>>,
    replays: RefCell<usize>,
    progress: &'a dyn Fn(usize),
    failure: RefCell<Option<String>>,
}

/// nalgebra as the optimiser crate builds on it.
mod lm {
    pub use levenberg_marquardt_nalgebra::{DMatrix, DVector, Dyn, Owned};
}

/// Forward-difference step, relative to the parameter: 10 %. The replay's servos close their
/// loops on quantised counts, so at steps of a per cent the residual is jagged (a change may move
/// no count, or flip many) and the slope it gives is noise; at 10 % it gives the trend.
const STEP: f64 = 0.1;

impl<'a> Problem<'a> {
    /// The problem at the starting values (all relative values 1), `replays` already run.
    fn new(
        robot: &'a RobotDescription,
        log: &'a Log,
        params: Vec<Param>,
        scale: Scales,
        replays: usize,
        progress: &'a dyn Fn(usize),
    ) -> Self {
        Self {
            robot,
            log,
            x: lm::DVector::from_element(params.len(), 1.0),
            params,
            scale,
            cache: RefCell::new(None),
            replays: RefCell::new(replays),
            progress,
            failure: RefCell::new(None),
        }
    }

    fn values(&self, x: &[f64]) -> Vec<f64> {
        self.params.iter().zip(x).map(|(p, x)| p.initial * x).collect()
    }

    /// The residuals at relative values `x`, cached for the last one.
    fn at(&self, x: &[f64]) -> Option<DVector<f64>> {
        if let Some((cx, r)) = &*self.cache.borrow()
            && cx == x
        {
            return Some(r.clone());
        }
        let d = match with_values(self.robot, &self.params, &self.values(x)).and_then(|d| replay(&d, self.log)) {
            Ok(sim) => sim,
            Err(e) => {
                *self.failure.borrow_mut() = Some(e.to_string());
                return None;
            }
        };
        *self.replays.borrow_mut() += 1;
        (self.progress)(*self.replays.borrow());
        let r = residuals(self.log, &d, &self.scale);
        *self.cache.borrow_mut() = Some((x.to_vec(), r.clone()));
        Some(r)
    }

    /// The Jacobian by forward differences at `x`.
    fn jacobian_at(&self, x: &[f64]) -> Option<DMatrix<f64>> {
        let r0 = self.at(x)?;
        let mut j = DMatrix::zeros(r0.len(), x.len());
        for c in 0..x.len() {
            let mut xp = x.to_vec();
            xp[c] += STEP;
            let rp = self.at(&xp)?;
            j.set_column(c, &((rp - &r0) / STEP));
        }
        // Leave the cache at `x`, where the optimiser asks next.
        *self.cache.borrow_mut() = Some((x.to_vec(), r0));
        Some(j)
    }
}

impl levenberg_marquardt::LeastSquaresProblem<f64, lm::Dyn, lm::Dyn> for Problem<'_> {
    type ResidualStorage = lm::Owned<f64, lm::Dyn>;
    type JacobianStorage = lm::Owned<f64, lm::Dyn, lm::Dyn>;
    type ParameterStorage = lm::Owned<f64, lm::Dyn>;

    fn set_params(&mut self, x: &lm::DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> lm::DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<lm::DVector<f64>> {
        let x: Vec<f64> = self.x.iter().copied().collect();
        self.at(&x).map(|r| lm::DVector::from_vec(r.as_slice().to_vec()))
    }

    fn jacobian(&self) -> Option<lm::DMatrix<f64>> {
        let x: Vec<f64> = self.x.iter().copied().collect();
        self.jacobian_at(&x).map(|j| lm::DMatrix::from_column_slice(j.nrows(), j.ncols(), j.as_slice()))
    }
}

/// A relative confidence half-width above which a parameter counts as not determined.
pub const MAX_RELATIVE_CI: f64 = 0.5;

/// How many times the quadratic model's prediction the objective may rise at both ends of a
/// parameter's interval before the fitted value counts as a notch of a jagged objective.
pub const NOTCH: f64 = 4.0;

/// Fits the parameters `keys` of `robot` to the log; `progress(replays)` after each replay.
pub fn identify(
    robot: &RobotDescription,
    log: &Log,
    keys: &[String],
    progress: &dyn Fn(usize),
) -> Result<Identification, IdentifyError> {
    let all = params(robot, keys)?;
    let checked = crate::checked_robot(robot.clone()).map_err(IdentifyError::Replay)?;
    let ws = Workstation::new(checked).map_err(|e| IdentifyError::Replay(e.to_string()))?;
    check_robot(log, robot, &ws)?;
    let scale = Scales { measured: scales(log, &ws), command: command_scales(log) };
    let sim_before = replay_on(&ws, log);
    let r_before = residuals(log, &sim_before, &scale);
    let m = r_before.len() as f64;
    // Parameters the replay does not depend on at all are left out of the fit.
    let probe = Problem::new(robot, log, all.clone(), scale, 1, progress);
    *probe.cache.borrow_mut() = Some((vec![1.0; all.len()], r_before.clone()));
    let j0 = probe
        .jacobian_at(&vec![1.0; all.len()])
        .ok_or_else(|| IdentifyError::Replay(probe.failure.borrow().clone().unwrap_or_default()))?;
    let mut replays = *probe.replays.borrow();
    let mut live: Vec<usize> = (0..all.len()).filter(|&c| j0.column(c).norm() > 0.0).collect();
    let mut fitted: Vec<Fitted> = all
        .iter()
        .map(|p| Fitted {
            key: p.key.clone(),
            initial: p.initial,
            value: None,
            ci95: None,
            identifiable: false,
            why_not: Some(
                "the replay does not change when it changes: the log holds nothing that depends on it".into(),
            ),
        })
        .collect();
    let (mut sim_after, mut termination) = (sim_before.clone(), "nothing to fit".to_string());
    // Fit the parameters the replay depends on; a parameter found in a notch is left out and the
    // rest fitted again without it (it would have pulled them to its notch).
    while !live.is_empty() {
        let live_params: Vec<Param> = live.iter().map(|&c| all[c].clone()).collect();
        let problem = Problem::new(robot, log, live_params.clone(), scale, replays, progress);
        let (problem, report) =
            levenberg_marquardt::LevenbergMarquardt::new().with_patience(20).with_stepbound(0.5).minimize(problem);
        if let Some(f) = problem.failure.borrow().clone()
            && !report.termination.was_successful()
        {
            return Err(IdentifyError::Replay(format!("the fit stopped: {f}")));
        }
        termination = format!("{:?}", report.termination);
        let x_fit: Vec<f64> = problem.x.iter().copied().collect();
        let j = problem.jacobian_at(&x_fit).ok_or_else(|| {
            IdentifyError::Replay(problem.failure.borrow().clone().unwrap_or_else(|| "the replay failed".into()))
        })?;
        let r = problem.at(&x_fit).expect("the residuals at the fit are cached");
        let ss = r.norm_squared();
        let values = problem.values(&x_fit);
        let dof = (m - live.len() as f64).max(1.0);
        let s2 = ss / dof;
        let jtj = j.transpose() * &j;
        let cov = jtj.clone().try_inverse().map(|inv| inv * s2);
        // The interval is the quadratic model's: check the model at the interval's ends.
        let smoothness = |i: usize, half: f64| -> Result<Result<(), String>, String> {
            let dx = half / all[live[i]].initial.abs();
            let expected = dx * dx * jtj[(i, i)];
            let mut ratios = Vec::with_capacity(2);
            for sign in [-1.0, 1.0] {
                let mut x = x_fit.clone();
                x[i] += sign * dx;
                let rs = problem.at(&x).ok_or_else(|| problem.failure.borrow().clone().unwrap_or_default())?;
                ratios.push((rs.norm_squared() - ss) / expected);
            }
            if ratios.iter().any(|q| *q <= NOTCH) {
                Ok(Ok(()))
            } else {
                Ok(Err(format!(
                    "the fitted value sits in a notch of a jagged objective: at the two ends of its interval the residual rose {:.1} and {:.1} times what the linearisation predicts (the log's few counts of this joint happen to agree there; the log does not determine it)",
                    ratios[0], ratios[1]
                )))
            }
        };
        let halves: Vec<Option<f64>> = (0..live.len())
            .map(|i| cov.as_ref().map(|cv| 1.96 * cv[(i, i)].max(0.0).sqrt() * all[live[i]].initial.abs()))
            .collect();
        let mut notched = Vec::new();
        for (i, half) in halves.iter().enumerate() {
            if let Some(h) = half
                && h.is_finite()
                && *h <= MAX_RELATIVE_CI * values[i].abs()
                && let Err(why) = smoothness(i, *h).map_err(IdentifyError::Replay)?
            {
                notched.push((live[i], why));
            }
        }
        if !notched.is_empty() {
            replays = *problem.replays.borrow();
            for (c, why) in notched {
                fitted[c].why_not = Some(why);
                live.retain(|&l| l != c);
            }
            continue;
        }
        for (i, &c) in live.iter().enumerate() {
            let v = values[i];
            let half = halves[i];
            let f = &mut fitted[c];
            match half {
                Some(h) if h.is_finite() && h <= MAX_RELATIVE_CI * v.abs() => {
                    f.value = Some(v);
                    f.ci95 = Some([v - h, v + h]);
                    f.identifiable = true;
                    f.why_not = None;
                }
                Some(h) if h.is_finite() => {
                    f.why_not = Some(format!(
                        "its 95 % confidence interval, +-{h:.3e}, is wider than {:.0} % of the value the fit reached ({v:.4e}): the log barely depends on it, or only together with another parameter",
                        MAX_RELATIVE_CI * 100.0
                    ));
                }
                _ => {
                    f.why_not = Some(
                        "the fit's normal matrix is singular: the log determines it only together with another parameter"
                            .into(),
                    );
                }
            }
        }
        replays = *problem.replays.borrow();
        let d = with_values(robot, &live_params, &values)?;
        sim_after = replay(&d, log)?;
        replays += 1;
        break;
    }
    let r_after = residuals(log, &sim_after, &scale);
    let (jb, ja) = (joint_rms(log, &sim_before.measured), joint_rms(log, &sim_after.measured));
    let joints = (0..7)
        .map(|k| {
            let (u, f) = unit(k);
            (JOINTS[k], JointFit { before: jb[k] * f, after: ja[k] * f, unit: u })
        })
        .collect();
    // The robot file with the determined values; the others as they were.
    let (keep, vals): (Vec<Param>, Vec<f64>) =
        fitted.iter().zip(&all).filter_map(|(f, p)| f.value.map(|v| (p.clone(), v))).unzip();
    let fitted_description = with_values(robot, &keep, &vals)?;
    Ok(Identification {
        params: fitted,
        residual_before: (r_before.norm_squared() / m).sqrt(),
        residual_after: (r_after.norm_squared() / m).sqrt(),
        joints,
        cycles: log.setpoint.len(),
        commands_fitted: !log.command.is_empty(),
        replays,
        termination,
        sim_before,
        sim_after,
        fitted: Some(fitted_description),
    })
}
