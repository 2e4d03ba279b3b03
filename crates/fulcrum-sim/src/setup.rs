//! A setup: several arms in one patient (`setups/*.toml`). Each arm is a robot file and a port
//! (its fulcrum's pose in the patient frame); each master sits at a base in the console; a master
//! drives one arm; the fixed endoscope's frame is the one the surgeon's screen shows, through
//! which every master's motion is mapped. `docs/bimanual.md` gives the frames and the built-in
//! setup's geometry.
//!
//! Frames. The patient frame `P` is the setup's own. The console frame `C` is the screen's:
//! `x` to the surgeon's right, `y` into the screen, `z` up, the convention of the master's own
//! base frame (the stylus points along `+y` at the zero configuration). The endoscope frame `E`
//! is the camera's, with the same axes: `x` right in its image, `y` along its view, `z` up in its
//! image. A hand moving along `C`'s `x` moves its instrument along `E`'s `x`, as seen on the
//! screen: the rotation from a master's base to its arm's fulcrum frame `F` is
//! `r_fm = R_PF^T R_PE R_CB`.

use std::path::{Path, PathBuf};

use fulcrum_kinematics::Robot;
use fulcrum_kinematics::geometry::Capsule;
use fulcrum_kinematics::se3::{Se3, rot_x, rot_y, rot_z};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The built-in setups: name and text.
pub const BUILT_IN: [(&str, &str); 1] = [("bimanual", include_str!("../../../setups/bimanual.toml"))];

/// A setup file as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SetupFile {
    /// Identification.
    pub setup: SetupInfo,
    /// The endoscope, patient frame.
    pub endoscope: Placement,
    /// The safety between the arms.
    pub safety: SetupSafety,
    /// The arms.
    pub arm: Vec<ArmFile>,
    /// The masters.
    pub master: Vec<MasterFile>,
    /// Which master drives which arm.
    pub teleop: Vec<Pairing>,
}

/// `[setup]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SetupInfo {
    /// Short name.
    pub name: String,
    /// What it is.
    pub description: String,
}

/// A pose: position (m) and X-Y-Z Euler angles (deg, `R = Rx(a) Ry(b) Rz(c)`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// Position (m).
    pub position: [f64; 3],
    /// Orientation, X-Y-Z Euler angles (deg).
    pub rpy_deg: [f64; 3],
}

impl Placement {
    /// As a rigid transformation.
    pub fn se3(&self) -> Se3 {
        let [a, b, c] = self.rpy_deg.map(f64::to_radians);
        Se3::new(rot_x(a) * rot_y(b) * rot_z(c), Vector3::from(self.position))
    }
}

/// `[safety]`: the distances between the two arms' bodies (surface to surface, m).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SetupSafety {
    /// Below it a setpoint that brings two bodies closer is not passed on: the arm holds its last
    /// setpoint (clamp).
    pub warning_distance: f64,
    /// Below it, measured, both arms pause.
    pub pause_distance: f64,
    /// Radius of the gross stage's arms and legs as capsules (m).
    pub stage_radius: f64,
}

/// `[[arm]]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ArmFile {
    /// Its name (`arm1`, `arm2`, ...): the prefix of its topics and its key in the summary.
    pub name: String,
    /// A built-in robot (`berkeley-ucsf-1999`) or a robot file, relative to the setup file.
    pub robot: String,
    /// The port: the fulcrum frame's pose in the patient frame.
    pub port: Placement,
}

/// `[[master]]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MasterFile {
    /// Its name (`left`, `right`).
    pub name: String,
    /// The surgeon's hand on it: which hand of a two-handed scenario or a recording it plays.
    pub hand: HandName,
    /// Its base in the console frame.
    pub base: Placement,
}

/// A hand.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum HandName {
    /// The left.
    Left,
    /// The right.
    Right,
}

impl HandName {
    /// The recording's hand.
    pub fn jigsaws(self) -> crate::jigsaws::Hand {
        match self {
            Self::Left => crate::jigsaws::Hand::Left,
            Self::Right => crate::jigsaws::Hand::Right,
        }
    }
}

/// `[[teleop]]`: a master and the arm it drives.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Pairing {
    /// The master's name.
    pub master: String,
    /// The arm's name.
    pub arm: String,
}

/// Why a setup was refused: the message names the key and the value.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// Not read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not TOML of the setup's form.
    #[error("{origin}: {message}")]
    Parse {
        /// The file.
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A value refused.
    #[error("{origin}: {key} = {value}: {reason}")]
    Value {
        /// The file.
        origin: String,
        /// The dotted key.
        key: String,
        /// The value as written.
        value: String,
        /// Why.
        reason: String,
    },
    /// Not a built-in setup nor a file.
    #[error("no setup `{0}`: the built-in ones are {names}, or give a file", names = BUILT_IN.map(|(n, _)| n).join(", "))]
    Unknown(String),
}

/// One arm of a validated setup.
#[derive(Clone, Debug)]
pub struct Arm {
    /// Its name.
    pub name: String,
    /// Its robot.
    pub robot: Robot,
    /// Its port: `g_PF`.
    pub port: Se3,
    /// The master driving it: its name, hand and base in the console (`g_CB`).
    pub master: String,
    /// That master's hand.
    pub hand: HandName,
    /// That master's base.
    pub master_base: Se3,
    /// Master base to fulcrum frame, through the endoscope: `R_PF^T R_PE R_CB`.
    pub r_fm: Matrix3<f64>,
}

/// A validated setup.
#[derive(Clone, Debug)]
pub struct Setup {
    /// Its name.
    pub name: String,
    /// What it is.
    pub description: String,
    /// The arms, in the file's order.
    pub arms: Vec<Arm>,
    /// The endoscope, `g_PE`.
    pub endoscope: Se3,
    /// The distances between the arms.
    pub safety: SetupSafety,
    /// The file as written.
    pub file: SetupFile,
}

/// The built-in robots a setup may name.
pub fn built_in_robot(name: &str) -> Option<fulcrum_kinematics::RobotDescription> {
    match name {
        "berkeley-ucsf-1999" => Some(fulcrum_kinematics::RobotDescription::berkeley_ucsf_1999()),
        _ => None,
    }
}

impl Setup {
    /// A built-in setup by name, or a file.
    pub fn resolve(spec: &str) -> Result<Self, SetupError> {
        if let Some((n, text)) = BUILT_IN.iter().find(|(n, _)| *n == spec) {
            return Self::from_toml_str(text, &format!("<built-in {n}>"), None);
        }
        let path = Path::new(spec);
        if path.exists() {
            let text = std::fs::read_to_string(path)
                .map_err(|source| SetupError::Io { path: path.display().to_string(), source })?;
            return Self::from_toml_str(&text, &path.display().to_string(), path.parent());
        }
        Err(SetupError::Unknown(spec.into()))
    }

    /// Parses and validates a setup; robot files are found relative to `dir`.
    pub fn from_toml_str(text: &str, origin: &str, dir: Option<&Path>) -> Result<Self, SetupError> {
        let file: SetupFile = toml::from_str(text)
            .map_err(|e| SetupError::Parse { origin: origin.into(), message: e.to_string().trim_end().to_string() })?;
        let bad = |key: String, value: String, reason: String| SetupError::Value {
            origin: origin.into(),
            key,
            value,
            reason,
        };
        let finite = |key: String, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(bad(key, format!("{v:?}"), "must be finite".into()))
            }
        };
        let sf = &file.safety;
        for (key, v) in [
            ("safety.warning_distance", sf.warning_distance),
            ("safety.pause_distance", sf.pause_distance),
            ("safety.stage_radius", sf.stage_radius),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return Err(bad(key.into(), v.to_string(), "a distance in m, above 0 and below 1".into()));
            }
        }
        if sf.pause_distance >= sf.warning_distance {
            return Err(bad(
                "safety.pause_distance".into(),
                sf.pause_distance.to_string(),
                format!("must be below safety.warning_distance ({}): the clamp acts first", sf.warning_distance),
            ));
        }
        finite("endoscope.position".into(), &file.endoscope.position)?;
        finite("endoscope.rpy_deg".into(), &file.endoscope.rpy_deg)?;
        if file.arm.len() < 2 {
            return Err(bad("arm".into(), format!("{} arms", file.arm.len()), "a setup has two arms or more".into()));
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, a) in file.arm.iter().enumerate() {
            if !is_name(&a.name) {
                return Err(bad(format!("arm[{i}].name"), format!("{:?}", a.name), NAME_RULE.into()));
            }
            if !names.insert(a.name.as_str()) {
                return Err(bad(format!("arm[{i}].name"), format!("{:?}", a.name), "two arms have this name".into()));
            }
            finite(format!("arm[{i}].port.position"), &a.port.position)?;
            finite(format!("arm[{i}].port.rpy_deg"), &a.port.rpy_deg)?;
        }
        let mut masters = std::collections::BTreeSet::new();
        for (i, m) in file.master.iter().enumerate() {
            if !is_name(&m.name) {
                return Err(bad(format!("master[{i}].name"), format!("{:?}", m.name), NAME_RULE.into()));
            }
            if !masters.insert(m.name.as_str()) {
                return Err(bad(
                    format!("master[{i}].name"),
                    format!("{:?}", m.name),
                    "two masters have this name".into(),
                ));
            }
            finite(format!("master[{i}].base.position"), &m.base.position)?;
            finite(format!("master[{i}].base.rpy_deg"), &m.base.rpy_deg)?;
        }
        // Every pairing names a known master and a known arm; a master drives one arm and an arm
        // is driven by one master.
        let mut driven = std::collections::BTreeMap::new();
        let mut driving = std::collections::BTreeMap::new();
        for (i, p) in file.teleop.iter().enumerate() {
            if !masters.contains(p.master.as_str()) {
                return Err(bad(
                    format!("teleop[{i}].master"),
                    format!("{:?}", p.master),
                    format!("no such master; the masters are {}", join(&masters)),
                ));
            }
            if !names.contains(p.arm.as_str()) {
                return Err(bad(
                    format!("teleop[{i}].arm"),
                    format!("{:?}", p.arm),
                    format!("no such arm; the arms are {}", join(&names)),
                ));
            }
            if let Some(other) = driving.insert(p.master.as_str(), p.arm.as_str()) {
                return Err(bad(
                    format!("teleop[{i}].master"),
                    format!("{:?}", p.master),
                    format!("this master already drives {other:?}: a master drives one arm"),
                ));
            }
            if let Some(other) = driven.insert(p.arm.as_str(), p.master.as_str()) {
                return Err(bad(
                    format!("teleop[{i}].arm"),
                    format!("{:?}", p.arm),
                    format!("this arm is already driven by {other:?}: an arm has one master"),
                ));
            }
        }
        let endoscope = file.endoscope.se3();
        let mut arms = Vec::new();
        for (i, a) in file.arm.iter().enumerate() {
            let Some(master_name) = driven.get(a.name.as_str()) else {
                return Err(bad(
                    format!("arm[{i}].name"),
                    format!("{:?}", a.name),
                    "no master drives this arm: add a [[teleop]] for it".into(),
                ));
            };
            let m = file.master.iter().find(|m| m.name == *master_name).expect("checked above");
            let desc = match built_in_robot(&a.robot) {
                Some(d) => d,
                None => {
                    let path: PathBuf = dir.map_or_else(|| PathBuf::from(&a.robot), |d| d.join(&a.robot));
                    if !path.exists() {
                        return Err(bad(
                            format!("arm[{i}].robot"),
                            format!("{:?}", a.robot),
                            "neither a built-in robot (berkeley-ucsf-1999) nor a robot file (found relative to the setup file)".into(),
                        ));
                    }
                    fulcrum_kinematics::RobotDescription::from_file(&path)
                        .map_err(|e| bad(format!("arm[{i}].robot"), format!("{:?}", a.robot), e.to_string()))?
                }
            };
            let robot =
                crate::checked_robot(desc).map_err(|e| bad(format!("arm[{i}].robot"), format!("{:?}", a.robot), e))?;
            let port = a.port.se3();
            let master_base = m.base.se3();
            let r_fm = port.r.transpose() * endoscope.r * master_base.r;
            arms.push(Arm {
                name: a.name.clone(),
                robot,
                port,
                master: m.name.clone(),
                hand: m.hand,
                master_base,
                r_fm,
            });
        }
        let setup = Self {
            name: file.setup.name.clone(),
            description: file.setup.description.clone(),
            arms,
            endoscope,
            safety: file.safety,
            file,
        };
        // The ports must leave the gross stages clear of one another at the home poses.
        for (i, j, d) in setup.home_clearances() {
            if !(d.parts_distance >= 2.0 * setup.safety.warning_distance) {
                let (a, b) = (&setup.arms[i], &setup.arms[j]);
                return Err(bad(
                    format!("arm[{j}].port.position"),
                    format!("{:?}", setup.file.arm[j].port.position),
                    format!(
                        "{} and {} at their home poses come within {:.1} mm of each other ({}), under twice safety.warning_distance ({:.1} mm): the ports are too close for the stages",
                        a.name,
                        b.name,
                        d.parts_distance * 1e3,
                        d.parts(&a.name, &b.name),
                        setup.safety.warning_distance * 1e3
                    ),
                ));
            }
        }
        Ok(setup)
    }

    /// The least distance between every pair of arms `(i, j)` at their home poses.
    pub fn home_clearances(&self) -> Vec<(usize, usize, Clearance)> {
        let bodies: Vec<ArmBodies> = self
            .arms
            .iter()
            .map(|a| {
                let home = crate::workstation::Workstation::new(a.robot.clone())
                    .map(|ws| ws.home_pose)
                    .unwrap_or_else(|_| a.robot.slave.home_pose());
                ArmBodies::at(&a.robot, &home, &a.port, self.safety.stage_radius)
            })
            .collect();
        let mut out = Vec::new();
        for i in 0..bodies.len() {
            for j in i + 1..bodies.len() {
                out.push((i, j, bodies[i].clearance(&bodies[j])));
            }
        }
        out
    }
}

const NAME_RULE: &str = "a name of letters, digits, '-' and '_', starting with a letter (it becomes a topic prefix)";

fn is_name(s: &str) -> bool {
    s.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

fn join(set: &std::collections::BTreeSet<&str>) -> String {
    set.iter().map(|s| format!("{s:?}")).collect::<Vec<_>>().join(", ")
}

/// The parts of an arm the distance check knows.
pub const PARTS: [&str; 5] = ["shaft", "jaws", "stage arm", "stage leg 1", "stage leg 2"];

/// Whether a part is the instrument's (shaft, jaws) or the gross stage's.
pub fn is_instrument(part: usize) -> bool {
    part < 2
}

/// An arm's bodies as capsules in the patient frame, in the order of [`PARTS`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmBodies(pub [Capsule; 5]);

impl ArmBodies {
    /// The bodies with the tool at `g_ft` (F), through the port `g_pf`; the instrument's radius is
    /// the robot file's `slave.instrument_diameter / 2`.
    pub fn at(robot: &Robot, g_ft: &Se3, port: &Se3, stage_radius: f64) -> Self {
        let b = robot.slave.bodies(g_ft);
        let ri = 0.5 * robot.description.slave.instrument_diameter;
        let c = |s: [Vector3<f64>; 2], radius| Capsule { a: s[0], b: s[1], radius }.transformed(port);
        Self([
            c(b.shaft, ri),
            c(b.jaws, ri),
            c(b.arm, stage_radius),
            c(b.legs[0], stage_radius),
            c(b.legs[1], stage_radius),
        ])
    }

    /// Every body's radius grown by `by` (m): the bodies as far as they can be from where they
    /// were placed.
    pub fn grow(&mut self, by: f64) {
        for c in &mut self.0 {
            c.radius += by;
        }
    }

    /// The instrument's bodies alone ([`ArmBodies::at`]'s shaft and jaws): what
    /// [`ArmBodies::instruments_clearance`] reads, without the gross stage's geometry. The stage's
    /// parts are not placed: they are NaN, which a full [`ArmBodies::clearance`] takes as a pose
    /// that failed (never clear).
    pub fn instruments_at(robot: &Robot, g_ft: &Se3, port: &Se3) -> Self {
        let [shaft, jaws] = robot.slave.instrument_bodies(g_ft);
        let ri = 0.5 * robot.description.slave.instrument_diameter;
        let c = |s: [Vector3<f64>; 2], radius| Capsule { a: s[0], b: s[1], radius }.transformed(port);
        let unplaced = Capsule { a: Vector3::repeat(f64::NAN), b: Vector3::repeat(f64::NAN), radius: f64::NAN };
        Self([c(shaft, ri), c(jaws, ri), unplaced, unplaced, unplaced])
    }

    /// The least distances between two arms' bodies: the instruments' (shaft and jaws against
    /// shaft and jaws) and those with a stage part in them. A pair whose bounding spheres lie
    /// farther apart than the least distance found so far is not computed (it cannot be less).
    pub fn clearance(&self, other: &ArmBodies) -> Clearance {
        self.clearance_of(other, PARTS.len(), f64::INFINITY)
    }

    /// [`ArmBodies::clearance`] of the instruments alone (shaft and jaws against shaft and jaws;
    /// `stages` stays infinite).
    pub fn instruments_clearance(&self, other: &ArmBodies) -> Clearance {
        self.clearance_of(other, 2, f64::INFINITY)
    }

    /// [`ArmBodies::clearance`] where only a distance below `floor` matters: each of its
    /// distances is exact where the exact one is less than `floor`, and `floor` or more where it
    /// is not (a pair whose bounding spheres lie `floor` apart is not computed).
    pub fn clearance_below(&self, other: &ArmBodies, floor: f64) -> Clearance {
        self.clearance_of(other, PARTS.len(), floor)
    }

    /// [`ArmBodies::instruments_clearance`] where only a distance below `floor` matters, as
    /// [`ArmBodies::clearance_below`].
    pub fn instruments_clearance_below(&self, other: &ArmBodies, floor: f64) -> Clearance {
        self.clearance_of(other, 2, floor)
    }

    fn clearance_of(&self, other: &ArmBodies, parts: usize, floor: f64) -> Clearance {
        let sphere = |c: &Capsule| (0.5 * (c.a + c.b), 0.5 * (c.b - c.a).norm() + c.radius);
        let mine = self.0.map(|c| sphere(&c));
        let theirs = other.0.map(|c| sphere(&c));
        let mut c = Clearance {
            instruments: f64::INFINITY,
            stages: f64::INFINITY,
            parts_distance: f64::INFINITY,
            pair: (0, 0),
        };
        for (i, a) in self.0.iter().enumerate().take(parts) {
            for (j, b) in other.0.iter().enumerate().take(parts) {
                let best = if is_instrument(i) && is_instrument(j) { &mut c.instruments } else { &mut c.stages };
                // The bound is never above the distance; a NaN bound computes the pair.
                let bound = (mine[i].0 - theirs[j].0).norm() - mine[i].1 - theirs[j].1;
                if bound >= *best || bound >= floor {
                    continue;
                }
                let d = a.distance(b);
                // NaN (a pose that failed) is the least distance: never taken for clear.
                if d < *best || d.is_nan() {
                    *best = d;
                }
                if d < c.parts_distance || d.is_nan() {
                    c.parts_distance = d;
                    c.pair = (i, j);
                }
            }
        }
        c
    }
}

/// The least distances between two arms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clearance {
    /// Between the instruments (m).
    pub instruments: f64,
    /// Between any pair with a gross stage's part (m).
    pub stages: f64,
    /// The least of all (m).
    pub parts_distance: f64,
    /// The two parts at the least distance, their indices in [`PARTS`].
    pub pair: (usize, usize),
}

impl Clearance {
    /// The two parts at the least distance, named (`arm1 jaws / arm2 shaft`).
    pub fn parts(&self, name: &str, other_name: &str) -> String {
        format!("{name} {} / {other_name} {}", PARTS[self.pair.0], PARTS[self.pair.1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn built_in() -> String {
        BUILT_IN[0].1.to_string()
    }

    fn refused(text: &str) -> String {
        match Setup::from_toml_str(text, "test", None) {
            Ok(_) => panic!("accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_built_in_setup_is_valid_and_maps_the_hands_through_the_endoscope() {
        let s = Setup::resolve("bimanual").unwrap();
        assert_eq!(s.arms.len(), 2);
        assert_eq!((s.arms[0].name.as_str(), s.arms[0].master.as_str()), ("arm1", "left"));
        for a in &s.arms {
            // r_fm is a rotation; a hand moving right on the screen moves the tool right in the
            // endoscope's image.
            assert!((a.r_fm.transpose() * a.r_fm - Matrix3::identity()).norm() < 1e-12);
            let in_image = s.endoscope.r.transpose() * a.port.r * a.r_fm * a.master_base.r.transpose() * Vector3::x();
            assert!((in_image - Vector3::x()).norm() < 1e-12, "{in_image}");
        }
        let c = s.home_clearances();
        assert!(c[0].2.parts_distance > 2.0 * s.safety.warning_distance);
    }

    /// The two workspaces overlap at the suturing site: every point of a 30 mm cube about the
    /// midpoint of the two tips at home is reachable by both tips, the tool at its home
    /// orientation (docs/bimanual.md).
    #[test]
    fn both_arms_reach_the_site_between_them() {
        let s = Setup::resolve("bimanual").unwrap();
        let homes: Vec<Se3> =
            s.arms.iter().map(|a| crate::workstation::Workstation::new(a.robot.clone()).unwrap().home_pose).collect();
        let tip_at_home = |k: usize| s.arms[k].port.transform_point(&s.arms[k].robot.slave.tip(&homes[k]));
        let site = 0.5 * (tip_at_home(0) + tip_at_home(1));
        assert!(site.x.abs() < 1e-9 && site.y.abs() < 1e-9, "{site}");
        for i in -1..=1 {
            for j in -1..=1 {
                for k in -1..=1 {
                    let p = site + 0.015 * Vector3::new(i as f64, j as f64, k as f64);
                    for (a, home) in s.arms.iter().zip(&homes) {
                        let tip_f = a.port.inverse().transform_point(&p);
                        let wrist = tip_f - home.r * Vector3::new(0.0, 0.0, a.robot.slave.wrist_to_gripper);
                        let r = a.robot.slave.ik(&Se3::new(home.r, wrist), None);
                        assert!(r.is_ok(), "{}: the tip at {p} (patient frame): {r:?}", a.name);
                    }
                }
            }
        }
    }

    #[test]
    fn refusals_name_the_key_and_the_value() {
        let t = built_in();
        let e = refused(&t.replacen("arm = \"arm2\"", "arm = \"arm3\"", 1));
        assert!(e.contains("teleop[1].arm = \"arm3\"") && e.contains("no such arm"), "{e}");
        let e = refused(&t.replacen("master = \"right\"", "master = \"lefty\"", 1));
        assert!(e.contains("teleop[1].master = \"lefty\"") && e.contains("no such master"), "{e}");
        // A master driving two slaves.
        let e = refused(&t.replacen("master = \"right\"", "master = \"left\"", 1));
        assert!(e.contains("already drives \"arm1\""), "{e}");
        // Two masters on one arm.
        let e = refused(&t.replacen("arm = \"arm2\"", "arm = \"arm1\"", 1));
        assert!(e.contains("already driven by \"left\""), "{e}");
        let e = refused(&t.replacen("pause_distance = 0.003", "pause_distance = 0.02", 1));
        assert!(e.contains("safety.pause_distance = 0.02"), "{e}");
        let e = refused(&t.replacen("[setup]", "[setup]\ncolour = \"red\"", 1));
        assert!(e.contains("colour"), "{e}");
        let e = refused(&t.replacen("robot = \"berkeley-ucsf-1999\"", "robot = \"nowhere.toml\"", 1));
        assert!(e.contains("arm[0].robot = \"nowhere.toml\""), "{e}");
        let e = refused(&t.replacen("name = \"arm2\"", "name = \"arm1\"", 1));
        assert!(e.contains("two arms have this name"), "{e}");
    }

    /// The clearance skips pairs by their bounding spheres and still finds the least distance of
    /// all 25 pairs, per kind.
    #[test]
    fn the_clearance_is_the_least_over_every_pair() {
        use rand::{Rng, SeedableRng};
        use rand_pcg::Pcg64;
        let s = Setup::resolve("bimanual").unwrap();
        let robot = &s.arms[0].robot;
        let home = crate::workstation::Workstation::new(robot.clone()).unwrap().home_pose;
        let mut rng = Pcg64::seed_from_u64(5);
        let mut next = || rng.random_range(-0.5..0.5);
        for _ in 0..200 {
            let mut g = [home, home];
            for g in &mut g {
                g.p += Vector3::new(0.08 * next(), 0.08 * next(), 0.1 * next());
                g.r *= fulcrum_kinematics::se3::exp3(&Vector3::new(next(), next(), next()).normalize(), next());
            }
            let a = ArmBodies::at(robot, &g[0], &s.arms[0].port, 0.02);
            let b = ArmBodies::at(robot, &g[1], &s.arms[1].port, 0.02);
            let c = a.clearance(&b);
            let (mut inst, mut stage) = (f64::INFINITY, f64::INFINITY);
            for i in 0..5 {
                for j in 0..5 {
                    let d = a.0[i].distance(&b.0[j]);
                    if is_instrument(i) && is_instrument(j) { inst = inst.min(d) } else { stage = stage.min(d) }
                }
            }
            assert_eq!((c.instruments, c.stages, c.parts_distance), (inst, stage, inst.min(stage)));
            assert_eq!(a.0[c.pair.0].distance(&b.0[c.pair.1]), c.parts_distance);
            // The instrument alone: the same shaft and jaws, the same instruments' clearance; a
            // full clearance of it is NaN, never clear.
            let ai = ArmBodies::instruments_at(robot, &g[0], &s.arms[0].port);
            assert_eq!(ai.0[..2], a.0[..2]);
            assert_eq!(ai.instruments_clearance(&b), a.instruments_clearance(&b));
            assert!(ai.clearance(&b).parts_distance.is_nan());
            // Below a floor: exact where less than it, the floor or more where not.
            for floor in [0.0, 0.004, 0.008, 0.03, 0.1] {
                let below = [a.clearance_below(&b, floor), a.instruments_clearance_below(&b, floor)];
                let exact = [c, a.instruments_clearance(&b)];
                for (lo, ex) in below.iter().zip(&exact) {
                    for (l, e) in [
                        (lo.instruments, ex.instruments),
                        (lo.stages, ex.stages),
                        (lo.parts_distance, ex.parts_distance),
                    ] {
                        assert!(if e < floor { l == e } else { l >= floor }, "floor {floor}: {l} against {e}");
                    }
                }
            }
        }
    }

    #[test]
    fn ports_too_close_for_the_stages_are_refused() {
        let s = Setup::resolve("bimanual").unwrap();
        let mut f = s.file.clone();
        // The second port moved onto the first's side: the stages overlap.
        f.arm[1].port = Placement { position: [f.arm[0].port.position[0] + 0.03, 0.0, 0.0], ..f.arm[0].port };
        let e = refused(&toml::to_string(&f).unwrap());
        assert!(e.contains("arm[1].port.position") && e.contains("too close for the stages"), "{e}");
    }
}
