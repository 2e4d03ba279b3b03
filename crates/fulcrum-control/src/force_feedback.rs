//! Force feedback: the force loop of Fig. 11 from the slave back to the master (Sec. VI-A), as
//! pure blocks.
//!
//! The slave side has a wrench to show the surgeon: its Cartesian position error scaled by a
//! stiffness (position-error force feedback, the loop of Fig. 11), or what a force sensor at the
//! tool reads (position-force, Sec. VI-A's alternative). The master renders it on the hand,
//! turned into the master's frame and scaled by the force scale, within its bounds and within
//! what the master's four motors can do. [`PortEnergy`] measures the energy that has entered the
//! teleoperator through its two ports, the hand's and the tissue's, from the same signals the log
//! carries. `docs/teleoperation.md` gives the sources and the conventions.
//!
//! Twists are `(linear, angular)` and wrenches `(force, torque)`, each `x y z`: the order of
//! ROS's `geometry_msgs/Twist` and `Wrench`.

use fulcrum_kinematics::se3::{Se3, log3};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// A twist `(linear, angular)`: m/s and rad/s.
pub type Twist6 = [f64; 6];
/// A wrench `(force, torque)`: N and N m.
pub type Wrench6 = [f64; 6];

/// What makes the supervisory mode's goals after the first ([`ForceFeedbackDescription::supervisory_goals`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalSource {
    /// The period `supervisory_period`, and the mark button.
    #[default]
    Periodic,
    /// The mark button only.
    Marked,
}

/// Where the force the master renders comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
pub enum Architecture {
    /// No force feedback: the master compensates its handle's weight only (Fig. 12 as built).
    #[default]
    #[serde(rename = "none")]
    None,
    /// The slave's Cartesian position error (measured less setpoint) times a stiffness (Fig. 11).
    #[serde(rename = "position-error")]
    PositionError,
    /// Position-position, the classic bilateral coupling (a spring between the two devices,
    /// Lawrence 1993's two-channel position-position): the master renders the stiffness times
    /// the slave's measured pose less where the master's handle is now, mapped
    /// ([`moved_setpoint`]); the slave servos to the master's pose. Under delay the spring joins
    /// poses of different times and makes energy.
    #[serde(rename = "pp")]
    PositionPosition,
    /// Position-force: the wrench a force sensor at the slave's tool reads (Sec. VI-A).
    #[serde(rename = "pf")]
    PositionForce,
    /// Position-force with the time-domain passivity approach at the master's port (Hannaford
    /// and Ryu 2002): a passivity observer of the energy that has entered the link, slave and
    /// tissue through the hand, and a passivity controller that adds the damping which keeps it
    /// from going below zero ([`PassivityController`]).
    #[serde(rename = "tdpa")]
    Tdpa,
    /// Wave variables (Niemeyer and Slotine): the master sends the wave of its velocity and the
    /// hand's force, the slave answers with the wave of its velocity and the tool's force, and
    /// the slave moves at the velocity its wave gives ([`WaveTransform`]): the channel is passive
    /// for any constant delay.
    #[serde(rename = "wave")]
    Wave,
    /// Lawrence's four channels (IEEE T-RA 9(5), 1993), for a position-servoed slave: the master
    /// renders the tool's sensed force (C2) plus position-position's spring (C4); the slave
    /// servos to the master's mapped pose (C1) moved by an admittance on the hand's force, as
    /// the master's handle sensor reads it and the command carries it, less the tool's (C3, with
    /// the local force feedback of Hashtrudi-Zaad and Salcudean 2002; [`ForceAdmittance`]).
    #[serde(rename = "four-channel")]
    FourChannel,
    /// The supervisory mode for long delays (Sec. VI-A; [`crate::supervisory`]): the master sends
    /// goals (CRTK `move_cp`: the handle's pose every `supervisory_period`), the slave moves to
    /// each on its own at bounded speeds under its force limiter, and the master predicts the
    /// tool's pose beside the one the slave confirms. Nothing is rendered on the hand.
    #[serde(rename = "supervisory")]
    Supervisory,
}

impl Architecture {
    /// Every architecture, by its name in the robot file and on the command line.
    pub const ALL: [(&'static str, Architecture); 8] = [
        ("none", Self::None),
        ("position-error", Self::PositionError),
        ("pp", Self::PositionPosition),
        ("pf", Self::PositionForce),
        ("tdpa", Self::Tdpa),
        ("wave", Self::Wave),
        ("four-channel", Self::FourChannel),
        ("supervisory", Self::Supervisory),
    ];

    /// Its name in the robot file and on the command line.
    pub fn name(self) -> &'static str {
        Self::ALL.iter().find(|(_, a)| *a == self).map_or("none", |(n, _)| n)
    }

    /// Whether the master renders a force on the hand: every architecture but `none` and the
    /// supervisory mode, whose hand is out of the loop.
    pub fn renders(self) -> bool {
        !matches!(self, Self::None | Self::Supervisory)
    }

    /// The architecture of a name; `None` when there is no such name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, a)| *a)
    }
}

/// `[control.force_feedback]`: the architecture, the scales and the bounds.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForceFeedbackDescription {
    /// Where the rendered force comes from.
    pub architecture: Architecture,
    /// Force at the hand per force at the tool (N/N), and torque per torque: apart from the motion
    /// scale (`control.teleop.position_scale`).
    pub force_scale: f64,
    /// Position-error feedback: the slave-side force per metre of the tool's position error (N/m).
    pub position_gain: f64,
    /// Position-error feedback: the slave-side torque per radian of the tool's roll error (N m/rad).
    pub roll_gain: f64,
    /// Largest force rendered on the hand (N).
    pub force_max: f64,
    /// Largest torque rendered on the hand about the stylus (N m).
    pub torque_max: f64,
    /// `tdpa`: the passivity controller's largest damping of a joint, in the joint's inertia per
    /// servo period (`plant.master.inertia / dt`; dimensionless). A damper much above one
    /// overshoots within a servo period and chatters; a deficit it cannot take out at once is
    /// taken out in the next cycles.
    #[serde(default = "default_damping_max")]
    pub damping_max: f64,
    /// `wave`: the wave impedance `b` (N s/m, slave side): the force per velocity at which a wave
    /// passes unreflected; larger is stiffer and more sluggish in free motion.
    #[serde(default = "default_wave_impedance")]
    pub wave_impedance: f64,
    /// `wave`: the cutoff of the first-order low-pass on each wave that arrives (Hz). A filter
    /// whose gain is nowhere above one keeps the channel passive (Niemeyer and Slotine 2004), and
    /// damps the reflections that a position-servoed slave and a one-cycle loop otherwise ring
    /// with at a quarter of the servo rate.
    #[serde(default = "default_wave_filter_hz")]
    pub wave_filter_hz: f64,
    /// `wave`: the drift correction's gain (1/s): the slave's velocity gains this much of the
    /// gap between the master's mapped position (as the command carries it) and the position the
    /// waves integrated to (Chopra, Spong, Ortega and Barabanov, "On tracking performance in
    /// bilateral teleoperation", IEEE T-RO 22(4), 2006). Zero: the waves alone, whose integral
    /// wanders from the master's.
    #[serde(default)]
    pub wave_drift_gain: f64,
    /// `pp`: a damper on the master's own motion (N s/m, slave side: the force at the tool per
    /// m/s of the handle's velocity mapped to the tool; the roll's in the ratio `roll_gain /
    /// position_gain`), the local dissipation with which Lee and
    /// Spong ("Passive bilateral teleoperation with constant time delay", IEEE T-RO 22(2), 2006)
    /// make a delayed position coupling passive. Under a round trip `T` the spring joins the
    /// master's pose to its own of `T` ago; a damper of at least [`PP_DAMPING_PER_ROUND_TRIP`] `k_p T`
    /// takes out more than that spring can put in at any frequency (`docs/teleoperation.md`). Zero: the spring alone.
    #[serde(default)]
    pub pp_damping: f64,
    /// `four-channel`: the stiffness `k_c` of the slave's admittance on the force error (N/m,
    /// slave side): a steady excess of the hand's scaled force over the tool's moves the
    /// setpoint by that excess over `k_c`.
    #[serde(default = "default_four_channel_stiffness")]
    pub four_channel_stiffness: f64,
    /// `four-channel`: the damping `b_c` of that admittance (N s/m): the offset settles with the
    /// time constant `b_c / k_c` in free motion.
    #[serde(default = "default_four_channel_damping")]
    pub four_channel_damping: f64,
    /// `supervisory`: the time between the goals the master sends (s): the handle's pose is
    /// taken as the next goal this often while the clutch is pressed (with `supervisory_goals =
    /// "periodic"`).
    #[serde(default = "default_supervisory_period")]
    pub supervisory_period: f64,
    /// `supervisory`: what makes a goal after the one taken at the clutch's press: the period
    /// (`"periodic"`, the default: a scenario's or a recording's hand has no button) or only the
    /// operator's mark button (`"marked"`: the console's `G` key, Python's `mark_goal`). In
    /// either, a press of the mark button takes the handle's pose as the next goal at once.
    #[serde(default)]
    pub supervisory_goals: GoalSource,
    /// `supervisory`: the slave's largest tool-tip speed on the way to a goal (m/s, slave side).
    #[serde(default = "default_supervisory_speed")]
    pub supervisory_speed: f64,
    /// `supervisory`: the slave's largest rate of turn on the way to a goal (rad/s).
    #[serde(default = "default_supervisory_turn_rate")]
    pub supervisory_turn_rate: f64,
}

fn default_supervisory_period() -> f64 {
    0.1
}

fn default_supervisory_speed() -> f64 {
    0.05
}

fn default_supervisory_turn_rate() -> f64 {
    3.0
}

fn default_four_channel_stiffness() -> f64 {
    500.0
}

fn default_four_channel_damping() -> f64 {
    25.0
}

fn default_wave_impedance() -> f64 {
    20.0
}

fn default_wave_filter_hz() -> f64 {
    5.0
}

fn default_damping_max() -> f64 {
    1.0
}

impl Default for ForceFeedbackDescription {
    /// No force feedback (the robot files without the section), with the bounds of the 1999
    /// master's motors.
    fn default() -> Self {
        Self {
            architecture: Architecture::None,
            force_scale: 1.0,
            position_gain: 300.0,
            roll_gain: 0.05,
            force_max: 4.0,
            torque_max: 0.03,
            damping_max: default_damping_max(),
            wave_impedance: default_wave_impedance(),
            wave_filter_hz: default_wave_filter_hz(),
            wave_drift_gain: 0.0,
            pp_damping: 0.0,
            four_channel_stiffness: default_four_channel_stiffness(),
            four_channel_damping: default_four_channel_damping(),
            supervisory_period: default_supervisory_period(),
            supervisory_goals: GoalSource::Periodic,
            supervisory_speed: default_supervisory_speed(),
            supervisory_turn_rate: default_supervisory_turn_rate(),
        }
    }
}

/// A bad value of the section: its dotted key, the value and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`control.force_feedback.{key}` = {value}: {reason}")]
pub struct ForceFeedbackError {
    /// The key under `control.force_feedback`.
    pub key: &'static str,
    /// The value.
    pub value: f64,
    /// Why it is refused.
    pub reason: &'static str,
}

impl ForceFeedbackDescription {
    /// Refuses a scale, gain or bound that is not finite and positive (gains may be zero).
    pub fn validate(&self) -> Result<(), ForceFeedbackError> {
        for (key, value, zero_ok) in [
            ("force_scale", self.force_scale, false),
            ("position_gain", self.position_gain, true),
            ("roll_gain", self.roll_gain, true),
            ("force_max", self.force_max, true),
            ("torque_max", self.torque_max, true),
            ("damping_max", self.damping_max, true),
            ("wave_impedance", self.wave_impedance, false),
            ("wave_filter_hz", self.wave_filter_hz, false),
            ("wave_drift_gain", self.wave_drift_gain, true),
            ("pp_damping", self.pp_damping, true),
            ("four_channel_stiffness", self.four_channel_stiffness, false),
            ("four_channel_damping", self.four_channel_damping, false),
            ("supervisory_period", self.supervisory_period, false),
            ("supervisory_speed", self.supervisory_speed, false),
            ("supervisory_turn_rate", self.supervisory_turn_rate, false),
        ] {
            let ok = value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0));
            if !ok {
                let reason = if zero_ok { "must be finite and not negative" } else { "must be finite and positive" };
                return Err(ForceFeedbackError { key, value, reason });
            }
        }
        // `pp`'s damper on the roll is `pp_damping k_roll / k_p`: a roll spring without a
        // translation spring would get no damper, and its delayed spring could make energy.
        if self.pp_damping > 0.0 && self.position_gain == 0.0 && self.roll_gain > 0.0 {
            return Err(ForceFeedbackError {
                key: "pp_damping",
                value: self.pp_damping,
                reason: "needs `position_gain` > 0 where `roll_gain` > 0: the roll's damper is \
                         pp_damping * roll_gain / position_gain",
            });
        }
        Ok(())
    }

    /// Whether the master renders anything.
    pub fn on(&self) -> bool {
        self.architecture != Architecture::None
    }

    /// The slave-side wrench to show the surgeon (fulcrum frame F): for position-error feedback
    /// from the slave's measured and setpoint poses (for position-position the setpoint is where
    /// the master is now, [`moved_setpoint`]) (the force `k (p_measured - p_setpoint)`, the
    /// torque `k_roll` times the roll error about the tool's axis, `z` of the measured pose); for
    /// position-force what the tool's force sensor reads (`sensed`); for four channels the sum
    /// of the two (C2 and C4, the setpoint moved as for position-position); nothing without
    /// feedback.
    /// A pose or reading that is not finite gives no wrench.
    pub fn slave_wrench(&self, measured: &Se3, setpoint: &Se3, sensed: &Wrench6) -> Wrench6 {
        let w = match self.architecture {
            // Wave variables render from the waves ([`WaveTransform`]), not from a wrench; the
            // supervisory mode renders nothing.
            Architecture::None | Architecture::Wave | Architecture::Supervisory => [0.0; 6],
            Architecture::PositionForce | Architecture::Tdpa => *sensed,
            Architecture::PositionError | Architecture::PositionPosition => self.spring(measured, setpoint),
            Architecture::FourChannel => {
                let k = self.spring(measured, setpoint);
                std::array::from_fn(|i| sensed[i] + k[i])
            }
        };
        if w.iter().all(|x| x.is_finite()) { w } else { [0.0; 6] }
    }

    /// `slave` (the slave-side wrench of [`Self::slave_wrench`]) with `pp`'s damper on the
    /// master's own motion: `-pp_damping` times the handle's linear velocity, and `-pp_damping
    /// k_roll / k_p` times its angular velocity (the roll's damper in the ratio of its spring to
    /// the translation's: one time constant, one condition on the delay), both mapped to the tool
    /// ([`to_tool`]; `twist` is the handle's, master base frame). Unchanged under any other
    /// architecture or without a damper; a twist that is not a number renders nothing, as a
    /// wrench that is not one does ([`Self::slave_wrench`]): the spring without its damper could
    /// make energy.
    pub fn with_pp_damping(&self, slave: Wrench6, twist: &Twist6, r_fm: &Matrix3<f64>, position_scale: f64) -> Wrench6 {
        if self.architecture != Architecture::PositionPosition || self.pp_damping == 0.0 {
            return slave;
        }
        let (v, w) = to_tool(twist, r_fm, position_scale);
        let b_roll = if self.position_gain > 0.0 { self.pp_damping * self.roll_gain / self.position_gain } else { 0.0 };
        let (f, m) = (v * self.pp_damping, w * b_roll);
        let out = [slave[0] - f.x, slave[1] - f.y, slave[2] - f.z, slave[3] - m.x, slave[4] - m.y, slave[5] - m.z];
        if out.iter().all(|x| x.is_finite()) { out } else { [0.0; 6] }
    }

    /// The spring of position-error feedback: `k (p_measured - p_setpoint)` and `k_roll` times
    /// the roll error about the tool's axis.
    fn spring(&self, measured: &Se3, setpoint: &Se3) -> Wrench6 {
        let f = (measured.p - setpoint.p) * self.position_gain;
        let axis = measured.r.column(2).into_owned();
        let roll = log3(&(measured.r * setpoint.r.transpose())).dot(&axis);
        let m = axis * (self.roll_gain * roll);
        [f.x, f.y, f.z, m.x, m.y, m.z]
    }

    /// The wrench the master should apply to the hand (master base frame, about the handle point),
    /// from the slave-side wrench: turned by `r_fm` (master to fulcrum directions) into the
    /// master's frame and scaled by the force scale; the torque kept about the stylus axis
    /// `stylus` (unit, master base frame) only, the one rotation the master's motors turn; the
    /// force and the torque each bounded in magnitude (direction kept).
    pub fn hand_wrench(&self, slave: &Wrench6, r_fm: &Matrix3<f64>, stylus: &Vector3<f64>) -> Wrench6 {
        let to_master = r_fm.transpose() * self.force_scale;
        let f = bounded(to_master * Vector3::new(slave[0], slave[1], slave[2]), self.force_max);
        let m = to_master * Vector3::new(slave[3], slave[4], slave[5]);
        let m = bounded(stylus * m.dot(stylus), self.torque_max);
        [f.x, f.y, f.z, m.x, m.y, m.z]
    }
}

/// The handle's twist (master base frame) as the teleoperation maps it to the tool (fulcrum
/// frame): the linear velocity turned by `r_fm` and scaled by the motion scale, the angular turned.
pub fn to_tool(twist: &Twist6, r_fm: &Matrix3<f64>, position_scale: f64) -> (Vector3<f64>, Vector3<f64>) {
    (
        r_fm * Vector3::new(twist[0], twist[1], twist[2]) * position_scale,
        r_fm * Vector3::new(twist[3], twist[4], twist[5]),
    )
}

/// `pp_damping` per `position_gain` and round trip that passivates position-position against its
/// own delayed spring: the largest `-sin(theta) / theta` (0.21723 at `tan(theta) = theta`, 4.493
/// rad; rounded up), the
/// most the spring `k (x(t - T) - x(t))` gives a sinusoidal motion per `k T` and the damper's
/// `b omega` ([`ForceFeedbackDescription::pp_damping`], `docs/teleoperation.md`).
pub const PP_DAMPING_PER_ROUND_TRIP: f64 = 0.2173;

/// Where the slave's setpoint would be now: `setpoint`, the one the slave servoed to on the
/// master's command of handle pose `then`, moved as the teleoperation maps the handle's motion
/// since to `now` (`R_tool = r_fm R_handle r_handle_tool`, `p_tool = p_0 + r_fm (p_handle - p_0')
/// scale`): the translation by `r_fm (now.p - then.p) scale`, the rotation by `r_fm` of the
/// handle's rotation since. Position-position feedback renders the slave's measured pose less
/// this one: with no delay it is position-error feedback; under delay the slave's pose of one
/// time against the master's of a later one.
pub fn moved_setpoint(setpoint: &Se3, then: &Se3, now: &Se3, r_fm: &Matrix3<f64>, scale: f64) -> Se3 {
    let w = r_fm * log3(&(now.r * then.r.transpose()));
    let angle = w.norm();
    let turn = if angle > 0.0 { fulcrum_kinematics::se3::exp3(&(w / angle), angle) } else { Matrix3::identity() };
    Se3::new(turn * setpoint.r, setpoint.p + r_fm * (now.p - then.p) * scale)
}

/// Wave variables (Niemeyer and Slotine, "Stable adaptive teleoperation", IEEE J. Oceanic Eng.
/// 16(1), 1991; "Telemanipulation with time delays", IJRR 23(9), 2004), per axis of the
/// translation in the fulcrum frame F, slave-side units: a velocity `xd` and a force `f` (the
/// force the side's device exerts on what the channel drives: the hand's push at the master, the
/// tool's push on the tissue at the slave) are sent as the waves `u = (b xd + f) / sqrt(2 b)`
/// (master to slave) and `v = (b xd - f) / sqrt(2 b)` (slave to master), for a wave impedance
/// `b` (N s/m). The power `f . xd` is `(|u|^2 - |v|^2) / 2`, so a channel that only delays the
/// waves stores what is in transit and makes nothing: passive for any constant delay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveTransform {
    /// The wave impedance `b` (N s/m).
    pub b: f64,
}

impl WaveTransform {
    /// One step of the first-order low-pass on an arriving wave (`filtered` moves towards
    /// `arrived` by `1 - exp(-2 pi f dt)` of the gap): its gain is at most one at every
    /// frequency, so the channel stays passive.
    pub fn filter(filtered: &mut Vector3<f64>, arrived: &Vector3<f64>, cutoff_hz: f64, dt: f64) {
        let a = 1.0 - (-std::f64::consts::TAU * cutoff_hz * dt).exp();
        *filtered += (arrived - *filtered) * a;
    }

    /// The master's side: from the master's velocity `xd_m` and the wave `v_m` that arrived, the
    /// force `f_m` the operator must push with (`b xd_m - sqrt(2 b) v_m`; the master renders its
    /// opposite on the hand) and the wave `u_m` to send (`sqrt(2 b) xd_m - v_m`).
    pub fn master(&self, xd_m: &Vector3<f64>, v_m: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let s = (2.0 * self.b).sqrt();
        (xd_m * self.b - v_m * s, xd_m * s - v_m)
    }

    /// The slave's side: from the wave `u_s` that arrived and the force `f_s` the tool exerts on
    /// the tissue, the velocity the slave is to move at (`(sqrt(2 b) u_s - f_s) / b`) and the
    /// wave `v_s` to send back (`u_s - sqrt(2 / b) f_s`).
    pub fn slave(&self, u_s: &Vector3<f64>, f_s: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let s = (2.0 * self.b).sqrt();
        ((u_s * s - f_s) / self.b, u_s - f_s * (2.0 / self.b).sqrt())
    }
}

/// The slave's side of the four-channel architecture for a position-servoed slave (Lawrence,
/// "Stability and transparency in bilateral teleoperation", IEEE T-RA 9(5), 1993, channel C3;
/// with the slave's local force feedback of Hashtrudi-Zaad and Salcudean, "Transparency in
/// time-delayed systems and the effect of local force feedback for transparent teleoperation",
/// IEEE T-RA 18(1), 2002): a slave that servos its position takes a force as an offset of its
/// setpoint, through the admittance `b_c d' + k_c d = e`, where the force error `e` is the hand's
/// force as the master's handle sensor reads it, mapped into the fulcrum frame and divided by the
/// force scale, less the force the tool exerts on the tissue. A hand that pushes harder than the
/// tissue pushes back drives the tool deeper until the two agree; in free motion the offset
/// leads the tool by the hand's force over `k_c`. Per axis of the translation, fulcrum frame F.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceAdmittance {
    /// `k_c` (N/m).
    pub stiffness: f64,
    /// `b_c` (N s/m).
    pub damping: f64,
}

impl ForceAdmittance {
    /// One step of `dt` with the error `e` (N) held over it, solved exactly (zero-order hold),
    /// so the offset is stable at any step and never overshoots `e / k_c`. An error that is not
    /// finite leaves the offset where it was.
    pub fn step(&self, offset: &mut Vector3<f64>, e: &Vector3<f64>, dt: f64) {
        if !e.iter().all(|x| x.is_finite()) {
            return;
        }
        let decay = (-self.stiffness * dt / self.damping).exp();
        let target = e / self.stiffness;
        *offset = target + (*offset - target) * decay;
    }
}

/// The time-domain passivity approach at the master's port (Hannaford and Ryu, "Time-domain
/// passivity control of haptic interfaces", IEEE T-RA 18(1), 2002), on the master's actuated
/// joints: everything beyond the master's motors (the link with its delay, the slave, the
/// tissue) is one port, of impedance causality (the joints' velocities in, torques out). The
/// passivity observer of each actuated joint sums the energy that has entered the port from the
/// hand through it, `-tau_i qd_i dt` for the feedback torque `tau_i` the motor applied (the
/// handle's weight compensation is the master's own, not the port's). The sum over the joints is
/// `-servo_cf . measured_cv dt`, the hand port's energy. Whenever a joint's energy would go
/// below zero this cycle, the passivity controller (series, for impedance causality) adds the
/// damping `-alpha qd_i` with `alpha = -W / (dt qd_i^2)`, which dissipates exactly the deficit:
/// the port gives the hand no more energy than the hand gave it. The damping is bounded (an
/// unbounded one chatters on a light joint at low speed), at `damping_max` times the joint's
/// inertia per servo period, so a joint in deficit also renders no torque along its motion,
/// which would give the hand energy, until the deficit is repaid: a deficit then cannot grow by
/// the rendering, and the bounded damping repays it. Each joint is one channel: per-joint
/// observers, as Ryu and Hannaford's multi-degree-of-freedom devices use. What the motors really
/// applied (after their room) is what is observed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassivityController {
    /// Energy that has entered the port through each joint (J; zero for the unactuated ones).
    pub energy: [f64; 6],
    /// The energy the controller's damping was asked to take out of the hand's motion so far
    /// (J; before the motors' room).
    pub dissipated: f64,
    /// The least energy of any joint so far, after the cycle's damping (J; 0 at the start;
    /// negative only by what the motors' room or the damping's bound could not give at once).
    pub min: f64,
}

impl PassivityController {
    /// The feedback torques to apply this cycle: `tau` (per joint; zero on the unactuated ones)
    /// with each joint's damping added, at the joints' velocities `qd`, at most `alpha_max[i]`
    /// (N m s/rad, N s/m). Velocities that are not finite, which no observer can judge, give
    /// no torque at all (the observer then says NaN): it fails closed.
    pub fn control(&mut self, tau: &[f64; 6], qd: &[f64; 6], dt: f64, alpha_max: &[f64; 6]) -> [f64; 6] {
        if !qd.iter().all(|x| x.is_finite()) {
            return [0.0; 6];
        }
        std::array::from_fn(|i| {
            let (t, v) = (tau[i], qd[i]);
            // In deficit, first no torque along the motion (it would give the hand energy).
            let t = if self.energy[i] - t * v * dt < 0.0 && t * v > 0.0 { 0.0 } else { t };
            let w = self.energy[i] - t * v * dt;
            let alpha = if w < 0.0 && v != 0.0 { (-w / (dt * v * v)).min(alpha_max[i]) } else { 0.0 };
            self.dissipated += alpha * v * v * dt;
            t - alpha * v
        })
    }

    /// The passivity observer, on the cycle as it happened: the feedback torques the motors
    /// applied, at the joints' velocities `qd`, over `dt`.
    pub fn observe(&mut self, tau: &[f64; 6], qd: &[f64; 6], dt: f64) {
        let mut least = f64::INFINITY;
        for i in 0..6 {
            self.energy[i] -= tau[i] * qd[i] * dt;
            // NaN stays NaN (`f64::min` would keep the number).
            if !(self.energy[i] >= least) {
                least = self.energy[i];
            }
        }
        if !(least >= self.min) {
            self.min = least;
        }
    }
}

/// `v` shortened to length `max` when longer.
fn bounded(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max { v * (max / n) } else { v }
}

/// The dot product of a wrench and a twist: the power (W).
pub fn power(w: &Wrench6, v: &Twist6) -> f64 {
    (0..6).map(|i| w[i] * v[i]).sum()
}

/// The energy that has entered the teleoperator through its two ports since the start (J): the
/// hand puts `-servo_cf . measured_cv` into the master (the master applies `servo_cf` to the
/// hand), the tissue puts `measured_cf . measured_cv` into the slave. The hand's power is
/// weighted by motion scale over force scale for its force and by one over the force scale for
/// its torque (rotation is mapped one to one), so that an ideal scaled teleoperator (`v_s =
/// alpha v_m`, `f_hand = beta f_tissue`) makes zero; a negative energy means the teleoperator
/// made energy (it is not passive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PortEnergy {
    /// Slave displacement per master displacement.
    pub motion_scale: f64,
    /// Hand force per tool force.
    pub force_scale: f64,
    /// The energy so far (J).
    pub energy: f64,
    /// Its least value so far (J; 0 at the start).
    pub min: f64,
    /// The energy the hand put in so far, weighted (J).
    pub hand: f64,
    /// The energy the tissue put in so far (J).
    pub tissue: f64,
}

impl PortEnergy {
    /// Nothing entered yet.
    pub fn new(motion_scale: f64, force_scale: f64) -> Self {
        Self { motion_scale, force_scale, energy: 0.0, min: 0.0, hand: 0.0, tissue: 0.0 }
    }

    /// The weighted power the hand puts in (W).
    pub fn hand_power(&self, servo_cf: &Wrench6, master_cv: &Twist6) -> f64 {
        let lin: f64 = (0..3).map(|i| servo_cf[i] * master_cv[i]).sum();
        let rot: f64 = (3..6).map(|i| servo_cf[i] * master_cv[i]).sum();
        -(lin * self.motion_scale + rot) / self.force_scale
    }

    /// One interval `dt` (s) of the four signals.
    pub fn add(&mut self, servo_cf: &Wrench6, master_cv: &Twist6, measured_cf: &Wrench6, slave_cv: &Twist6, dt: f64) {
        let hand = self.hand_power(servo_cf, master_cv) * dt;
        let tissue = power(measured_cf, slave_cv) * dt;
        self.hand += hand;
        self.tissue += tissue;
        self.energy += hand + tissue;
        // A signal that went NaN makes the least energy NaN, never a number that hides it
        // (`f64::min` would keep the last number).
        if !(self.energy >= self.min) {
            self.min = self.energy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fulcrum_kinematics::se3::rot_x;

    fn d(architecture: Architecture) -> ForceFeedbackDescription {
        ForceFeedbackDescription { architecture, ..Default::default() }
    }

    #[test]
    fn position_error_pushes_the_tool_back_towards_its_measured_pose() {
        let sp = Se3::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 0.175));
        // Held at the surface 2 mm short of a setpoint inside the tissue.
        let me = Se3::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 0.173));
        let w = d(Architecture::PositionError).slave_wrench(&me, &sp, &[9.0; 6]);
        assert!((w[2] + 300.0 * 2e-3).abs() < 1e-12, "{w:?}");
        assert_eq!(&w[..2], &[0.0, 0.0]);
        // A roll ahead of the setpoint: the torque that holds it there, about the tool's axis.
        let me = Se3::new(fulcrum_kinematics::se3::rot_z(0.1), sp.p);
        let w = d(Architecture::PositionError).slave_wrench(&me, &sp, &[0.0; 6]);
        assert!((w[5] - 0.05 * 0.1).abs() < 1e-12, "{w:?}");
        // Without feedback nothing; position-force passes the sensor on.
        assert_eq!(d(Architecture::None).slave_wrench(&me, &sp, &[1.0; 6]), [0.0; 6]);
        assert_eq!(d(Architecture::PositionForce).slave_wrench(&me, &sp, &[1.0; 6]), [1.0; 6]);
        assert_eq!(d(Architecture::PositionForce).slave_wrench(&me, &sp, &[f64::NAN; 6]), [0.0; 6]);
    }

    #[test]
    fn pp_s_damper_opposes_the_master_s_own_motion_the_roll_s_in_the_ratio_of_the_springs() {
        let ff = ForceFeedbackDescription { pp_damping: 20.0, ..d(Architecture::PositionPosition) };
        let twist = [0.01, 0.0, -0.02, 0.0, 0.0, 0.5];
        let one = Matrix3::identity();
        let w = ff.with_pp_damping([1.0, 0.0, 0.0, 0.0, 0.0, 0.01], &twist, &one, 1.0);
        let b_roll = 20.0 * 0.05 / 300.0;
        let want = [1.0 - 0.2, 0.0, 0.4, 0.0, 0.0, 0.01 - b_roll * 0.5];
        assert!(w.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-12), "{w:?}");
        // Mapped as the teleoperation maps the handle: turned by r_fm, the linear part scaled.
        let r_fm = rot_x(std::f64::consts::FRAC_PI_2);
        let w = ff.with_pp_damping([0.0; 6], &[0.0, 0.01, 0.0, 0.0, 0.5, 0.0], &r_fm, 0.5);
        assert!((w[2] + 20.0 * 0.005).abs() < 1e-12 && (w[5] + b_roll * 0.5).abs() < 1e-12, "{w:?}");
        // No damper or another architecture: the wrench as it was.
        let slave = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3];
        assert_eq!(d(Architecture::PositionPosition).with_pp_damping(slave, &twist, &one, 1.0), slave);
        let pf = ForceFeedbackDescription { pp_damping: 20.0, ..d(Architecture::PositionForce) };
        assert_eq!(pf.with_pp_damping(slave, &twist, &one, 1.0), slave);
        // A twist that is not a number: nothing rendered, not the spring without its damper.
        assert_eq!(ff.with_pp_damping(slave, &[f64::NAN; 6], &one, 1.0), [0.0; 6]);
    }

    /// The condition on `pp_damping`: a master whose spring joins its pose to its own of a round
    /// trip `T` ago (a stiff slave following it), `F = -k (x(t) - x(t - T)) - b x'`, moved
    /// sinusoidally at any frequency, takes energy in over every period when `b >= 0.2173 k T`
    /// (the largest `-sin(theta) / theta`, 0.21723 at `tan(theta) = theta`, 4.493 rad, rounded up) and gives energy
    /// out at some frequency below it. Integrated in time, not from the closed form.
    #[test]
    fn a_damper_of_0_2173_k_t_outweighs_the_delayed_spring_at_every_frequency() {
        let (k, t_rt, amp) = (1000.0, 0.07, 1e-3);
        let energy_made = |c: f64, w: f64| {
            let b = c * k * t_rt;
            let (periods, n) = (4.0, 4000);
            let dt = periods * std::f64::consts::TAU / w / n as f64;
            (0..n)
                .map(|i| {
                    let t = (i as f64 + 0.5) * dt;
                    let (x, x_then, v) = (amp * (w * t).sin(), amp * (w * (t - t_rt)).sin(), amp * w * (w * t).cos());
                    (-k * (x - x_then) - b * v) * v * dt
                })
                .sum::<f64>()
        };
        let freqs: Vec<f64> = (1..=600).map(|i| i as f64 * 0.5).collect(); // rad/s
        let worst = |c: f64| freqs.iter().map(|&w| energy_made(c, w)).fold(f64::MIN, f64::max);
        assert!(worst(PP_DAMPING_PER_ROUND_TRIP) <= 1e-12, "{}", worst(PP_DAMPING_PER_ROUND_TRIP));
        assert!(worst(0.2) > 1e-7, "a smaller damper lets the spring make energy: {}", worst(0.2));
        assert!(worst(0.0) > 1e-5);
    }

    #[test]
    fn position_position_renders_the_slave_against_where_the_master_is_now() {
        use fulcrum_kinematics::se3::{rot_y, rot_z};
        let r_fm = rot_x(std::f64::consts::FRAC_PI_2);
        let sp = Se3::new(rot_z(0.2), Vector3::new(0.01, 0.0, 0.175));
        let then = Se3::new(rot_y(0.1), Vector3::new(0.3, 0.1, 0.2));
        // The handle has not moved since: the setpoint is the slave's own, and pp is position-error.
        let same = moved_setpoint(&sp, &then, &then, &r_fm, 0.5);
        assert!((same.p - sp.p).norm() < 1e-15 && (same.r - sp.r).norm() < 1e-15);
        let me = Se3::new(sp.r, sp.p + Vector3::new(0.0, 0.0, -2e-3));
        let pe = d(Architecture::PositionError).slave_wrench(&me, &sp, &[0.0; 6]);
        assert_eq!(d(Architecture::PositionPosition).slave_wrench(&me, &same, &[9.0; 6]), pe);
        // The hand went 4 mm along the master's y and rolled 0.3 rad about the stylus (its y):
        // at half scale the setpoint is 2 mm along F's z (r_fm turns y to z) ahead, and turned
        // 0.3 rad about F's z.
        let now = Se3::new(then.r * rot_y(0.3), then.p + Vector3::new(0.0, 4e-3, 0.0));
        let moved = moved_setpoint(&sp, &then, &now, &r_fm, 0.5);
        assert!((moved.p - (sp.p + Vector3::new(0.0, 0.0, 2e-3))).norm() < 1e-15, "{:?}", moved.p);
        assert!((moved.r - rot_z(0.5)).norm() < 1e-12);
        // The slave held where it was: the spring pulls the hand back by the 2 mm and 0.3 rad.
        let w = d(Architecture::PositionPosition).slave_wrench(&sp, &moved, &[0.0; 6]);
        assert!((w[2] + 300.0 * 2e-3).abs() < 1e-12 && w[0].abs() < 1e-12, "{w:?}");
        assert!((w[5] + 0.05 * 0.3).abs() < 1e-12, "{w:?}");
    }

    #[test]
    fn the_hand_feels_the_tools_force_turned_scaled_and_bounded() {
        let r_fm = rot_x(std::f64::consts::FRAC_PI_2);
        let stylus = Vector3::y();
        let mut dd = d(Architecture::PositionForce);
        dd.force_scale = 2.0;
        // The tissue pushes the tool back out along -F z: the hand is pushed back along -master y.
        let w = dd.hand_wrench(&[0.0, 0.0, -0.5, 0.0, 0.0, 0.0], &r_fm, &stylus);
        assert!((w[1] + 1.0).abs() < 1e-12 && w[0].abs() < 1e-12 && w[2].abs() < 1e-12, "{w:?}");
        // Saturation keeps the direction.
        let w = dd.hand_wrench(&[3.0, 0.0, -4.0, 0.0, 0.0, 0.0], &r_fm, &stylus);
        let f = Vector3::new(w[0], w[1], w[2]);
        assert!((f.norm() - dd.force_max).abs() < 1e-12);
        let expected = r_fm.transpose() * Vector3::new(3.0, 0.0, -4.0);
        assert!((f.normalize() - expected.normalize()).norm() < 1e-12);
        // Only the torque about the stylus is rendered, bounded: F z is the stylus's master y.
        let w = dd.hand_wrench(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.01], &r_fm, &stylus);
        assert!((w[4] - 0.02).abs() < 1e-12 && w[3] == 0.0 && w[5].abs() < 1e-15, "{w:?}");
        let w = dd.hand_wrench(&[0.0, 0.0, 0.0, 0.01, 0.0, 0.0], &r_fm, &stylus);
        assert_eq!(&w[3..], &[0.0, 0.0, 0.0], "a torque across the stylus is not rendered");
        let w = dd.hand_wrench(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], &r_fm, &stylus);
        assert!((w[4] - dd.torque_max).abs() < 1e-12);
    }

    #[test]
    fn port_energy_is_zero_for_an_ideal_scaled_teleoperator_and_counts_what_is_made() {
        let (alpha, beta) = (0.5, 2.0);
        let mut e = PortEnergy::new(alpha, beta);
        let r = rot_x(0.3);
        for k in 0..1000 {
            let t = k as f64 * 1e-3;
            let v_m = Vector3::new(0.01 * t.cos(), 0.02, -0.01 * t.sin());
            let f_e = Vector3::new(0.3, -0.2 * t, 0.5);
            let w_m = Vector3::new(0.0, 0.4, 0.1);
            let m_e = Vector3::new(0.01, 0.0, -0.02 * t);
            // The slave moves alpha times the master's motion, the hand feels beta times the force.
            let v_s = r * v_m * alpha;
            let f_h = r.transpose() * f_e * beta;
            let w_s = r * w_m;
            let m_h = r.transpose() * m_e * beta;
            e.add(
                &[f_h.x, f_h.y, f_h.z, m_h.x, m_h.y, m_h.z],
                &[v_m.x, v_m.y, v_m.z, w_m.x, w_m.y, w_m.z],
                &[f_e.x, f_e.y, f_e.z, m_e.x, m_e.y, m_e.z],
                &[v_s.x, v_s.y, v_s.z, w_s.x, w_s.y, w_s.z],
                1e-3,
            );
        }
        assert!(e.energy.abs() < 1e-12 && e.min > -1e-12, "{e:?}");
        // A hand that the master pushes along its motion: 1 N along 0.1 m/s for 1 s takes 0.1 J
        // out of the master, weighted by alpha/beta.
        let mut e = PortEnergy::new(alpha, beta);
        for _ in 0..1000 {
            e.add(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.1, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 6], &[0.0; 6], 1e-3);
        }
        assert!((e.min + 0.1 * alpha / beta).abs() < 1e-12, "{e:?}");
        // A tissue pushing the tool along its motion puts energy in: 2 N along 0.05 m/s, 1 s.
        let mut e = PortEnergy::new(alpha, beta);
        for _ in 0..1000 {
            e.add(&[0.0; 6], &[0.0; 6], &[0.0, 2.0, 0.0, 0.0, 0.0, 0.0], &[0.0, 0.05, 0.0, 0.0, 0.0, 0.0], 1e-3);
        }
        assert!((e.energy - 0.1).abs() < 1e-12 && e.min == 0.0);
        // A signal that goes NaN is not passive: the least energy says NaN from then on.
        e.add(&[0.0; 6], &[f64::NAN; 6], &[0.0; 6], &[0.0; 6], 1e-3);
        e.add(&[0.0; 6], &[0.0; 6], &[0.0; 6], &[0.0; 6], 1e-3);
        assert!(e.min.is_nan(), "{e:?}");
    }

    /// A hand moving two joints at `qd(t) = a sin t` against a rendered spring of stiffness `k`
    /// (the second joint's a tenth) on the position `delay` s old (the delay's classic active
    /// environment: it returns `k pi a^2 sin(delay)` per period more than it took), for `periods`,
    /// with or without the passivity controller: the least joint energy after each cycle, and the
    /// controller.
    fn delayed_spring(delay: f64, controlled: bool, periods: f64) -> (Vec<f64>, PassivityController) {
        let (k, a, dt) = (50.0, 0.02, 1e-3);
        let mut pc = PassivityController::default();
        let n = (periods * std::f64::consts::TAU / dt) as usize;
        let mut energy = Vec::with_capacity(n);
        for i in 0..n {
            let t = i as f64 * dt;
            let v = a * t.sin();
            // From rest at the spring's free length: the network starts with no energy stored.
            let x_old = a * (1.0 - (t - delay).cos());
            let tau = [-k * x_old, -0.1 * k * x_old, 0.0, 0.0, 0.0, 0.0];
            let qd = [v, v, 0.0, 0.0, 0.0, 0.0];
            let tau = if controlled { pc.control(&tau, &qd, dt, &[f64::INFINITY; 6]) } else { tau };
            pc.observe(&tau, &qd, dt);
            energy.push(pc.energy[0].min(pc.energy[1]));
        }
        (energy, pc)
    }

    #[test]
    fn the_passivity_controller_keeps_the_energy_of_an_active_delayed_spring_from_going_negative() {
        // Uncontrolled, a spring rendered 0.1 s late gives energy back: -k pi a^2 sin(0.1) per
        // period.
        let (e, pc) = delayed_spring(0.1, false, 5.0);
        let expected = -50.0 * std::f64::consts::PI * 0.02f64.powi(2) * 0.1f64.sin() * 5.0;
        assert!((pc.energy[0] - expected).abs() < 0.02 * expected.abs(), "{} against {expected}", pc.energy[0]);
        assert!(e.iter().cloned().fold(0.0, f64::min) < 0.5 * expected);
        assert_eq!(pc.dissipated, 0.0);
        // Controlled, no joint's energy goes below zero in any cycle.
        let (e, pc) = delayed_spring(0.1, true, 5.0);
        assert!(e.iter().all(|&w| w >= -1e-15), "{:?}", e.iter().cloned().fold(0.0, f64::min));
        assert!(pc.min >= -1e-15, "{pc:?}");
        // So too with the damping bounded low: what it cannot repay at once, withholding the
        // torque along the motion keeps from growing.
        let mut pc = PassivityController::default();
        let dt = 1e-3;
        for i in 0..(5.0 * std::f64::consts::TAU / dt) as usize {
            let t = i as f64 * dt;
            let (v, x_old) = (0.02 * t.sin(), 0.02 * (1.0 - (t - 0.1).cos()));
            let tau =
                pc.control(&[-50.0 * x_old, 0.0, 0.0, 0.0, 0.0, 0.0], &[v, 0.0, 0.0, 0.0, 0.0, 0.0], dt, &[0.5; 6]);
            pc.observe(&tau, &[v, 0.0, 0.0, 0.0, 0.0, 0.0], dt);
        }
        assert!(pc.min >= -1e-15, "{pc:?}");
        // A spring rendered now is passive: the controller does not act, but for the sampling's
        // own error (a millionth of the energy it stores).
        let (e, pc) = delayed_spring(0.0, true, 5.0);
        assert!(e.iter().all(|&w| w >= -1e-15));
        assert!(pc.dissipated < 1e-6 * 0.5 * 50.0 * (2.0f64 * 0.02).powi(2), "{pc:?}");
    }

    #[test]
    fn the_passivity_controller_respects_its_bound_and_fails_closed_on_nan() {
        let mut pc = PassivityController { energy: [-1.0; 6], ..Default::default() };
        let qd = [0.1, 0.0, -2.0, 0.0, 0.0, 0.0];
        // A deficit of a joule: the torque along the motion goes, the damping is at its bound
        // (20 N s/m at 0.1 m/s: 2 N; 0.005 at -2 rad/s: 0.01), against the motion. A joint that
        // does not move is not damped (no power can flow).
        let tau = pc.control(&[0.5, 0.3, -0.2, 0.0, 0.0, 0.0], &qd, 1e-3, &[20.0, 1.0, 0.005, 1.0, 1.0, 1.0]);
        assert!((tau[0] + 2.0).abs() < 1e-12, "{tau:?}");
        assert_eq!(tau[1], 0.3);
        assert!((tau[2] - 0.01).abs() < 1e-12, "{tau:?}");
        // Without a deficit nothing changes.
        let mut fresh = PassivityController::default();
        let tau = fresh.control(&[0.5, 0.3, -0.2, 0.0, 0.0, 0.0], &[-0.1, 0.0, 2.0, 0.0, 0.0, 0.0], 1e-3, &[1.0; 6]);
        assert_eq!(tau, [0.5, 0.3, -0.2, 0.0, 0.0, 0.0]);
        // A velocity no observer can judge renders nothing.
        let tau = pc.control(&[1.0; 6], &[f64::NAN; 6], 1e-3, &[1.0; 6]);
        assert_eq!(tau, [0.0; 6]);
        pc.observe(&tau, &[f64::NAN; 6], 1e-3);
        pc.observe(&tau, &[0.0; 6], 1e-3);
        assert!(pc.min.is_nan(), "{pc:?}");
    }

    #[test]
    fn the_wave_channel_is_passive_for_any_constant_delay_and_its_transform_keeps_power() {
        let w = WaveTransform { b: 20.0 };
        // Each side's transform keeps the power: f . xd = (|u|^2 - |v|^2) / 2.
        let (xd, v) = (Vector3::new(0.01, -0.02, 0.005), Vector3::new(0.03, 0.1, -0.2));
        let (f, u) = w.master(&xd, &v);
        assert!((f.dot(&xd) - 0.5 * (u.norm_squared() - v.norm_squared())).abs() < 1e-12);
        let (xd_s, v_s) = w.slave(&u, &Vector3::new(0.4, -0.1, 0.2));
        let f_s = Vector3::new(0.4, -0.1, 0.2);
        assert!((f_s.dot(&xd_s) - 0.5 * (u.norm_squared() - v_s.norm_squared())).abs() < 1e-12);
        // Through a channel that delays each wave by `n` cycles, any master motion against any
        // tissue force: the energy that entered at the master less what left at the slave never
        // falls below zero (it is what is in transit).
        for n in [1usize, 35, 350] {
            let dt = 1e-3;
            let mut to_slave = std::collections::VecDeque::from(vec![Vector3::zeros(); n]);
            let mut to_master = std::collections::VecDeque::from(vec![Vector3::zeros(); n]);
            let (mut energy, mut least) = (0.0f64, 0.0f64);
            for i in 0..5000 {
                let t = i as f64 * dt;
                let xd_m = Vector3::new(0.02 * (3.0 * t).sin(), 0.01 * (7.0 * t).cos(), 0.015 * (1.3 * t).sin());
                let f_s = Vector3::new((2.0 * t).sin().max(0.0), 0.3 * (5.0 * t).cos(), 0.0) * 0.8;
                let v_m = to_master.pop_front().unwrap();
                let (f_m, u_m) = w.master(&xd_m, &v_m);
                to_slave.push_back(u_m);
                let u_s = to_slave.pop_front().unwrap();
                let (xd_s, v_s) = w.slave(&u_s, &f_s);
                to_master.push_back(v_s);
                energy += (f_m.dot(&xd_m) - f_s.dot(&xd_s)) * dt;
                least = least.min(energy);
            }
            assert!(least > -1e-12, "delay {n}: {least}");
        }
    }

    /// One degree of freedom along `z` at zero delay, the blocks as the workstation joins them: a
    /// massless master held by a hand that moves it as `x_m = A sin(w t)` (so the hand pushes with
    /// minus the master's force on it, which the handle's sensor reads), an ideal
    /// position-servoed slave at `a x_m` plus the four-channel offset, a spring `k_e` beyond it
    /// whose force the tool's sensor reads; the master renders last cycle's feedback. Returns the
    /// hand's force amplitude over `a b k_e A` (1: the hand feels the environment, scaled) and
    /// the largest offset (m).
    fn one_axis(architecture: Architecture, hz: f64) -> (f64, f64) {
        let ff = ForceFeedbackDescription { architecture, force_scale: 2.0, force_max: 1e9, ..Default::default() };
        let (alpha, k_e, amp, dt) = (0.5, 800.0, 1e-3, 1e-3);
        let adm = ForceAdmittance { stiffness: ff.four_channel_stiffness, damping: ff.four_channel_damping };
        let at = |z: f64| Se3::new(Matrix3::identity(), Vector3::new(0.0, 0.0, z));
        let (mut x_s, mut x_sp, mut x_m_then, mut cf) = (0.0, 0.0, 0.0, [0.0; 6]);
        let mut offset = Vector3::zeros();
        let (n, settle) = ((3.0 / (hz * dt)) as usize, (1.0 / (hz * dt)) as usize);
        let (mut re, mut im, mut largest) = (0.0, 0.0, 0.0_f64);
        for k in 0..n {
            let phase = std::f64::consts::TAU * hz * k as f64 * dt;
            let x_m = amp * phase.sin();
            // The master: last cycle's feedback, the setpoint moved by the hand since.
            let moved = moved_setpoint(&at(x_sp), &at(x_m_then), &at(x_m), &Matrix3::identity(), alpha);
            let w = ff.slave_wrench(&at(x_s), &moved, &cf);
            let servo_cf = ff.hand_wrench(&w, &Matrix3::identity(), &Vector3::y());
            let hand = -servo_cf[2];
            // The slave: the hand's force as the command carries it, the sensor's last reading.
            if architecture == Architecture::FourChannel {
                let e = Vector3::new(0.0, 0.0, hand / ff.force_scale + cf[2]);
                adm.step(&mut offset, &e, dt);
            }
            x_sp = alpha * x_m + offset.z;
            x_s = x_sp;
            cf = [0.0, 0.0, -k_e * x_s, 0.0, 0.0, 0.0];
            x_m_then = x_m;
            largest = largest.max(offset.z.abs());
            if k >= settle {
                re += hand * phase.sin();
                im += hand * phase.cos();
            }
        }
        let m = (n - settle) as f64;
        let hand_amp = 2.0 * (re * re + im * im).sqrt() / m;
        (hand_amp / (alpha * ff.force_scale * k_e * amp), largest)
    }

    #[test]
    fn four_channels_are_transparent_at_zero_delay_with_ideal_devices() {
        // Lawrence 1993: with every channel the hand feels the environment's impedance.
        for hz in [0.1, 0.5, 1.0, 2.0, 5.0] {
            let (ratio, offset) = one_axis(Architecture::FourChannel, hz);
            assert!((ratio - 1.0).abs() < 0.01, "{hz} Hz: {ratio}");
            // The hand's force is the tissue's, scaled: the offset stays tiny.
            assert!(offset < 1e-5, "{hz} Hz: offset {offset}");
            // Position-force is too; position-position, with no tracking error, feels nothing.
            assert!((one_axis(Architecture::PositionForce, hz).0 - 1.0).abs() < 0.01);
            assert!(one_axis(Architecture::PositionPosition, hz).0 < 0.05);
        }
    }

    #[test]
    fn the_force_admittance_settles_exactly_at_the_error_over_its_stiffness() {
        let adm = ForceAdmittance { stiffness: 500.0, damping: 25.0 };
        let mut d = Vector3::zeros();
        let e = Vector3::new(1.0, -0.5, 0.0);
        // One time constant (50 ms): 1 - 1/e of the way, whatever the step.
        for _ in 0..50 {
            adm.step(&mut d, &e, 1e-3);
        }
        let expect = (e / 500.0) * (1.0 - (-1.0_f64).exp());
        assert!((d - expect).norm() < 1e-12, "{d:?}");
        let mut big = Vector3::zeros();
        adm.step(&mut big, &e, 1.0);
        assert!((big - e / 500.0).norm() < 1e-9 && big.x <= 1.0 / 500.0);
        // A NaN error leaves it where it was.
        adm.step(&mut d, &Vector3::new(f64::NAN, 0.0, 0.0), 1e-3);
        assert!((d - expect).norm() < 1e-12);
    }

    #[test]
    fn the_section_refuses_bad_values_by_key() {
        let mut dd = ForceFeedbackDescription { force_scale: 0.0, ..Default::default() };
        assert_eq!(dd.validate().unwrap_err().key, "force_scale");
        dd.force_scale = 1.0;
        dd.position_gain = f64::NAN;
        let e = dd.validate().unwrap_err();
        assert_eq!(e.key, "position_gain");
        assert!(e.to_string().contains("control.force_feedback.position_gain"));
        dd.position_gain = 0.0;
        assert!(dd.validate().is_ok());
        // A damper on a roll spring without a translation spring has no ratio to take.
        let roll_only = ForceFeedbackDescription { pp_damping: 35.0, roll_gain: 0.05, ..dd };
        let e = roll_only.validate().unwrap_err();
        assert_eq!((e.key, e.value), ("pp_damping", 35.0));
        assert!(e.to_string().contains("position_gain") && e.to_string().contains("roll_gain"), "{e}");
        assert!(ForceFeedbackDescription { roll_gain: 0.0, ..roll_only }.validate().is_ok());
        assert!(ForceFeedbackDescription { position_gain: 300.0, ..roll_only }.validate().is_ok());
        // The supervisory mode's goal period and bounds must be positive: a zero speed would
        // never reach a goal.
        for key in ["supervisory_period", "supervisory_speed", "supervisory_turn_rate"] {
            let mut bad = dd;
            match key {
                "supervisory_period" => bad.supervisory_period = 0.0,
                "supervisory_speed" => bad.supervisory_speed = -0.05,
                _ => bad.supervisory_turn_rate = f64::INFINITY,
            }
            let e = bad.validate().unwrap_err();
            assert_eq!(e.key, key);
            assert!(e.to_string().contains(&format!("control.force_feedback.{key}")), "{e}");
        }
        // What makes the goals: periodic by default, marked by name, anything else refused
        // naming the key and the choices.
        let base = "architecture = \"supervisory\"\nforce_scale = 1.0\nposition_gain = 300.0\nroll_gain = 0.05\nforce_max = 3.0\ntorque_max = 0.03\n";
        let parse =
            |t: &str| toml::from_str::<ForceFeedbackDescription>(&format!("{base}{t}")).map(|d| d.supervisory_goals);
        assert_eq!(parse("").unwrap(), GoalSource::Periodic);
        assert_eq!(parse("supervisory_goals = \"marked\"").unwrap(), GoalSource::Marked);
        let e = parse("supervisory_goals = \"sometimes\"").unwrap_err().to_string();
        assert!(e.contains("supervisory_goals") && e.contains("sometimes") && e.contains("marked"), "{e}");
        assert!(Architecture::PositionForce.renders() && !Architecture::Supervisory.renders());
        for (name, a) in Architecture::ALL {
            assert_eq!(Architecture::from_name(name), Some(a));
            assert_eq!(a.name(), name);
        }
    }
}
