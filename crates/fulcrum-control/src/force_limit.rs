//! The local force limiter of Sec. VI-B: a controller at the slave that keeps the force on tissue
//! under a bound, whatever the master commands. Position control until contact; at the bound,
//! force regulation (the tip's depth limit moves with the integral of the force error); back to
//! position control when the command leaves the tissue.
//!
//! Depth is measured along the tissue's inward normal. Inputs: the commanded tip, the measured
//! tip, the measured normal force, the surface normal (out of the tissue). State:
//! [`ForceLimitState`]. Output: the limited tip command (the commanded tip moved back along the
//! normal).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The limiter's parameters.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForceLimit {
    /// Largest force on the tissue (N).
    pub bound: f64,
    /// Depth rate per newton of force error while regulating (m/(N s)).
    pub gain: f64,
    /// Fraction of the bound at which regulation starts.
    pub engage_fraction: f64,
}

/// The limiter's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceLimitState {
    /// The depth limit while regulating (m along the inward normal), `None` under position control.
    pub depth_limit: Option<f64>,
}

impl ForceLimit {
    /// One cycle: the tip command to pass on.
    #[inline]
    pub fn step(
        &self,
        s: &mut ForceLimitState,
        tip_command: &Vector3<f64>,
        tip_measured: &Vector3<f64>,
        force: f64,
        normal_out: &Vector3<f64>,
        dt: f64,
    ) -> Vector3<f64> {
        let inward = -normal_out;
        let z_cmd = tip_command.dot(&inward);
        let z_meas = tip_measured.dot(&inward);
        match s.depth_limit {
            None if force >= self.engage_fraction * self.bound => s.depth_limit = Some(z_meas),
            Some(z) => {
                let z = z + self.gain * (self.bound - force) * dt;
                // The command has left the tissue's pull: back to position control.
                s.depth_limit = if z_cmd < z && force < self.engage_fraction * self.bound { None } else { Some(z) };
            }
            None => {}
        }
        match s.depth_limit {
            Some(z) if z_cmd > z => tip_command - inward * (z_cmd - z),
            _ => *tip_command,
        }
    }
}
