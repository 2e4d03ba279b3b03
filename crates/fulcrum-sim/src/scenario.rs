//! Surgeon motion: what the hand holding the master's handle does, as a function of time.
//!
//! Two sources. A **script** (`scenarios/*.toml`): phases, each a move of the handle from where
//! the previous phase left it to a new offset and rotation from the start pose, along a
//! minimum-jerk profile (Flash and Hogan, J. Neurosci. 1985: the smooth point-to-point motion of
//! a human hand), with the grip and the clutch of the phase. A **replay**: a JIGSAWS recording
//! mapped onto this master ([`crate::jigsaws::ReplayMapping`]), interpolated between its 30 Hz
//! frames.

use std::path::Path;

use fulcrum_kinematics::se3::{Se3, exp3, log3, rot_x, rot_y, rot_z};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::jigsaws::{self, Frame, ReplayMapping};

/// The built-in scenarios: name and text.
pub const BUILT_IN: [(&str, &str); 4] = [
    ("suturing", include_str!("../../../scenarios/suturing.toml")),
    ("knot-tying", include_str!("../../../scenarios/knot-tying.toml")),
    ("palpation", include_str!("../../../scenarios/palpation.toml")),
    ("needle", include_str!("../../../scenarios/needle.toml")),
];

/// The built-in two-handed scenarios ([`TwoHandedScript`]): name and text.
pub const BUILT_IN_TWO_HANDED: [(&str, &str); 2] = [
    ("bimanual-suturing", include_str!("../../../scenarios/bimanual-suturing.toml")),
    ("bimanual-knot-tying", include_str!("../../../scenarios/bimanual-knot-tying.toml")),
];

/// Whether a script's text is two-handed: it has `left` and `right` phases.
fn is_two_handed(text: &str) -> bool {
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("left") || t.contains_key("right"))
}

/// A two-handed script (`scenarios/bimanual-*.toml`): the phases of each hand, each as in a
/// one-handed script (offsets from its own master's start pose, in its own master's base frame).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TwoHandedScript {
    /// Identification.
    pub scenario: ScriptInfo,
    /// The left hand's phases.
    pub left: Vec<Phase>,
    /// The right hand's phases.
    pub right: Vec<Phase>,
    /// Tissue, placed for each arm as for a one-handed script.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tissue: Option<ScenarioTissue>,
}

/// The scenario `fulcrum sim` runs without `--scenario`.
pub const DEFAULT: &str = "suturing";

/// A scripted scenario as written in TOML.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Script {
    /// Identification.
    pub scenario: ScriptInfo,
    /// The phases, in order.
    pub phases: Vec<Phase>,
    /// Tissue the motion works on (none: free motion).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tissue: Option<ScenarioTissue>,
}

/// `[tissue]` of a script: the robot file's tissue block (`plant.environment.tissue`: its contact
/// law and inclusion) placed for the motion, relative to the tool's tip at the slave's home pose.
/// The surface faces the fulcrum (normal `-z` of F).
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioTissue {
    /// How far beyond the tip at home the surface is, along F z (mm; positive: the tip starts
    /// outside the tissue).
    pub surface_depth_mm: f64,
    /// The inclusion's centre from the tip at home across the surface, F x and F y (mm).
    pub inclusion_offset_mm: [f64; 2],
    /// The inclusion centre's depth under the surface (mm); default: the robot file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inclusion_depth_mm: Option<f64>,
    /// What touches the tissue: the closed jaws (`block`, the default: the block's contact law and
    /// inclusion), or a needle the jaws hold (`needle`: the robot file's `plant.environment.needle`
    /// insertion model along the surface's normal, under the force limiter's `needle_bound`).
    #[serde(default, skip_serializing_if = "Contact::is_block")]
    pub contact: Contact,
}

/// What touches a scenario's tissue.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Contact {
    /// The closed jaws press on the block.
    #[default]
    Block,
    /// A needle held in the jaws, its point at the jaws' tip and its shaft along the surface's
    /// normal, is driven into the tissue (docs/teleoperation.md gives the model's reach).
    Needle,
}

impl Contact {
    fn is_block(&self) -> bool {
        *self == Contact::Block
    }
}

/// Name and description of a script.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptInfo {
    /// Short name.
    pub name: String,
    /// What the surgeon does.
    pub description: String,
}

/// One phase: a minimum-jerk move to a handle pose given relative to the start pose.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Phase {
    /// Short name.
    pub name: String,
    /// What the phase is, in the surgeon's terms.
    pub what: String,
    /// Duration (s).
    pub duration: f64,
    /// Handle position at the end of the phase, from the start position, in the master's base
    /// frame (mm).
    pub position_mm: [f64; 3],
    /// Handle orientation at the end of the phase, from the start orientation (deg): angles about
    /// the handle's own `x` (pitch), `y` (the stylus: roll) and `z` (yaw) axes, applied yaw first,
    /// then pitch, then the roll about the stylus as it then points.
    pub rotation_deg: [f64; 3],
    /// Grip at the end of the phase: 0 open, 1 closed.
    pub grip: f64,
    /// Whether teleoperation is engaged during the phase (`false`: the clutch is released, for
    /// indexing).
    #[serde(default = "engaged")]
    pub engaged: bool,
}

fn engaged() -> bool {
    true
}

/// The hand at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSample {
    /// Intended handle pose (master base frame).
    pub pose: Se3,
    /// Its linear velocity (m/s).
    pub velocity: Vector3<f64>,
    /// Its angular velocity (rad/s, base frame).
    pub angular_velocity: Vector3<f64>,
    /// Grip, 0 open to 1 closed.
    pub grip: f64,
    /// Whether the operator wants teleoperation engaged (clutch pedal).
    pub engaged: bool,
    /// Index of the phase (scripts) or frame (replays).
    pub phase: usize,
}

/// Why a scenario was refused.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not a built-in name, and no such file.
    #[error(
        "no scenario `{0}`: give a built-in name (suturing, knot-tying, palpation) or a file (.toml script, .txt JIGSAWS)"
    )]
    Unknown(String),
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The script does not parse.
    #[error("{origin}: {message}")]
    Parse {
        /// Where it came from.
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A value is out of range.
    #[error("{origin}: `{key}` = {value}: {reason}")]
    Value {
        /// Where it came from.
        origin: String,
        /// Dotted key.
        key: String,
        /// The value.
        value: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A recording was refused.
    #[error(transparent)]
    Jigsaws(#[from] jigsaws::JigsawsError),
    /// A two-handed script where one hand's is wanted.
    #[error("{0} is a two-handed scenario: run it on a setup of two arms (`fulcrum sim --setup bimanual`)")]
    TwoHanded(String),
}

/// The motion of a scenario.
#[derive(Clone, Debug)]
pub enum Motion {
    /// Scripted phases, with their start times (s).
    Script(Script, Vec<f64>),
    /// A recording's handle poses and grips at its frame rate.
    Replay {
        /// Handle pose of each frame.
        poses: Vec<Se3>,
        /// Grip of each frame (0 open, 1 closed).
        grips: Vec<f64>,
        /// Frames per second.
        rate_hz: f64,
        /// The mapping used.
        mapping: ReplayMapping,
    },
}

/// A scenario: a name and a motion.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// What it is.
    pub description: String,
    /// The motion.
    pub motion: Motion,
}

impl Scenario {
    /// Parses and checks a script; `origin` names it in errors. A two-handed script
    /// ([`TwoHandedScript`]) is refused here: it runs on a setup of two arms ([`Scenario::hands`]).
    pub fn from_script_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        if is_two_handed(text) {
            return Err(ScenarioError::TwoHanded(origin.into()));
        }
        let script: Script = toml::from_str(text)
            .map_err(|e| ScenarioError::Parse { origin: origin.into(), message: e.to_string().trim_end().into() })?;
        Self::from_script(script, origin, "phases")
    }

    /// A two-handed script's two hands, `[left, right]`, each a scenario of its own named
    /// `NAME (left)` and `NAME (right)`; the two must last as long.
    pub fn hands_from_str(text: &str, origin: &str) -> Result<[Self; 2], ScenarioError> {
        let two: TwoHandedScript = toml::from_str(text)
            .map_err(|e| ScenarioError::Parse { origin: origin.into(), message: e.to_string().trim_end().into() })?;
        let hand = |phases: Vec<Phase>, side: &str| {
            let script = Script {
                scenario: ScriptInfo {
                    name: format!("{} ({side})", two.scenario.name),
                    description: two.scenario.description.clone(),
                },
                phases,
                tissue: two.tissue,
            };
            Self::from_script(script, origin, side)
        };
        let [left, right] = [hand(two.left, "left")?, hand(two.right, "right")?];
        if (left.duration() - right.duration()).abs() > 1e-9 {
            return Err(ScenarioError::Value {
                origin: origin.into(),
                key: "right".into(),
                value: format!("{} s", right.duration()),
                reason: "the two hands' phases must last as long (the left's do not)",
            });
        }
        Ok([left, right])
    }

    /// The scenarios of the two hands for a setup: a two-handed script's (built-in or a file), a
    /// recording's two hands (mapped by one fit, [`ReplayMapping::fit_hands`]; `bases` are the
    /// two masters' base orientations in the console), or a one-handed script played by both.
    pub fn hands(
        spec: &str,
        master: &fulcrum_kinematics::MasterModel,
        bases: [Matrix3<f64>; 2],
    ) -> Result<[Self; 2], ScenarioError> {
        if let Some((n, text)) = BUILT_IN_TWO_HANDED.iter().find(|(n, _)| *n == spec) {
            return Self::hands_from_str(text, &format!("<built-in {n}>"));
        }
        if let Some(s) = Self::built_in(spec) {
            return Ok([s.clone(), s]);
        }
        let path = Path::new(spec);
        if !path.exists() {
            return Err(ScenarioError::Unknown(spec.into()));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Io { path: path.display().to_string(), source })?;
        let origin = path.display().to_string();
        if path.extension().is_some_and(|e| e == "txt") {
            let frames = jigsaws::parse(&text, &origin)?;
            let name = path.file_stem().map_or(origin.clone(), |s| s.to_string_lossy().into_owned());
            let [l, r] = ReplayMapping::fit_hands(&frames, master, REPLAY_REACH, bases);
            return Ok([
                Self::from_recording(&format!("{name} (left)"), &frames, l),
                Self::from_recording(&format!("{name} (right)"), &frames, r),
            ]);
        }
        if is_two_handed(&text) {
            return Self::hands_from_str(&text, &origin);
        }
        let s = Self::from_script_str(&text, &origin)?;
        Ok([s.clone(), s])
    }

    /// Checks a parsed script; its phases' keys are named under `phases_key`.
    fn from_script(script: Script, origin: &str, phases_key: &str) -> Result<Self, ScenarioError> {
        let bad =
            |key: String, value: String, reason| ScenarioError::Value { origin: origin.into(), key, value, reason };
        if script.phases.is_empty() {
            return Err(bad(phases_key.into(), "[]".into(), "at least one phase"));
        }
        let mut starts = Vec::with_capacity(script.phases.len());
        let mut t = 0.0;
        for (i, p) in script.phases.iter().enumerate() {
            if !(p.duration.is_finite() && p.duration > 0.0) {
                return Err(bad(
                    format!("{phases_key}[{i}].duration"),
                    p.duration.to_string(),
                    "must be finite and positive",
                ));
            }
            if !(0.0..=1.0).contains(&p.grip) {
                return Err(bad(format!("{phases_key}[{i}].grip"), p.grip.to_string(), "must be in [0, 1]"));
            }
            for (k, v) in p.position_mm.iter().chain(&p.rotation_deg).enumerate() {
                if !v.is_finite() {
                    let key = if k < 3 {
                        format!("{phases_key}[{i}].position_mm[{k}]")
                    } else {
                        format!("{phases_key}[{i}].rotation_deg[{}]", k - 3)
                    };
                    return Err(bad(key, v.to_string(), "must be finite"));
                }
            }
            starts.push(t);
            t += p.duration;
        }
        if let Some(ti) = &script.tissue {
            if !(ti.surface_depth_mm.is_finite() && ti.surface_depth_mm > 0.0) {
                return Err(bad(
                    "tissue.surface_depth_mm".into(),
                    ti.surface_depth_mm.to_string(),
                    "must be finite and positive: the tip starts outside the tissue",
                ));
            }
            if let Some(d) = ti.inclusion_depth_mm
                && !(d.is_finite() && d >= 0.0)
            {
                return Err(bad("tissue.inclusion_depth_mm".into(), d.to_string(), "must be finite and not negative"));
            }
            for (k, v) in ti.inclusion_offset_mm.iter().enumerate() {
                if !v.is_finite() {
                    return Err(bad(format!("tissue.inclusion_offset_mm[{k}]"), v.to_string(), "must be finite"));
                }
            }
        }
        Ok(Self {
            name: script.scenario.name.clone(),
            description: script.scenario.description.clone(),
            motion: Motion::Script(script, starts),
        })
    }

    /// A built-in scenario by name.
    pub fn built_in(name: &str) -> Option<Self> {
        BUILT_IN.iter().find(|(n, _)| *n == name).map(|(n, text)| {
            Self::from_script_str(text, &format!("<built-in {n}>")).expect("built-in scenarios are valid")
        })
    }

    /// A recording mapped onto the master. The grip is the recorded gripper angle scaled between
    /// the recording's widest (open, 0) and narrowest (closed, 1) angles.
    pub fn from_recording(name: &str, frames: &[Frame], mapping: ReplayMapping) -> Self {
        let g = |f: &Frame| f.master[mapping.hand as usize].gripper;
        let (lo, hi) = frames.iter().fold((f64::MAX, f64::MIN), |(l, h), f| (l.min(g(f)), h.max(g(f))));
        let span = (hi - lo).max(1e-9);
        Self {
            name: name.into(),
            description: format!("recorded surgeon motion ({:?} hand), {} frames", mapping.hand, frames.len()),
            motion: Motion::Replay {
                poses: frames.iter().map(|f| mapping.handle_pose(f)).collect(),
                grips: frames.iter().map(|f| (hi - g(f)) / span).collect(),
                rate_hz: jigsaws::RATE_HZ,
                mapping,
            },
        }
    }

    /// Reads a scenario file: `.txt` is a JIGSAWS recording (mapped by `mapping`, or fitted to
    /// `master` when `None`), anything else a TOML script.
    pub fn from_file(
        path: &Path,
        hand: jigsaws::Hand,
        mapping: Option<ReplayMapping>,
        master: &fulcrum_kinematics::MasterModel,
    ) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Io { path: path.display().to_string(), source })?;
        let origin = path.display().to_string();
        if path.extension().is_some_and(|e| e == "txt") {
            let frames = jigsaws::parse(&text, &origin)?;
            let mapping = mapping.unwrap_or_else(|| ReplayMapping::fit(&frames, hand, master, REPLAY_REACH));
            let name = path.file_stem().map_or(origin.clone(), |s| s.to_string_lossy().into_owned());
            Ok(Self::from_recording(&name, &frames, mapping))
        } else {
            Self::from_script_str(&text, &origin)
        }
    }

    /// A built-in name or a file.
    pub fn resolve(
        spec: &str,
        hand: jigsaws::Hand,
        mapping: Option<ReplayMapping>,
        master: &fulcrum_kinematics::MasterModel,
    ) -> Result<Self, ScenarioError> {
        if let Some(s) = Self::built_in(spec) {
            return Ok(s);
        }
        if BUILT_IN_TWO_HANDED.iter().any(|(n, _)| *n == spec) {
            return Err(ScenarioError::TwoHanded(format!("<built-in {spec}>")));
        }
        let path = Path::new(spec);
        if path.exists() {
            return Self::from_file(path, hand, mapping, master);
        }
        Err(ScenarioError::Unknown(spec.into()))
    }

    /// The tissue the motion works on, if the scenario places one.
    pub fn tissue(&self) -> Option<ScenarioTissue> {
        match &self.motion {
            Motion::Script(s, _) => s.tissue,
            Motion::Replay { .. } => None,
        }
    }

    /// Length of the motion (s).
    pub fn duration(&self) -> f64 {
        match &self.motion {
            Motion::Script(s, starts) => {
                starts.last().copied().unwrap_or(0.0) + s.phases.last().map_or(0.0, |p| p.duration)
            }
            Motion::Replay { poses, rate_hz, .. } => (poses.len().max(1) - 1) as f64 / rate_hz,
        }
    }

    /// The phase names (scripts) for reports.
    pub fn phases(&self) -> Vec<(String, String, f64, f64)> {
        match &self.motion {
            Motion::Script(s, starts) => {
                s.phases.iter().zip(starts).map(|(p, t)| (p.name.clone(), p.what.clone(), *t, p.duration)).collect()
            }
            Motion::Replay { .. } => vec![],
        }
    }

    /// When the phase named `name` starts (s from the motion's start); an error that names the
    /// scenario and the phase where it has none (a recording has no phases).
    pub fn phase_start(&self, name: &str) -> Result<f64, String> {
        let start = match &self.motion {
            Motion::Script(s, starts) => s.phases.iter().zip(starts).find(|(p, _)| p.name == name).map(|(_, t)| *t),
            Motion::Replay { .. } => None,
        };
        start.ok_or_else(|| format!("scenario `{}` has no phase `{name}`", self.name))
    }

    /// Where the handle starts.
    pub fn start_pose(&self, home: &Se3) -> Se3 {
        match &self.motion {
            Motion::Script(..) => *home,
            Motion::Replay { poses, .. } => poses.first().copied().unwrap_or(*home),
        }
    }

    /// The hand at time `t` (s) from the start of the motion; scripts move from `home`. Past the
    /// end, the hand holds the last pose.
    pub fn sample(&self, home: &Se3, t: f64) -> HandSample {
        match &self.motion {
            Motion::Script(script, starts) => sample_script(script, starts, home, t),
            Motion::Replay { poses, grips, rate_hz, .. } => sample_replay(poses, grips, *rate_hz, t),
        }
    }
}

/// The handle reach a fitted replay is scaled to (m): the master's comfortable range about its
/// home position.
pub const REPLAY_REACH: f64 = 0.06;

/// Minimum-jerk profile: `s(u) = 10u^3 - 15u^4 + 6u^5` and its derivative in `u`.
#[inline]
pub(crate) fn min_jerk(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    (u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - u) * (1.0 - u))
}

fn phase_rotation(p: &Phase) -> Vector3<f64> {
    Vector3::from(p.rotation_deg.map(f64::to_radians))
}

/// `[x, y, z]` angles as intrinsic rotations in the order yaw, pitch, roll:
/// `R = rot_z(z) rot_x(x) rot_y(y)`, so the roll turns about the stylus as it points after the
/// yaw and the pitch, as a surgeon rolls an instrument.
fn euler(a: &Vector3<f64>) -> Matrix3<f64> {
    rot_z(a.z) * rot_x(a.x) * rot_y(a.y)
}

fn sample_script(script: &Script, starts: &[f64], home: &Se3, t: f64) -> HandSample {
    let n = script.phases.len();
    let i = starts.partition_point(|s| *s <= t).saturating_sub(1).min(n - 1);
    let p = &script.phases[i];
    let (from_p, from_r, from_g) = if i == 0 {
        (Vector3::zeros(), Vector3::zeros(), 0.0)
    } else {
        let q = &script.phases[i - 1];
        (Vector3::from(q.position_mm) * 1e-3, phase_rotation(q), q.grip)
    };
    let (to_p, to_r) = (Vector3::from(p.position_mm) * 1e-3, phase_rotation(p));
    let (s, ds) = min_jerk((t - starts[i]) / p.duration);
    let rate = ds / p.duration;
    let at = |s: f64| {
        let r = home.r * euler(&(from_r + (to_r - from_r) * s));
        Se3::new(r, home.p + from_p + (to_p - from_p) * s)
    };
    let pose = at(s);
    // Angular velocity from a small step along the profile.
    let h = 1e-6;
    let w = if rate != 0.0 { log3(&(at(s + h).r * pose.r.transpose())) / h * rate } else { Vector3::zeros() };
    HandSample {
        pose,
        velocity: (to_p - from_p) * rate,
        angular_velocity: w,
        grip: (from_g + (p.grip - from_g) * s).clamp(0.0, 1.0),
        engaged: p.engaged,
        phase: i,
    }
}

fn sample_replay(poses: &[Se3], grips: &[f64], rate_hz: f64, t: f64) -> HandSample {
    let n = poses.len();
    let x = (t * rate_hz).clamp(0.0, (n - 1) as f64);
    let k = (x.floor() as usize).min(n.saturating_sub(2));
    let u = x - k as f64;
    let (a, b) = (&poses[k], &poses[(k + 1).min(n - 1)]);
    let w = log3(&(a.r.transpose() * b.r));
    let r = if w.norm() > 0.0 { a.r * exp3(&(w / w.norm()), w.norm() * u) } else { a.r };
    let moving = t * rate_hz < (n - 1) as f64;
    HandSample {
        pose: Se3::new(r, a.p + (b.p - a.p) * u),
        velocity: if moving { (b.p - a.p) * rate_hz } else { Vector3::zeros() },
        angular_velocity: if moving { a.r * w * rate_hz } else { Vector3::zeros() },
        grip: grips[k] + (grips[(k + 1).min(n - 1)] - grips[k]) * u,
        engaged: true,
        phase: k,
    }
}
