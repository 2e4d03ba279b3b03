//! The robot description: every dimension and limit of the master and the slave, read from a
//! TOML file (`robots/*.toml`), SI units. Loading rejects unknown keys, missing keys, non-finite
//! or out-of-range values and a `g_mf` that is not a rigid transform, naming the key and value.

use serde::{Deserialize, Serialize};

use crate::se3::{RigidError, Se3};

/// A closed interval `[min, max]` as written in the file.
pub type Range = [f64; 2];

/// The whole robot description file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// Identification of the robot.
    pub robot: RobotInfo,
    /// The master manipulator (Sec. III-C, eqs. (40)-(42)).
    pub master: MasterDescription,
    /// The slave manipulator (Sec. III-A and III-B).
    pub slave: SlaveDescription,
    /// The physical plant (actuators, sensors, ...), parsed and validated strictly by
    /// `fulcrum-plant`; carried here unparsed so that this crate stays below it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<toml::Table>,
    /// The controllers (servo gains and limits, rates, teleoperation mapping), parsed and
    /// validated strictly by `fulcrum-control`; carried unparsed for the same reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control: Option<toml::Table>,
    /// The safety system (heartbeat timeout, the monitor's own limits and sensors), parsed and
    /// validated strictly by `fulcrum-safety`; carried unparsed for the same reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<toml::Table>,
    /// The link between the master side and the slave side (supervision timeouts, staleness),
    /// parsed and validated strictly by `fulcrum-link`; carried unparsed for the same reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<toml::Table>,
}

/// Identification of the robot.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotInfo {
    /// Short name, e.g. `berkeley-ucsf-1999`.
    pub name: String,
    /// One line saying what it is.
    pub description: String,
    /// Which version of the millirobot it is (1: Tables I-II of the paper; 2: Table III).
    pub version: u32,
}

/// The six-DOF master of eq. (40).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MasterDescription {
    /// Height of the stylus gimbal above the base gimbal (m): the `h` of eqs. (40)-(41).
    pub h: f64,
    /// Offset of the handle from the stylus gimbal (m): the `w` of eq. (41).
    pub w: f64,
    /// Limits of joints `theta_m0 .. theta_m5` (rad, rad, m, rad, rad, rad).
    pub joint_limits: [Range; 6],
    /// Which joints carry a motor (force feedback).
    pub actuated: [bool; 6],
}

/// Limits of the six actuated slave joints.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlaveJointLimits {
    /// Length of the linear joint of the five-DOF arm (m): the actuator stroke.
    pub l0: Range,
    /// Length of the first six-DOF arm (m).
    pub l1: Range,
    /// Length of the second six-DOF arm (m).
    pub l2: Range,
    /// Rotation of the tool arm (rad).
    pub theta0: Range,
    /// Roll of the millirobot wrist, about the grasper axis (rad). `theta1 = theta_s6`.
    pub theta1: Range,
    /// Yaw (flexion) of the millirobot wrist (rad). `theta2 = theta_s5`.
    pub theta2: Range,
}

/// Limits of the passive joints of the slave.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlavePassiveLimits {
    /// Insertion `d = theta_s4` of the wrist past the fulcrum (m).
    pub insertion: Range,
    /// Largest travel of each universal joint of the five-DOF arm (`theta_p1, theta_p2,
    /// theta_p4, theta_p5`) from its angle at the home pose, where it is mounted centred (rad).
    pub u_joint_max: f64,
    /// Largest swing of each six-DOF arm's ball joint at S1, S2 from its direction at the home
    /// pose (rad).
    pub ball_joint_max: f64,
}

/// The slave: gross positioning stage (parallel) and millirobot wrist (serial).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct SlaveDescription {
    /// `g_mf`: maps F (fulcrum) coordinates into M (motor) coordinates, eq. (16). Row-major.
    pub g_mf: [[f64; 4]; 4],
    /// W coordinates of the spherical wrist S1 on the tool base (m).
    pub s1_w: [f64; 3],
    /// W coordinates of the spherical wrist S2 on the tool base (m).
    pub s2_w: [f64; 3],
    /// M coordinates of the gimbal centre of the first six-DOF arm's motor (m).
    pub p_o1_m: [f64; 3],
    /// M coordinates of the gimbal centre of the second six-DOF arm's motor (m).
    pub p_o2_m: [f64; 3],
    /// Length of the tool arm from P to the wrist joint (m), eq. (15).
    pub L: f64,
    /// W y-coordinate of P, where the tool axis meets the plane of the wrists (m), eq. (14).
    pub p_wy: f64,
    /// Wrist joint to gripper tip (m); Table I asks at most 100 mm.
    pub wrist_to_gripper: f64,
    /// Outer diameter of the instrument (m); Table I asks 10-15 mm.
    pub instrument_diameter: f64,
    /// Limits of the actuated joints.
    pub joint_limits: SlaveJointLimits,
    /// Limits of the passive joints.
    pub passive_limits: SlavePassiveLimits,
}

/// Why a robot description was refused.
#[derive(Debug, thiserror::Error)]
pub enum DescriptionError {
    /// The file could not be read.
    #[error("cannot read robot description {path}: {source}")]
    Io {
        /// The path as given.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong type.
    #[error("robot description {origin}: {message}")]
    Parse {
        /// File name or `<built-in>`.
        origin: String,
        /// The parser's message, which names the key and its line.
        message: String,
    },
    /// A value is not acceptable.
    #[error("robot description {origin}: `{key}` = {value}: {reason}")]
    Value {
        /// File name or `<built-in>`.
        origin: String,
        /// Dotted key, e.g. `slave.joint_limits.l0`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// Reads a section that a description carries raw (`[plant]`, `[control]`, `[safety]`) into the
/// type of the crate that owns it: unknown and missing keys are refused, and the message names the
/// key path inside the section.
pub fn parse_section<T: serde::de::DeserializeOwned>(table: &toml::Table) -> Result<T, String> {
    toml::Value::Table(table.clone()).try_into().map_err(|e: toml::de::Error| e.to_string().trim_end().to_string())
}

/// The description of the 1999 robot, built into the program.
pub const BERKELEY_UCSF_1999: &str = include_str!("../../../robots/berkeley-ucsf-1999.toml");

impl RobotDescription {
    /// Parses and validates a description; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, DescriptionError> {
        let desc: RobotDescription = toml::from_str(text).map_err(|e| DescriptionError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        desc.validate().map_err(|v| DescriptionError::Value {
            origin: origin.to_string(),
            key: v.key,
            value: v.value,
            reason: v.reason,
        })?;
        Ok(desc)
    }

    /// Reads, parses and validates a description file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, DescriptionError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| DescriptionError::Io { path: path.display().to_string(), source })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The built-in 1999 robot.
    pub fn berkeley_ucsf_1999() -> Self {
        Self::from_toml_str(BERKELEY_UCSF_1999, "<built-in berkeley-ucsf-1999>")
            .expect("the built-in robot description is valid")
    }

    /// `g_mf` as a transform (validated at load).
    pub fn g_mf(&self) -> Se3 {
        Se3::from_rows(&self.slave.g_mf, RIGID_TOL).expect("validated at load")
    }

    fn validate(&self) -> Result<(), Invalid> {
        if !(1..=2).contains(&self.robot.version) {
            return Err(Invalid::new(
                "robot.version",
                self.robot.version.to_string(),
                "1 (the 1999 robot) or 2 (Table III)".into(),
            ));
        }
        let m = &self.master;
        positive("master.h", m.h)?;
        positive("master.w", m.w)?;
        for (i, r) in m.joint_limits.iter().enumerate() {
            range(&format!("master.joint_limits[{i}]"), *r)?;
        }
        let s = &self.slave;
        for (i, row) in s.g_mf.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                finite(&format!("slave.g_mf[{i}][{j}]"), *v)?;
            }
        }
        Se3::from_rows(&s.g_mf, RIGID_TOL).map_err(|e: RigidError| {
            Invalid::new("slave.g_mf", format!("{:?}", s.g_mf), format!("not a rigid transform: {e}"))
        })?;
        for (key, v) in
            [("slave.s1_w", s.s1_w), ("slave.s2_w", s.s2_w), ("slave.p_o1_m", s.p_o1_m), ("slave.p_o2_m", s.p_o2_m)]
        {
            for (k, x) in v.iter().enumerate() {
                finite(&format!("{key}[{k}]"), *x)?;
            }
        }
        for (key, v) in [("slave.s1_w", s.s1_w), ("slave.s2_w", s.s2_w)] {
            if v[2].abs() > 1e-12 {
                return Err(Invalid::new(
                    key,
                    format!("{v:?}"),
                    "the wrists lie in the plane z_W = 0 that contains P (eq. (14)); z must be 0".into(),
                ));
            }
        }
        positive("slave.L", s.L)?;
        positive("slave.p_wy", s.p_wy)?;
        positive("slave.wrist_to_gripper", s.wrist_to_gripper)?;
        positive("slave.instrument_diameter", s.instrument_diameter)?;
        let jl = &s.joint_limits;
        for (key, r) in [("l0", jl.l0), ("l1", jl.l1), ("l2", jl.l2)] {
            let key = format!("slave.joint_limits.{key}");
            range(&key, r)?;
            if r[0] <= 0.0 {
                return Err(Invalid::new(&key, format!("{r:?}"), "a linear joint length must be positive".into()));
            }
        }
        for (key, r) in [("theta0", jl.theta0), ("theta1", jl.theta1), ("theta2", jl.theta2)] {
            let key = format!("slave.joint_limits.{key}");
            range(&key, r)?;
            if r[1] - r[0] > std::f64::consts::TAU + 1e-9 {
                return Err(Invalid::new(
                    &key,
                    format!("{r:?}"),
                    "a revolute range wider than 2 pi is ambiguous".into(),
                ));
            }
        }
        if jl.theta2[0] < -std::f64::consts::FRAC_PI_2 - 1e-12 || jl.theta2[1] > std::f64::consts::FRAC_PI_2 + 1e-12 {
            return Err(Invalid::new(
                "slave.joint_limits.theta2",
                format!("{:?}", jl.theta2),
                "wrist yaw must stay within [-pi/2, pi/2]".into(),
            ));
        }
        let pl = &s.passive_limits;
        range("slave.passive_limits.insertion", pl.insertion)?;
        if pl.insertion[0] <= 0.0 || pl.insertion[1] >= s.L {
            return Err(Invalid::new(
                "slave.passive_limits.insertion",
                format!("{:?}", pl.insertion),
                format!("the wrist must be inside the body and the tool base outside: 0 < d < L = {}", s.L),
            ));
        }
        for (key, v) in [
            ("slave.passive_limits.u_joint_max", pl.u_joint_max),
            ("slave.passive_limits.ball_joint_max", pl.ball_joint_max),
        ] {
            positive(key, v)?;
            if v >= std::f64::consts::FRAC_PI_2 {
                return Err(Invalid::new(key, v.to_string(), "must be below pi/2".into()));
            }
        }
        Ok(())
    }
}

/// Tolerance of the rigid-transform check on `g_mf`.
pub const RIGID_TOL: f64 = 1e-9;

struct Invalid {
    key: String,
    value: String,
    reason: String,
}

impl Invalid {
    fn new(key: &str, value: String, reason: String) -> Self {
        Self { key: key.to_string(), value, reason }
    }
}

fn finite(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() { Ok(()) } else { Err(Invalid::new(key, v.to_string(), "must be a finite number".into())) }
}

fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    finite(key, v)?;
    if v > 0.0 { Ok(()) } else { Err(Invalid::new(key, v.to_string(), "must be positive".into())) }
}

fn range(key: &str, r: Range) -> Result<(), Invalid> {
    finite(&format!("{key}[0]"), r[0])?;
    finite(&format!("{key}[1]"), r[1])?;
    if r[0] < r[1] { Ok(()) } else { Err(Invalid::new(key, format!("{r:?}"), "min must be below max".into())) }
}
