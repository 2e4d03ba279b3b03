//! The measurements of Sec. V: RMS tracking error per joint, eq. (44), and latency per joint.
//!
//! The error is the setpoint (from the slave inverse kinematics) minus the joint's position, over
//! the cycles in which teleoperation is engaged, the position taken two ways ([`Measure`]): as
//! the robot's own sensors measure it (the motor encoders of the linear joints, theta0 and the
//! yaw, the analog sensors of the roll and the gripper, compensated into joint positions), which
//! is how the paper measured eq. (44), and the joint's true position, which only a simulation
//! knows. The two differ by what the sensors cannot see: the backlash and compliance between a
//! motor and its joint, a sensor's noise and calibration error. The latency is measured from the
//! signals: the delay `tau` that best aligns the commanded and the followed motion, i.e.
//! minimises `RMS(setpoint(t - tau) - position(t))`, searched over whole servo cycles (coarse,
//! then fine about the coarse minimum) and refined by a parabola through the minimum and its
//! neighbours.

use serde::Serialize;

/// A tracking trace: one entry per servo cycle.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Time (s).
    pub time: Vec<f64>,
    /// Setpoints `l0 l1 l2 theta0 theta1 theta2 gripper`.
    pub setpoint: Vec<[f64; 7]>,
    /// The joints as the slave's sensors measure them (`measured_js`), same order.
    pub measured: Vec<[f64; 7]>,
    /// True joint positions, same order.
    pub actual: Vec<[f64; 7]>,
    /// Whether teleoperation was engaged.
    pub engaged: Vec<bool>,
    /// Force feedback's signals, in a run with force feedback.
    pub ports: Option<PortTrace>,
    /// The supervisory mode's prediction, in a run of it.
    pub prediction: Option<PredictionTrace>,
}

/// What a run of the supervisory mode measures of the console's prediction
/// (`fulcrum_control::supervisory`): when the slave takes a command, how far its new setpoint is
/// from the pose the console predicted for it when it sent that command; and every cycle, how far
/// the prediction is ahead of the pose the slave last confirmed (its `measured_cp` in the feedback).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PredictionTrace {
    /// The console's prediction as each of its recent commands was sent: (sequence, tool position).
    pub predicted: std::collections::VecDeque<(u64, nalgebra::Vector3<f64>)>,
    /// The last command the slave had taken.
    pub taken: Option<u64>,
    /// The prediction's error (m), once per command the slave took while engaged with a
    /// prediction for it.
    pub errors: Vec<f64>,
    /// The prediction's lead over the confirmed pose (m), each cycle with both.
    pub leads: Vec<f64>,
    /// Each cycle: the predicted position, the confirmed one and the slave's setpoint (F, m;
    /// NaN where there is none), for the plot.
    pub positions: Vec<[[f64; 3]; 3]>,
}

impl PredictionTrace {
    /// Commands remembered: two seconds at 1 kHz, as the master side remembers them.
    pub const REMEMBERED: usize = 2048;

    /// One cycle: the console's last command `sent` with its prediction and the pose confirmed,
    /// and the slave's last command taken with its setpoint while it moves to a goal.
    pub fn push(
        &mut self,
        sent: (u64, Option<nalgebra::Vector3<f64>>, Option<nalgebra::Vector3<f64>>),
        taken: (Option<u64>, Option<nalgebra::Vector3<f64>>),
    ) {
        let (seq, predicted, confirmed) = sent;
        let xyz = |v: Option<nalgebra::Vector3<f64>>| v.map_or([f64::NAN; 3], |v| [v.x, v.y, v.z]);
        self.positions.push([xyz(predicted), xyz(confirmed), xyz(taken.1)]);
        if let Some(p) = predicted {
            if self.predicted.len() == Self::REMEMBERED {
                self.predicted.pop_front();
            }
            self.predicted.push_back((seq, p));
            if let Some(c) = confirmed {
                self.leads.push((p - c).norm());
            }
        }
        if let (Some(k), Some(setpoint)) = taken
            && self.taken != Some(k)
            && let Ok(i) = self.predicted.binary_search_by_key(&k, |(s, _)| *s)
        {
            // Pushed in the order sent: sorted by sequence number.
            self.errors.push((self.predicted[i].1 - setpoint).norm());
        }
        self.taken = taken.0;
    }
}

/// What a force-feedback run measures every cycle: the force on the hand and on the tissue, and
/// the energy through the two ports ([`fulcrum_control::force_feedback::PortEnergy`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PortTrace {
    /// The energy through the ports.
    pub energy: fulcrum_control::force_feedback::PortEnergy,
    /// `|servo_cf|`'s force on the hand and `|measured_cf|`'s force on the tool (N), each cycle.
    pub forces: Vec<[f64; 2]>,
    /// The port energy (J), each cycle.
    pub energy_j: Vec<f64>,
    /// The largest kinetic energy the two devices held at once over the run (J), the master's
    /// (with the hand on it) weighted as the hand's port is, by motion over force scale: what a
    /// passive teleoperator could give back through its ports beyond what entered.
    pub kinetic_max: f64,
}

impl PortTrace {
    /// Nothing yet, for a teleoperator of these scales.
    pub fn new(motion_scale: f64, force_scale: f64) -> Self {
        Self {
            energy: fulcrum_control::force_feedback::PortEnergy::new(motion_scale, force_scale),
            forces: Vec::new(),
            energy_j: Vec::new(),
            kinetic_max: 0.0,
        }
    }

    /// One cycle of length `dt` (s): the master's `servo_cf` and `measured_cv`, the slave's
    /// `measured_cf` and `measured_cv`, and the kinetic energies of the master (with the hand)
    /// and of the slave (J).
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        servo_cf: &[f64; 6],
        master_cv: &[f64; 6],
        measured_cf: &[f64; 6],
        slave_cv: &[f64; 6],
        dt: f64,
        kinetic: (f64, f64),
    ) {
        self.energy.add(servo_cf, master_cv, measured_cf, slave_cv, dt);
        let stored = kinetic.0 * self.energy.motion_scale / self.energy.force_scale + kinetic.1;
        // NaN wins, as in the energy.
        if !(stored <= self.kinetic_max) {
            self.kinetic_max = stored;
        }
        let norm = |w: &[f64; 6]| (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        self.forces.push([norm(servo_cf), norm(measured_cf)]);
        self.energy_j.push(self.energy.energy);
    }
}

impl Trace {
    /// Appends one cycle.
    pub fn push(&mut self, t: f64, setpoint: [f64; 7], measured: [f64; 7], actual: [f64; 7], engaged: bool) {
        self.time.push(t);
        self.setpoint.push(setpoint);
        self.measured.push(measured);
        self.actual.push(actual);
        self.engaged.push(engaged);
    }

    /// Number of cycles.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// The positions a measure compares the setpoints with.
    pub fn positions(&self, m: Measure) -> &[[f64; 7]] {
        match m {
            Measure::Sensors => &self.measured,
            Measure::Truth => &self.actual,
        }
    }

    /// Cycles engaged.
    pub fn engaged_cycles(&self) -> usize {
        self.engaged.iter().filter(|e| **e).count()
    }
}

/// The lesser, NaN winning: a distance that failed is never taken for clear.
pub fn min_nan(a: f64, b: f64) -> f64 {
    if b < a || b.is_nan() { b } else { a }
}

/// The greater, NaN winning: a worst case that could not be measured is not hidden by the others
/// (`f64::max` takes the number over a NaN).
pub fn max_nan(a: f64, b: f64) -> f64 {
    if b > a || b.is_nan() { b } else { a }
}

/// The unit of servo joint `k` in eq. (44) and the factor from SI to it: mm for the linear joints
/// and the gripper, deg for the angles.
pub fn unit(k: usize) -> (&'static str, f64) {
    if k < 3 || k == 6 { ("mm", 1e3) } else { ("deg", 180.0 / std::f64::consts::PI) }
}

/// Which position the tracking is measured against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Measure {
    /// The joint as the robot's own sensors measure it: the paper's way (Sec. V).
    Sensors,
    /// The joint's true position (the simulation's ground truth).
    Truth,
}

/// What was measured for one joint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct JointTracking {
    /// RMS of setpoint minus position, engaged cycles (SI: m or rad).
    pub rms: f64,
    /// Largest magnitude of the error (SI).
    pub max: f64,
    /// The delay that best aligns setpoint and position (s).
    pub latency: f64,
    /// RMS of the error left once the setpoint is delayed by the latency (SI): what the delay does
    /// not explain.
    pub rms_aligned: f64,
    /// RMS of the setpoint's motion about its mean (SI): how much the joint was asked to move.
    pub motion_rms: f64,
}

/// Step of the coarse latency search (cycles): the error-versus-lag curve is smooth on this scale.
const COARSE: usize = 5;

/// One joint's setpoints and positions, each contiguous, and the cycles' engagement as bit masks
/// (all ones where engaged): what the latency search reads at every lag, laid out so that a lag's
/// sum runs on the vector units.
struct Lagged {
    setpoint: Vec<f64>,
    position: Vec<f64>,
    engaged: Vec<u64>,
}

/// Independent partial sums of one lag's sum: the loop's lanes.
const LANES: usize = 8;

impl Lagged {
    fn new(tr: &Trace, position: &[[f64; 7]], k: usize) -> Self {
        Self {
            setpoint: tr.setpoint.iter().map(|q| q[k]).collect(),
            position: position.iter().map(|q| q[k]).collect(),
            engaged: tr.engaged.iter().map(|&e| if e { u64::MAX } else { 0 }).collect(),
        }
    }

    /// RMS of `setpoint[i - lag] - position[i]` over cycles engaged at both `i` and `i - lag`. A
    /// cycle not engaged adds nothing, whatever its values (a NaN there is masked out, not
    /// multiplied by zero); the sum is taken in `LANES` interleaved partial sums.
    fn rms(&self, lag: usize) -> Option<f64> {
        let pairs = self.position.len().saturating_sub(lag);
        let (s, ms) = (&self.setpoint[..pairs], &self.engaged[..pairs]);
        let from = lag.min(self.position.len());
        let (p, mp) = (&self.position[from..], &self.engaged[from..]);
        let mut sum = [0.0f64; LANES];
        let mut n = [0u64; LANES];
        let mut add = |j: usize, s: f64, p: f64, both: u64| {
            let e = s - p;
            sum[j] += f64::from_bits((e * e).to_bits() & both);
            n[j] += both & 1;
        };
        let chunks =
            s.chunks_exact(LANES).zip(p.chunks_exact(LANES)).zip(ms.chunks_exact(LANES).zip(mp.chunks_exact(LANES)));
        for ((s, p), (ms, mp)) in chunks {
            for j in 0..LANES {
                add(j, s[j], p[j], ms[j] & mp[j]);
            }
        }
        let tail = pairs - pairs % LANES;
        for i in tail..pairs {
            add(i - tail, s[i], p[i], ms[i] & mp[i]);
        }
        let (sum, n) = (sum.iter().sum::<f64>(), n.iter().sum::<u64>());
        (n > 0).then(|| (sum / n as f64).sqrt())
    }
}

/// The tracking of joint `k` (0..7) by the measure `m`, with latency searched up to `max_lag`
/// cycles of `dt` s.
pub fn joint_tracking(tr: &Trace, m: Measure, k: usize, dt: f64, max_lag: usize) -> Option<JointTracking> {
    let position = tr.positions(m);
    let lagged = Lagged::new(tr, position, k);
    let rms = lagged.rms(0)?;
    let engaged: Vec<usize> = (0..tr.len()).filter(|&i| tr.engaged[i]).collect();
    let max = engaged.iter().map(|&i| (tr.setpoint[i][k] - position[i][k]).abs()).fold(0.0, f64::max);
    let mean = engaged.iter().map(|&i| tr.setpoint[i][k]).sum::<f64>() / engaged.len() as f64;
    let motion_rms =
        (engaged.iter().map(|&i| (tr.setpoint[i][k] - mean).powi(2)).sum::<f64>() / engaged.len() as f64).sqrt();
    // Coarse search every COARSE cycles, then every cycle about the coarse minimum.
    let at = |l: usize| lagged.rms(l).unwrap_or(f64::INFINITY);
    let argmin = |lags: &mut dyn Iterator<Item = usize>| {
        lags.map(|l| (l, at(l))).fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
    };
    let (coarse, _) = argmin(&mut (0..=max_lag).step_by(COARSE));
    let (best, best_rms) = argmin(&mut (coarse.saturating_sub(COARSE)..=(coarse + COARSE).min(max_lag)));
    // Parabolic refinement through the neighbours of an interior minimum.
    let mut lag = best as f64;
    if best > 0 && best < max_lag {
        let (a, b, c) = (at(best - 1), best_rms, at(best + 1));
        let den = a - 2.0 * b + c;
        if den > 0.0 {
            lag += (0.5 * (a - c) / den).clamp(-0.5, 0.5);
        }
    }
    Some(JointTracking { rms, max, latency: lag * dt, rms_aligned: best_rms, motion_rms })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sum as first written: one lag, cycle by cycle, skipping the cycles not engaged.
    fn rms_at_lag(tr: &Trace, position: &[[f64; 7]], k: usize, lag: usize) -> Option<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        for (i, p) in position.iter().enumerate().skip(lag) {
            if tr.engaged[i] && tr.engaged[i - lag] {
                let e = tr.setpoint[i - lag][k] - p[k];
                sum += e * e;
                n += 1;
            }
        }
        (n > 0).then(|| (sum / n as f64).sqrt())
    }

    #[test]
    fn the_lane_sums_equal_the_sum_cycle_by_cycle() {
        // A delayed, noisy motion with engaged gaps, and NaN in cycles not engaged.
        use rand::{Rng, SeedableRng};
        let mut tr = Trace::default();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut noise = || rng.random_range(-0.5..0.5);
        for i in 0..1237 {
            let t = i as f64 * 1e-3;
            let sp = [0.3 * (3.0 * t).sin(); 7];
            let late = [0.3 * (3.0 * (t - 0.037)).sin() + 1e-3 * noise(); 7];
            let engaged = !(200..260).contains(&i) && i % 97 != 5;
            let nan = if engaged { 0.0 } else { f64::NAN };
            tr.push(t, sp.map(|v| v + nan), late, late, engaged);
        }
        let lagged = Lagged::new(&tr, &tr.measured, 3);
        for lag in [0, 1, 7, 8, 9, 37, 100, 1236, 1237, 1300] {
            let (a, b) = (lagged.rms(lag), rms_at_lag(&tr, &tr.measured, 3, lag));
            match (a, b) {
                (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-12 * b, "lag {lag}: {a} against {b}"),
                (a, b) => assert_eq!(a, b, "lag {lag}"),
            }
        }
        let jt = joint_tracking(&tr, Measure::Sensors, 3, 1e-3, 400).unwrap();
        assert!((jt.latency - 0.037).abs() < 1e-3, "latency {}", jt.latency);
    }

    #[test]
    fn the_nan_winning_extremes_keep_a_nan() {
        assert_eq!(max_nan(1.0, 2.0), 2.0);
        assert!(max_nan(f64::NAN, 2.0).is_nan() && max_nan(2.0, f64::NAN).is_nan());
        assert_eq!(min_nan(1.0, 2.0), 1.0);
        assert!(min_nan(f64::NAN, 2.0).is_nan() && min_nan(2.0, f64::NAN).is_nan());
        assert_eq!(f64::NAN.max(2.0), 2.0, "what f64::max does, and these do not");
    }
}
