//! The slave's joint servos as one block (Fig. 12): a PID per joint (Sec. IV-B), the linear
//! joints with a dead-band, every integral and output saturated.
//!
//! Inputs: setpoints and compensated measurements in the order of [`SERVO_JOINTS`]. State:
//! [`ServoBankState`]. Output: the actuator commands, volts for the electric axes (`l0 l1 l2
//! theta0 theta2`) and differential pressure for the hydraulic ones (`theta1`, gripper).

use crate::pid::{PidGains, PidState};

/// The servoed joints, in order.
pub const SERVO_JOINTS: [&str; 7] = ["l0", "l1", "l2", "theta0", "theta1", "theta2", "gripper"];

/// The gains of every joint servo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoBank {
    /// Gains in the order of [`SERVO_JOINTS`].
    pub gains: [PidGains; 7],
}

/// The state of every joint servo.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoBankState {
    /// One PID state per joint.
    pub pid: [PidState; 7],
}

impl ServoBank {
    /// One servo cycle of every joint.
    #[inline]
    pub fn step(&self, s: &mut ServoBankState, setpoint: &[f64; 7], measured: &[f64; 7], dt: f64) -> [f64; 7] {
        std::array::from_fn(|k| self.gains[k].step(&mut s.pid[k], setpoint[k], measured[k], dt))
    }

    /// Clears integrals and derivative filters: after power comes back, a servo starts afresh.
    pub fn reset(s: &mut ServoBankState) {
        *s = ServoBankState::default();
    }
}
