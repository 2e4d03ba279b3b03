//! The `[control]` section of the robot description: the servo rate, every joint servo's gains
//! and limits, homing, the teleoperation mapping and the sensor calibration. Validated strictly:
//! unknown or missing keys and bad values are refused naming the dotted key and the value.

use fulcrum_kinematics::se3::{rot_x, rot_y, rot_z};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::pid::PidGains;

/// The `[control]` section.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControlDescription {
    /// Rate of the servo and teleoperation cycle (Hz); the plant's rate must be a whole multiple.
    pub servo_rate_hz: f64,
    /// Time the homing takes (s): the joints are referenced while the servo holds them.
    pub homing_duration: f64,
    /// Wrist yaw `theta2` of the home pose (deg): held flexed, away from the wrist's singularity
    /// at zero yaw, where the wrist roll and the arm roll turn about one axis and a small tilt of
    /// the handle would ask for a quarter turn of both.
    pub home_wrist_yaw_deg: f64,
    /// The joint servos.
    pub servo: ServoDescription,
    /// The teleoperation mapping.
    pub teleop: TeleopDescription,
    /// The bench calibration of the analog sensors, from which their compensation is fitted.
    pub calibration: CalibrationDescription,
    /// The local force limiter (Sec. VI-B).
    pub force_limit: ForceLimitDescription,
    /// Force feedback to the master (Fig. 11, Sec. VI-A); none when the section is absent.
    #[serde(default)]
    pub force_feedback: crate::force_feedback::ForceFeedbackDescription,
}

/// The local force limiter's bounds and gain.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForceLimitDescription {
    /// Largest force on the tissue (N).
    pub tissue_bound: f64,
    /// Largest force on a needle driven into tissue (N): above the capsule's puncture force, which
    /// the tissue bound is below (Okamura, Simone and O'Leary 2004: 2.3 N in bovine liver), so that
    /// a needle can be driven at all. Default 4 N.
    #[serde(default = "default_needle_bound")]
    pub needle_bound: f64,
    /// Largest grip force of the jaws (N).
    pub grasp_bound: f64,
    /// Depth rate per newton of force error while regulating (m/(N s)).
    pub gain: f64,
    /// Fraction of the bound at which regulation starts.
    pub engage_fraction: f64,
}

fn default_needle_bound() -> f64 {
    4.0
}

impl ForceLimitDescription {
    /// The limiter for a tissue bound `bound` (N).
    pub fn limiter(&self, bound: f64) -> crate::force_limit::ForceLimit {
        crate::force_limit::ForceLimit { bound, gain: self.gain, engage_fraction: self.engage_fraction }
    }
}

/// Gains of every joint servo: the linear joints share theirs.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ServoDescription {
    /// `l0 l1 l2`: error in m, output in V.
    pub linear: PidGains,
    /// `theta0`: error in rad, output in V.
    pub theta0: PidGains,
    /// `theta1`, the hydraulic roll: error in rad, output the differential pressure in Pa.
    pub theta1: PidGains,
    /// `theta2`, the tendon yaw: error in rad, output in V.
    pub theta2: PidGains,
    /// The gripper: error in m of jaw travel, output the differential pressure in Pa.
    pub gripper: PidGains,
}

/// The teleoperation mapping's parameters.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TeleopDescription {
    /// Slave displacement per master displacement.
    pub position_scale: f64,
    /// Largest orientation mismatch at which teleoperation engages (deg).
    pub engage_tolerance_deg: f64,
    /// The rotation from the master's base to the fulcrum frame (the camera alignment), as X-Y-Z
    /// Euler angles (deg).
    pub master_to_fulcrum_deg: [f64; 3],
}

/// How the analog sensors are calibrated on the bench.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationDescription {
    /// Positions of the sweep across each joint's range.
    pub points: usize,
    /// Readings averaged at each position.
    pub averages: usize,
}

/// Why the `[control]` section was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ControlDescriptionError {
    /// There is no `[control]` section.
    #[error("the robot description has no [control] section (servo gains and the teleoperation mapping)")]
    Missing,
    /// The section does not parse (unknown or missing key, wrong type).
    #[error("[control]: {0}")]
    Parse(String),
    /// A value is out of range.
    #[error("`{key}` = {value}: {reason}")]
    Value {
        /// Dotted key.
        key: String,
        /// The value as given.
        value: String,
        /// What is wrong.
        reason: String,
    },
}

impl ControlDescription {
    /// Parses and validates the raw `[control]` table of a robot description.
    pub fn from_table(table: Option<&toml::Table>) -> Result<Self, ControlDescriptionError> {
        let table = table.ok_or(ControlDescriptionError::Missing)?;
        let d: ControlDescription =
            fulcrum_kinematics::description::parse_section(table).map_err(ControlDescriptionError::Parse)?;
        d.validate()?;
        Ok(d)
    }

    fn validate(&self) -> Result<(), ControlDescriptionError> {
        let bad = |key: &str, value: String, reason: &str| ControlDescriptionError::Value {
            key: key.into(),
            value,
            reason: reason.into(),
        };
        if !(self.servo_rate_hz.is_finite() && self.servo_rate_hz > 0.0) {
            return Err(bad("control.servo_rate_hz", self.servo_rate_hz.to_string(), "must be finite and positive"));
        }
        if !(self.homing_duration.is_finite() && self.homing_duration >= 0.0) {
            return Err(bad(
                "control.homing_duration",
                self.homing_duration.to_string(),
                "must be finite and not negative",
            ));
        }
        if !self.home_wrist_yaw_deg.is_finite() {
            return Err(bad("control.home_wrist_yaw_deg", self.home_wrist_yaw_deg.to_string(), "must be finite"));
        }
        let s = &self.servo;
        for (name, g) in [
            ("linear", &s.linear),
            ("theta0", &s.theta0),
            ("theta1", &s.theta1),
            ("theta2", &s.theta2),
            ("gripper", &s.gripper),
        ] {
            g.validate().map_err(|e| bad(&format!("control.servo.{name}.{}", e.key), e.value.to_string(), e.reason))?;
        }
        let t = &self.teleop;
        if !(t.position_scale.is_finite() && t.position_scale > 0.0) {
            return Err(bad(
                "control.teleop.position_scale",
                t.position_scale.to_string(),
                "must be finite and positive",
            ));
        }
        if !(t.engage_tolerance_deg.is_finite() && t.engage_tolerance_deg > 0.0 && t.engage_tolerance_deg <= 180.0) {
            return Err(bad(
                "control.teleop.engage_tolerance_deg",
                t.engage_tolerance_deg.to_string(),
                "must be in (0, 180]",
            ));
        }
        for (i, a) in t.master_to_fulcrum_deg.iter().enumerate() {
            if !a.is_finite() {
                return Err(bad(
                    &format!("control.teleop.master_to_fulcrum_deg[{i}]"),
                    a.to_string(),
                    "must be finite",
                ));
            }
        }
        let f = &self.force_limit;
        for (key, v) in [
            ("control.force_limit.tissue_bound", f.tissue_bound),
            ("control.force_limit.needle_bound", f.needle_bound),
            ("control.force_limit.grasp_bound", f.grasp_bound),
            ("control.force_limit.gain", f.gain),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, v.to_string(), "must be finite and positive"));
            }
        }
        if !(f.engage_fraction > 0.0 && f.engage_fraction <= 1.0) {
            return Err(bad("control.force_limit.engage_fraction", f.engage_fraction.to_string(), "must be in (0, 1]"));
        }
        self.force_feedback
            .validate()
            .map_err(|e| bad(&format!("control.force_feedback.{}", e.key), e.value.to_string(), e.reason))?;
        let c = &self.calibration;
        if c.points < 7 {
            return Err(bad(
                "control.calibration.points",
                c.points.to_string(),
                "at least 7: the compensation polynomial has 6 coefficients",
            ));
        }
        if c.averages == 0 {
            return Err(bad("control.calibration.averages", c.averages.to_string(), "at least 1"));
        }
        Ok(())
    }

    /// The servo period (s).
    pub fn servo_period(&self) -> f64 {
        1.0 / self.servo_rate_hz
    }

    /// `r_fm`, the master-to-fulcrum rotation.
    pub fn r_fm(&self) -> Matrix3<f64> {
        let [a, b, c] = self.teleop.master_to_fulcrum_deg.map(f64::to_radians);
        rot_x(a) * rot_y(b) * rot_z(c)
    }

    /// The gains in servo order `l0 l1 l2 theta0 theta1 theta2 gripper`.
    pub fn gains(&self) -> [PidGains; 7] {
        let s = &self.servo;
        [s.linear, s.linear, s.linear, s.theta0, s.theta1, s.theta2, s.gripper]
    }
}
