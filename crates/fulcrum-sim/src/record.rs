//! Recording a run as MCAP (<https://mcap.dev>), one message per topic per servo cycle, JSON
//! encoded with a JSON Schema on every channel so that standard MCAP tools (the `mcap` CLI,
//! Foxglove, the Python `mcap` reader) open it.
//!
//! Topics follow CRTK's names: `/master/measured_js`, `/master/measured_cp`, `/slave/setpoint_js`,
//! `/slave/setpoint_cp`, `/slave/measured_js` (the compensated sensors), `/slave/measured_cp`,
//! `/slave/servo_jf` (the actuator commands: V or Pa), `/slave/operating_state`, and
//! `/slave/actual_js`, the simulation's true joints, which a real robot does not have, and
//! `/safety/events` when the safety system runs. Every [`SCENE_EVERY`] cycles (30 Hz) the robot in
//! 3D: `/tf` (`foxglove.FrameTransforms`: `tool` and `setpoint` in `fulcrum`, `handle` in
//! `master_base`) and `/scene` (`foxglove.SceneUpdate`: the gross stage, shaft and jaws, the trocar
//! and the setpoint's tip, in `fulcrum`), so that Foxglove's 3D panel shows the robot moving. A run with force feedback adds, every cycle,
//! `/master/measured_cv` (the handle's twist, master base frame, about the handle point),
//! `/master/servo_cf` (the wrench the master applies to the hand, same frame and point),
//! `/slave/measured_cv` (the tool tip's twist, fulcrum frame) and `/slave/measured_cf` (the
//! wrench the tissue applies to the tool, fulcrum frame, about the tip), in the layout of ROS
//! `geometry_msgs/TwistStamped` and `WrenchStamped` (SI units). From the first cycle the tool
//! touches tissue, every cycle: `/slave/tactile` (`fulcrum.TactileArray`, the tactile array's
//! pressures) and `/master/tactile_display` (`foxglove.RawImage`, the console's display of the
//! array the last feedback carried). Poses use
//! the well-known `foxglove.PoseInFrame` schema, events `foxglove.Log`; joint states mirror the
//! fields of ROS `sensor_msgs/JointState`.
//!
//! The writer compresses chunks with zstd on the calling thread and stamps messages with
//! simulated time only, so the same run gives the same bytes.

use crate::log_writer::LogWriter;
pub use crate::log_writer::QueueFull;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

use fulcrum_kinematics::master::MASTER_JOINT_NAMES;
use fulcrum_kinematics::se3::Se3;
use mcap::records::MessageHeader;
use nalgebra::{Rotation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::workstation::{TimedEvent, Workstation, WorkstationState};
use fulcrum_control::SERVO_JOINTS;

/// Why recording or reading a log failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The MCAP library refused.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A message could not be encoded or decoded.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// File access.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The log lacks what is asked of it.
    #[error("{0}")]
    Content(String),
}

const TIME: &str =
    r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0}}}"#;

fn pose_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PoseInFrame","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{{"type":"object","properties":{{"position":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}}}}}},"orientation":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}},"w":{{"type":"number"}}}}}}}}}}}}}}"#
    )
}

fn joint_state_schema() -> String {
    format!(
        r#"{{"title":"fulcrum.JointState","description":"the fields of ROS sensor_msgs/JointState; SI units (m, rad; effort in V or Pa for actuator commands)","type":"object","properties":{{"header":{{"type":"object","properties":{{"stamp":{TIME},"frame_id":{{"type":"string"}}}}}},"name":{{"type":"array","items":{{"type":"string"}}}},"position":{{"type":"array","items":{{"type":"number"}}}},"velocity":{{"type":"array","items":{{"type":"number"}}}},"effort":{{"type":"array","items":{{"type":"number"}}}}}}}}"#
    )
}

fn state_schema() -> String {
    format!(
        r#"{{"title":"fulcrum.OperatingState","description":"CRTK operating state","type":"object","properties":{{"stamp":{TIME},"state":{{"type":"string","enum":["DISABLED","ENABLED","PAUSED","FAULT"]}},"is_homed":{{"type":"boolean"}},"is_busy":{{"type":"boolean"}},"teleop_engaged":{{"type":"boolean"}},"setpoint_clamped":{{"type":"boolean"}}}}}}"#
    )
}

/// The schema of `fulcrum.<kind>`, the fields of `geometry_msgs/<kind>Stamped`: a header and
/// `field`, which holds the two vectors `parts`.
fn vector_schema(kind: &str, field: &str, parts: [&str; 2], units: &str) -> String {
    let xyz = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
    format!(
        r#"{{"title":"fulcrum.{kind}","description":"the fields of ROS geometry_msgs/{kind}Stamped; {units}","type":"object","properties":{{"header":{{"type":"object","properties":{{"stamp":{TIME},"frame_id":{{"type":"string"}}}}}},"{field}":{{"type":"object","properties":{{"{}":{xyz},"{}":{xyz}}}}}}}}}"#,
        parts[0], parts[1]
    )
}

#[derive(Serialize)]
struct TwistMsg<'a> {
    header: Header<'a>,
    twist: TwistBody,
}

#[derive(Serialize)]
struct TwistBody {
    linear: Vector,
    angular: Vector,
}

#[derive(Serialize)]
struct WrenchMsg<'a> {
    header: Header<'a>,
    wrench: WrenchBody,
}

#[derive(Serialize)]
struct WrenchBody {
    force: Vector,
    torque: Vector,
}

fn xyz(v: &[f64]) -> Vector {
    Vector { x: v[0], y: v[1], z: v[2] }
}

/// `fulcrum.TactileArray`: the tactile array's pressures, row by row.
fn tactile_schema() -> String {
    format!(
        r#"{{"title":"fulcrum.TactileArray","description":"the tactile array at the jaws' tip (docs/plant.md): rows along v, columns along u of the tissue's plane; pressure in Pa, row by row; force the array's total in N","type":"object","properties":{{"header":{{"type":"object","properties":{{"stamp":{TIME},"frame_id":{{"type":"string"}}}}}},"rows":{{"type":"integer"}},"cols":{{"type":"integer"}},"pitch":{{"type":"number","description":"m between taxels"}},"pressure":{{"type":"array","items":{{"type":"number"}}}},"force":{{"type":"number"}}}}}}"#
    )
}

/// `foxglove.RawImage`, as Foxglove's image panel shows it.
fn raw_image_schema() -> String {
    format!(
        r#"{{"title":"foxglove.RawImage","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"width":{{"type":"integer"}},"height":{{"type":"integer"}},"encoding":{{"type":"string"}},"step":{{"type":"integer"}},"data":{{"type":"string","contentEncoding":"base64"}}}}}}"#
    )
}

#[derive(Serialize)]
struct TactileMsg<'a> {
    header: Header<'a>,
    rows: usize,
    cols: usize,
    pitch: f64,
    pressure: &'a [f64],
    force: f64,
}

#[derive(Serialize)]
struct RawImageMsg<'a> {
    timestamp: Time,
    frame_id: &'a str,
    width: usize,
    height: usize,
    encoding: &'a str,
    step: usize,
    data: String,
}

/// The console's tactile display as an image: one pixel a taxel, its pressure in kPa as a
/// little-endian 32-bit float (`32FC1`), row by row.
fn tactile_image(t: Time, pressures: &[f64]) -> RawImageMsg<'static> {
    use base64::Engine as _;
    let side = fulcrum_plant::tactile::SIDE;
    let bytes: Vec<u8> = pressures.iter().flat_map(|p| ((p / 1e3) as f32).to_le_bytes()).collect();
    RawImageMsg {
        timestamp: t,
        frame_id: "tactile_display",
        width: side,
        height: side,
        encoding: "32FC1",
        step: 4 * side,
        data: base64::engine::general_purpose::STANDARD.encode(bytes),
    }
}

fn log_schema() -> String {
    format!(
        r#"{{"title":"foxglove.Log","type":"object","properties":{{"timestamp":{TIME},"level":{{"type":"integer","description":"1 debug, 2 info, 3 warning, 4 error, 5 fatal"}},"message":{{"type":"string"}},"name":{{"type":"string"}},"file":{{"type":"string"}},"line":{{"type":"integer"}}}}}}"#
    )
}

fn frame_transforms_schema() -> String {
    let vec = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
    let quat = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;
    format!(
        r#"{{"title":"foxglove.FrameTransforms","type":"object","properties":{{"transforms":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{vec},"rotation":{quat}}}}}}}}}}}"#
    )
}

fn scene_update_schema() -> String {
    let vec = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
    let pose = format!(r#"{{"type":"object","properties":{{"position":{vec},"orientation":{{"type":"object"}}}}}}"#);
    let color = r#"{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"#;
    let line = format!(
        r#"{{"type":"object","properties":{{"type":{{"type":"integer","description":"0 line strip, 1 line loop, 2 line list"}},"pose":{pose},"thickness":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"points":{{"type":"array","items":{vec}}},"color":{color},"colors":{{"type":"array"}},"indices":{{"type":"array"}}}}}}"#
    );
    let sphere = format!(r#"{{"type":"object","properties":{{"pose":{pose},"size":{vec},"color":{color}}}}}"#);
    let list = r#"{"type":"array"}"#;
    format!(
        r#"{{"title":"foxglove.SceneUpdate","type":"object","properties":{{"deletions":{list},"entities":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"metadata":{list},"arrows":{list},"cubes":{list},"spheres":{{"type":"array","items":{sphere}}},"cylinders":{list},"lines":{{"type":"array","items":{line}}},"triangles":{list},"texts":{list},"models":{list}}}}}}}}}}}"#
    )
}

/// Servo cycles between two messages of the 3D scene (`/tf`, `/scene`): 30 Hz at the 1 ms servo
/// period, a viewer's rate.
pub const SCENE_EVERY: u64 = 33;

/// One transform of `foxglove.FrameTransforms`: the child frame's pose in the parent's.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FrameTransform {
    /// When.
    pub timestamp: Time,
    /// The parent frame.
    pub parent_frame_id: String,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent (m).
    pub translation: Vector,
    /// The child's orientation in the parent.
    pub rotation: Quaternion,
}

/// `foxglove.FrameTransforms`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FrameTransforms {
    /// The transforms.
    pub transforms: Vec<FrameTransform>,
}

/// `x y z` (m).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Vector {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// A unit quaternion `x y z w`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// A pose, `foxglove.Pose`: of `/slave/measured_cp` and the others, and of the scene's primitives.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Pose {
    /// Position (m).
    pub position: Vector,
    /// Orientation.
    pub orientation: Quaternion,
}

/// An RGBA colour, each in `[0, 1]`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity.
    pub a: f64,
}

/// `foxglove.LinePrimitive`, as a line list: each pair of points a segment.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LinePrimitive {
    /// 2: a line list.
    #[serde(rename = "type")]
    pub kind: u8,
    /// Where the points are given.
    pub pose: Pose,
    /// Thickness (m).
    pub thickness: f64,
    /// Whether the thickness is in pixels.
    pub scale_invariant: bool,
    /// The points (m).
    pub points: Vec<Vector>,
    /// Colour.
    pub color: Color,
    /// Per-point colours (none).
    pub colors: Vec<Color>,
    /// Indices into the points (none: in order).
    pub indices: Vec<u32>,
}

/// `foxglove.SpherePrimitive`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SpherePrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Diameters along x, y, z (m).
    pub size: Vector,
    /// Colour.
    pub color: Color,
}

/// `foxglove.SceneEntity`, with the primitives this log draws.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SceneEntity {
    /// When.
    pub timestamp: Time,
    /// The frame its primitives are in.
    pub frame_id: String,
    /// Its id: a later entity of the same id replaces it.
    pub id: String,
    /// How long it lasts (zero: until replaced).
    pub lifetime: Time,
    /// Whether it moves with its frame after it is drawn.
    pub frame_locked: bool,
    /// Key-value metadata (none).
    pub metadata: Vec<serde_json::Value>,
    /// Arrows (none).
    pub arrows: Vec<serde_json::Value>,
    /// Cubes (none).
    pub cubes: Vec<serde_json::Value>,
    /// Spheres.
    pub spheres: Vec<SpherePrimitive>,
    /// Cylinders (none).
    pub cylinders: Vec<serde_json::Value>,
    /// Line lists.
    pub lines: Vec<LinePrimitive>,
    /// Triangles (none).
    pub triangles: Vec<serde_json::Value>,
    /// Texts (none).
    pub texts: Vec<serde_json::Value>,
    /// Models (none).
    pub models: Vec<serde_json::Value>,
}

/// `foxglove.SceneUpdate`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SceneUpdate {
    /// Deletions (none).
    pub deletions: Vec<serde_json::Value>,
    /// The entities.
    pub entities: Vec<SceneEntity>,
}

fn vector(v: &nalgebra::Vector3<f64>) -> Vector {
    Vector { x: v.x, y: v.y, z: v.z }
}

fn quaternion(g: &Se3) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(g.r));
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

/// The frames of one arm's 3D scene, under `prefix` (`""` or `arm1/`): the fulcrum frame F
/// (`fulcrum`) with the measured tool (`tool`, the slave's `measured_cp`) and its setpoint
/// (`setpoint`) in it; the master's base (`master_base`) with its handle (`handle`). A setup's arm
/// is `placed` by its port `g_pf` (its `fulcrum` in `patient`) and its master's base `g_cb` (in
/// `console`).
pub fn scene_transforms(prefix: &str, t: Time, s: &WorkstationState, placed: Option<&(Se3, Se3)>) -> FrameTransforms {
    let tf = |parent: String, child: &str, g: &Se3| FrameTransform {
        timestamp: t,
        parent_frame_id: parent,
        child_frame_id: format!("{prefix}{child}"),
        translation: vector(&g.p),
        rotation: quaternion(g),
    };
    let mut transforms = vec![
        tf(format!("{prefix}fulcrum"), "tool", &s.slave.measured_cp),
        tf(format!("{prefix}fulcrum"), "setpoint", &s.slave.setpoint_cp),
        tf(format!("{prefix}master_base"), "handle", &s.master.master_cp),
    ];
    if let Some((g_pf, g_cb)) = placed {
        transforms.push(tf("patient".into(), "fulcrum", g_pf));
        transforms.push(tf("console".into(), "master_base", g_cb));
    }
    FrameTransforms { transforms }
}

/// One arm's 3D scene in its fulcrum frame: the gross stage's legs and arm, the instrument's
/// shaft and jaws at the measured pose (`SlaveModel::bodies`), the trocar at the fulcrum, and the
/// setpoint's gripper tip.
pub fn scene_update(prefix: &str, t: Time, ws: &Workstation, s: &WorkstationState) -> SceneUpdate {
    let slave = &ws.robot.slave;
    let b = slave.bodies(&s.slave.measured_cp);
    let here = Pose {
        position: Vector { x: 0.0, y: 0.0, z: 0.0 },
        orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
    };
    let line = |points: Vec<Vector>, thickness, color| LinePrimitive {
        kind: 2,
        pose: here,
        thickness,
        scale_invariant: false,
        points,
        color,
        colors: vec![],
        indices: vec![],
    };
    let sphere = |centre: &nalgebra::Vector3<f64>, diameter, color| SpherePrimitive {
        pose: Pose { position: vector(centre), ..here },
        size: Vector { x: diameter, y: diameter, z: diameter },
        color,
    };
    let grey = Color { r: 0.55, g: 0.58, b: 0.62, a: 1.0 };
    let steel = Color { r: 0.80, g: 0.82, b: 0.86, a: 1.0 };
    let jaws = Color { r: 0.95, g: 0.65, b: 0.15, a: 1.0 };
    let ghost = Color { r: 0.2, g: 0.8, b: 0.4, a: 0.6 };
    let trocar = Color { r: 0.3, g: 0.5, b: 0.9, a: 0.8 };
    let stage: Vec<Vector> = [b.arm, b.legs[0], b.legs[1]].iter().flat_map(|seg| seg.iter().map(vector)).collect();
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            timestamp: t,
            frame_id: format!("{prefix}fulcrum"),
            id: format!("{prefix}slave"),
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: vec![],
            arrows: vec![],
            cubes: vec![],
            spheres: vec![
                sphere(&nalgebra::Vector3::zeros(), 0.012, trocar),
                sphere(&slave.tip(&s.slave.setpoint_cp), 0.004, ghost),
            ],
            cylinders: vec![],
            lines: vec![
                line(stage, 0.006, grey),
                line(b.shaft.iter().map(vector).collect(), 0.010, steel),
                line(b.jaws.iter().map(vector).collect(), 0.006, jaws),
            ],
            triangles: vec![],
            texts: vec![],
            models: vec![],
        }],
    }
}

/// A timestamp as `{sec, nsec}`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Time {
    /// Seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u32,
}

impl Time {
    fn from_nanos(ns: u64) -> Self {
        Self { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Serialize)]
struct Header<'a> {
    stamp: Time,
    frame_id: &'a str,
}

#[derive(Serialize)]
struct JointStateMsg<'a> {
    header: Header<'a>,
    name: &'a [&'a str],
    position: &'a [f64],
    velocity: &'a [f64],
    effort: &'a [f64],
}

/// A joint state as read back from a log.
#[derive(Clone, Debug, Deserialize)]
pub struct JointStateRead {
    /// Joint names.
    pub name: Vec<String>,
    /// Positions; a value the log holds as `null` (JSON has no NaN: a failed sensor's reading is
    /// written so) reads as NaN.
    #[serde(deserialize_with = "nullable_f64s")]
    pub position: Vec<f64>,
    /// Efforts (the actuator commands of `/slave/servo_jf`: V or Pa), `null` as NaN.
    #[serde(default, deserialize_with = "nullable_f64s")]
    pub effort: Vec<f64>,
}

/// Numbers of which some may be `null`: `null` is NaN.
fn nullable_f64s<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v: Vec<Option<f64>> = Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

#[derive(Serialize)]
struct PoseMsg<'a> {
    timestamp: Time,
    frame_id: &'a str,
    pose: Pose,
}

#[derive(Serialize)]
struct StateMsg {
    stamp: Time,
    state: fulcrum_control::OperatingState,
    is_homed: bool,
    is_busy: bool,
    teleop_engaged: bool,
    setpoint_clamped: bool,
}

#[derive(Serialize)]
struct LogMsg<'a> {
    timestamp: Time,
    level: u8,
    message: &'a str,
    name: &'a str,
    file: &'a str,
    line: u32,
}

fn pose(g: &Se3) -> Pose {
    Pose { position: vector(&g.p), orientation: quaternion(g) }
}

/// Where each cycle goes: nowhere, or an MCAP file. Static dispatch: the run is generic over it.
pub trait Recorder {
    /// Records one servo cycle (after it ran) and the events it raised.
    fn record(&mut self, ws: &Workstation, s: &WorkstationState, events: &[TimedEvent]) -> Result<(), RecordError>;

    /// Records the safety system's events of the cycle.
    fn record_safety(&mut self, _events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        Ok(())
    }
}

/// Records nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoRecord;

impl Recorder for NoRecord {
    #[inline]
    fn record(&mut self, _: &Workstation, _: &WorkstationState, _: &[TimedEvent]) -> Result<(), RecordError> {
        Ok(())
    }
}

/// A recorder of several arms, each's cycles by its index ([`crate::bimanual`]).
pub trait ArmsRecorder {
    /// Records arm `k`'s cycle.
    fn record_arm(
        &mut self,
        k: usize,
        ws: &Workstation,
        s: &WorkstationState,
        events: &[TimedEvent],
    ) -> Result<(), RecordError>;
    /// Records arm `k`'s safety events.
    fn record_arm_safety(&mut self, k: usize, events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError>;
}

impl ArmsRecorder for NoRecord {
    fn record_arm(
        &mut self,
        _: usize,
        _: &Workstation,
        _: &WorkstationState,
        _: &[TimedEvent],
    ) -> Result<(), RecordError> {
        Ok(())
    }
    fn record_arm_safety(&mut self, _: usize, _: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        Ok(())
    }
}

impl<W: Write + Seek + Send + 'static> ArmsRecorder for McapRecorder<W> {
    fn record_arm(
        &mut self,
        k: usize,
        ws: &Workstation,
        s: &WorkstationState,
        events: &[TimedEvent],
    ) -> Result<(), RecordError> {
        self.arm(k).record(ws, s, events)
    }
    fn record_arm_safety(&mut self, k: usize, events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        self.arm(k).record_safety(events)
    }
}

/// The channels of a log.
#[derive(Clone, Copy, Debug)]
struct Channels {
    master_js: u16,
    master_cp: u16,
    setpoint_js: u16,
    setpoint_cp: u16,
    measured_js: u16,
    measured_cp: u16,
    actual_js: u16,
    servo_jf: u16,
    state: u16,
    events: u16,
    safety: u16,
    tf: u16,
    scene: u16,
}

/// The previous cycle's positions, for the velocities: cycle, actual, measured, master joints.
type Previous = (u64, [f64; 7], [f64; 7], [f64; 6]);

/// One arm's channels in a log, and what its velocities difference against.
struct ArmLog {
    /// The topics' prefix: empty for a one-arm log, `/arm1` in a setup's.
    prefix: String,
    ch: Channels,
    previous: Option<Previous>,
    /// The force feedback's channels (`/master/measured_cv`, `/master/servo_cf`,
    /// `/slave/measured_cv`, `/slave/measured_cf`), added at the first cycle of a run with it.
    ports: Option<[u16; 4]>,
    /// The tactile channels (`/slave/tactile`, `/master/tactile_display`), added at the first
    /// cycle in which either reads a pressure.
    tactile: Option<[u16; 2]>,
    /// The supervisory mode's channels (`/master/predicted_cp`, `/master/confirmed_cp`), added
    /// at the first cycle with a prediction.
    supervisory: Option<[u16; 2]>,
    /// Where the arm's frames sit in a setup's shared frames ([`McapRecorder::place_arm`]).
    placement: Option<(Se3, Se3)>,
    /// The 3D frames' prefix: empty for a one-arm log, `arm1/` in a setup's.
    frames: String,
}

/// An MCAP recorder: one arm's topics (`/master/...`, `/slave/...`, `/events`,
/// `/safety/events`), or, in a setup of several arms, each arm's under its own prefix
/// (`/arm1/slave/measured_js`).
pub struct McapRecorder<W: Write + Seek + Send + 'static> {
    /// The MCAP writer, on its own thread.
    writer: LogWriter<W>,
    arms: Vec<ArmLog>,
    sequence: u32,
    /// The twist and wrench schemas, added with the first force-feedback channels.
    port_schemas: Option<(u16, u16)>,
    /// The pose schema (`foxglove.PoseInFrame`).
    pose_schema: u16,
}

/// One arm's recorder in a log of several ([`McapRecorder::arm`]).
pub struct ArmRecorder<'a, W: Write + Seek + Send + 'static> {
    log: &'a mut McapRecorder<W>,
    arm: usize,
}

impl<W: Write + Seek + Send + 'static> McapRecorder<W> {
    /// Starts a log on `w`; `metadata` (robot, scenario, seed...) goes into a metadata record.
    pub fn new(w: W, metadata: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        Self::with_arms(w, metadata, &[""])
    }

    /// Starts a log of several arms, each's topics under `/NAME` (an empty name: no prefix).
    pub fn with_arms(w: W, metadata: &BTreeMap<String, String>, names: &[&str]) -> Result<Self, RecordError> {
        let opts = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("fulcrum ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0);
        let mut writer = opts.create(w)?;
        let none = BTreeMap::new();
        let pose_id = writer.add_schema("foxglove.PoseInFrame", "jsonschema", pose_schema().as_bytes())?;
        let js_id = writer.add_schema("fulcrum.JointState", "jsonschema", joint_state_schema().as_bytes())?;
        let st_id = writer.add_schema("fulcrum.OperatingState", "jsonschema", state_schema().as_bytes())?;
        let log_id = writer.add_schema("foxglove.Log", "jsonschema", log_schema().as_bytes())?;
        let tf_id =
            writer.add_schema("foxglove.FrameTransforms", "jsonschema", frame_transforms_schema().as_bytes())?;
        let scene_id = writer.add_schema("foxglove.SceneUpdate", "jsonschema", scene_update_schema().as_bytes())?;
        let mut arms = Vec::with_capacity(names.len());
        for name in names {
            let prefix = if name.is_empty() { String::new() } else { format!("/{name}") };
            let mut add = |schema, topic: &str| writer.add_channel(schema, &format!("{prefix}{topic}"), "json", &none);
            let ch = Channels {
                master_js: add(js_id, "/master/measured_js")?,
                master_cp: add(pose_id, "/master/measured_cp")?,
                setpoint_js: add(js_id, "/slave/setpoint_js")?,
                setpoint_cp: add(pose_id, "/slave/setpoint_cp")?,
                measured_js: add(js_id, "/slave/measured_js")?,
                measured_cp: add(pose_id, "/slave/measured_cp")?,
                actual_js: add(js_id, "/slave/actual_js")?,
                servo_jf: add(js_id, "/slave/servo_jf")?,
                state: add(st_id, "/slave/operating_state")?,
                events: add(log_id, "/events")?,
                safety: add(log_id, "/safety/events")?,
                tf: add(tf_id, "/tf")?,
                scene: add(scene_id, "/scene")?,
            };
            let frames = if name.is_empty() { String::new() } else { format!("{name}/") };
            arms.push(ArmLog {
                prefix,
                ch,
                previous: None,
                ports: None,
                tactile: None,
                supervisory: None,
                placement: None,
                frames,
            });
        }
        writer.write_metadata(&mcap::records::Metadata { name: "fulcrum.run".into(), metadata: metadata.clone() })?;
        let writer = LogWriter::spawn(writer, QueueFull::Wait)?;
        Ok(Self { writer, arms, sequence: 0, port_schemas: None, pose_schema: pose_id })
    }

    /// What the loop does when the writer's queue is full: wait (the default, a simulation's
    /// back-pressure) or drop the messages and count them (a real-time runner's:
    /// [`McapRecorder::dropped_messages`]).
    pub fn when_full(mut self, full: QueueFull) -> Self {
        self.writer.full = full;
        self
    }

    /// Messages the writer's full queue made the loop drop ([`QueueFull::Drop`]).
    pub fn dropped_messages(&self) -> u64 {
        self.writer.dropped()
    }

    /// Places arm `k`'s 3D frames in a setup's shared ones: its fulcrum frame at `g_pf` in the
    /// patient's (`patient`, the port), its master's base at `g_cb` in the console's (`console`).
    pub fn place_arm(&mut self, k: usize, g_pf: Se3, g_cb: Se3) {
        self.arms[k].placement = Some((g_pf, g_cb));
    }

    /// The recorder of arm `k` (in the order of [`McapRecorder::with_arms`]).
    pub fn arm(&mut self, k: usize) -> ArmRecorder<'_, W> {
        assert!(k < self.arms.len(), "arm {k} of a log of {}", self.arms.len());
        ArmRecorder { log: self, arm: k }
    }

    /// Arm `k`'s force feedback channels, added the first time.
    fn port_channels(&mut self, k: usize) -> Result<[u16; 4], RecordError> {
        if let Some(p) = self.arms[k].ports {
            return Ok(p);
        }
        let (schemas, prefix) = (self.port_schemas, self.arms[k].prefix.clone());
        // On the writer's thread, in order after every message put so far.
        let ((twist, wrench), p) = self.writer.call(move |w| -> Result<_, mcap::McapError> {
            let none = BTreeMap::new();
            let (twist, wrench) = match schemas {
                Some(s) => s,
                None => (
                    w.add_schema(
                        "fulcrum.Twist",
                        "jsonschema",
                        vector_schema("Twist", "twist", ["linear", "angular"], "m/s, rad/s").as_bytes(),
                    )?,
                    w.add_schema(
                        "fulcrum.Wrench",
                        "jsonschema",
                        vector_schema("Wrench", "wrench", ["force", "torque"], "N, N m").as_bytes(),
                    )?,
                ),
            };
            let p = [
                w.add_channel(twist, &format!("{prefix}/master/measured_cv"), "json", &none)?,
                w.add_channel(wrench, &format!("{prefix}/master/servo_cf"), "json", &none)?,
                w.add_channel(twist, &format!("{prefix}/slave/measured_cv"), "json", &none)?,
                w.add_channel(wrench, &format!("{prefix}/slave/measured_cf"), "json", &none)?,
            ];
            Ok(((twist, wrench), p))
        })??;
        self.port_schemas = Some((twist, wrench));
        self.arms[k].ports = Some(p);
        Ok(p)
    }

    /// Arm `k`'s tactile channels, added the first time (with their schemas, once).
    fn tactile_channels(&mut self, k: usize) -> Result<[u16; 2], RecordError> {
        if let Some(c) = self.arms[k].tactile {
            return Ok(c);
        }
        let prefix = self.arms[k].prefix.clone();
        let c = self.writer.call(move |w| -> Result<_, mcap::McapError> {
            let none = BTreeMap::new();
            let array = w.add_schema("fulcrum.TactileArray", "jsonschema", tactile_schema().as_bytes())?;
            let image = w.add_schema("foxglove.RawImage", "jsonschema", raw_image_schema().as_bytes())?;
            Ok([
                w.add_channel(array, &format!("{prefix}/slave/tactile"), "json", &none)?,
                w.add_channel(image, &format!("{prefix}/master/tactile_display"), "json", &none)?,
            ])
        })??;
        self.arms[k].tactile = Some(c);
        Ok(c)
    }

    /// Arm `k`'s supervisory channels, added the first time.
    fn supervisory_channels(&mut self, k: usize) -> Result<[u16; 2], RecordError> {
        if let Some(c) = self.arms[k].supervisory {
            return Ok(c);
        }
        let (prefix, pose) = (self.arms[k].prefix.clone(), self.pose_schema);
        let c = self.writer.call(move |w| -> Result<_, mcap::McapError> {
            let none = BTreeMap::new();
            Ok([
                w.add_channel(pose, &format!("{prefix}/master/predicted_cp"), "json", &none)?,
                w.add_channel(pose, &format!("{prefix}/master/confirmed_cp"), "json", &none)?,
            ])
        })??;
        self.arms[k].supervisory = Some(c);
        Ok(c)
    }

    fn put<T: Serialize>(&mut self, channel_id: u16, ns: u64, msg: &T) -> Result<(), RecordError> {
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.writer.put(header, |buf| Ok(serde_json::to_writer(buf, msg)?))
    }

    /// Writes every message, the summary and the index, and returns the underlying writer.
    pub fn finish(self) -> Result<W, RecordError> {
        let mut w = self.writer.finish()?;
        w.finish()?;
        Ok(w.into_inner())
    }
}

fn joint_state<'a>(
    ns: u64,
    frame_id: &'a str,
    name: &'a [&'a str],
    position: &'a [f64],
    velocity: &'a [f64],
    effort: &'a [f64],
) -> JointStateMsg<'a> {
    JointStateMsg { header: Header { stamp: Time::from_nanos(ns), frame_id }, name, position, velocity, effort }
}

impl<W: Write + Seek + Send + 'static> Recorder for McapRecorder<W> {
    fn record_safety(&mut self, events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        self.arm(0).record_safety(events)
    }

    fn record(&mut self, ws: &Workstation, s: &WorkstationState, events: &[TimedEvent]) -> Result<(), RecordError> {
        self.arm(0).record(ws, s, events)
    }
}

impl<W: Write + Seek + Send + 'static> Recorder for ArmRecorder<'_, W> {
    fn record_safety(&mut self, events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        let channel = self.log.arms[self.arm].ch.safety;
        for e in events {
            let ns = (e.time_s * 1e9).round() as u64;
            let message = serde_json::to_string(e)?;
            let level = match e.response {
                fulcrum_safety::Response::Stop => 5,
                fulcrum_safety::Response::Pause => 4,
                _ => 3,
            };
            let log = LogMsg {
                timestamp: Time::from_nanos(ns),
                level,
                message: &message,
                name: "safety monitor",
                file: "",
                line: 0,
            };
            self.log.put(channel, ns, &log)?;
        }
        Ok(())
    }

    fn record(&mut self, ws: &Workstation, s: &WorkstationState, events: &[TimedEvent]) -> Result<(), RecordError> {
        // Stamped at the end of the cycle's sample instant: cycle k's readings are at k dt.
        let cycle = s.cycle.saturating_sub(1);
        let ns = (cycle as f64 * ws.dt * 1e9).round() as u64;
        let t = Time::from_nanos(ns);
        let actual = s.slave.actual;
        let master_q = s.master.device.q;
        let arm = self.arm;
        let log_ = &mut *self.log;
        // Velocities by difference with the previous cycle.
        let (va, vm, vq) = match log_.arms[arm].previous {
            Some((c, a, m, q)) if c + 1 == cycle => {
                let h = 1.0 / ws.dt;
                (
                    std::array::from_fn::<f64, 7, _>(|k| (actual[k] - a[k]) * h),
                    std::array::from_fn::<f64, 7, _>(|k| (s.slave.measured[k] - m[k]) * h),
                    std::array::from_fn::<f64, 6, _>(|k| (master_q[k] - q[k]) * h),
                )
            }
            _ => ([0.0; 7], [0.0; 7], [0.0; 6]),
        };
        log_.arms[arm].previous = Some((cycle, actual, s.slave.measured, master_q));
        let ch = log_.arms[arm].ch;
        log_.put(ch.master_js, ns, &joint_state(ns, "master", &MASTER_JOINT_NAMES, &master_q, &vq, &[]))?;
        log_.put(
            ch.master_cp,
            ns,
            &PoseMsg { timestamp: t, frame_id: "master_base", pose: pose(&s.master.master_cp) },
        )?;
        log_.put(ch.setpoint_js, ns, &joint_state(ns, "slave", &SERVO_JOINTS, &s.slave.setpoint, &[], &[]))?;
        log_.put(ch.setpoint_cp, ns, &PoseMsg { timestamp: t, frame_id: "fulcrum", pose: pose(&s.slave.setpoint_cp) })?;
        log_.put(ch.measured_js, ns, &joint_state(ns, "slave", &SERVO_JOINTS, &s.slave.measured, &vm, &[]))?;
        log_.put(ch.measured_cp, ns, &PoseMsg { timestamp: t, frame_id: "fulcrum", pose: pose(&s.slave.measured_cp) })?;
        log_.put(ch.actual_js, ns, &joint_state(ns, "slave", &SERVO_JOINTS, &actual, &va, &[]))?;
        log_.put(ch.servo_jf, ns, &joint_state(ns, "slave", &SERVO_JOINTS, &[], &[], &s.slave.command))?;
        if cycle.is_multiple_of(SCENE_EVERY) {
            let a = &log_.arms[arm];
            let (tf, scene) =
                (scene_transforms(&a.frames, t, s, a.placement.as_ref()), scene_update(&a.frames, t, ws, s));
            log_.put(ch.tf, ns, &tf)?;
            log_.put(ch.scene, ns, &scene)?;
        }
        let st = StateMsg {
            stamp: t,
            state: s.slave.machine.state,
            is_homed: s.slave.machine.is_homed,
            is_busy: s.slave.machine.is_busy,
            teleop_engaged: s.slave.machine.teleop_engaged,
            setpoint_clamped: s.slave.clamped,
        };
        log_.put(ch.state, ns, &st)?;
        if ws.control.force_feedback.on() {
            let [mcv, scf, scv, mcf] = log_.port_channels(arm)?;
            let header = |frame_id| Header { stamp: t, frame_id };
            let twist = |frame_id, v: &[f64; 6]| TwistMsg {
                header: header(frame_id),
                twist: TwistBody { linear: xyz(&v[..3]), angular: xyz(&v[3..]) },
            };
            let wrench = |frame_id, w: &[f64; 6]| WrenchMsg {
                header: header(frame_id),
                wrench: WrenchBody { force: xyz(&w[..3]), torque: xyz(&w[3..]) },
            };
            log_.put(mcv, ns, &twist("master_base", &s.master.measured_cv))?;
            log_.put(scf, ns, &wrench("master_base", &s.master.servo_cf))?;
            log_.put(scv, ns, &twist("fulcrum", &s.slave.measured_cv))?;
            log_.put(mcf, ns, &wrench("fulcrum", &s.slave.measured_cf))?;
        }
        if let (Some(predicted), Some(fb)) = (s.master.predicted_cp, &s.master.feedback) {
            let [p, c] = log_.supervisory_channels(arm)?;
            log_.put(p, ns, &PoseMsg { timestamp: t, frame_id: "fulcrum", pose: pose(&predicted) })?;
            log_.put(c, ns, &PoseMsg { timestamp: t, frame_id: "fulcrum", pose: pose(&fb.measured_cp) })?;
        }
        let touched = |p: &[f64]| p.iter().any(|x| *x != 0.0);
        if log_.arms[arm].tactile.is_some() || touched(&s.slave.tactile) || touched(&s.master.tactile_display) {
            let [array, display] = log_.tactile_channels(arm)?;
            let side = fulcrum_plant::tactile::SIDE;
            let pitch = ws.plant.description.tactile.pitch;
            let msg = TactileMsg {
                header: Header { stamp: t, frame_id: "tissue" },
                rows: side,
                cols: side,
                pitch,
                pressure: &s.slave.tactile,
                force: ws.plant.description.tactile.total(&s.slave.tactile),
            };
            log_.put(array, ns, &msg)?;
            log_.put(display, ns, &tactile_image(t, &s.master.tactile_display))?;
        }
        for e in events {
            let ens = (e.time_s * 1e9).round() as u64;
            let message = serde_json::to_string(&e.event)?;
            let level = match e.event {
                crate::workstation::Event::ClampStarted { .. }
                | crate::workstation::Event::EngageRefused { .. }
                | crate::workstation::Event::CommandRefused { .. } => 3,
                crate::workstation::Event::MeasuredPoseFailed { .. } => 4,
                _ => 2,
            };
            let log = LogMsg {
                timestamp: Time::from_nanos(ens),
                level,
                message: &message,
                name: "workstation",
                file: "",
                line: 0,
            };
            log_.put(ch.events, ens.max(ns), &log)?;
        }
        log_.sequence = log_.sequence.wrapping_add(1);
        Ok(())
    }
}

/// The metadata record of a simulated run's log: the robot's name, the scenario, the seed, and the
/// geometry that `fulcrum identify` checks a log against.
pub fn sim_metadata(
    robot: &fulcrum_kinematics::Robot,
    scenario: &crate::Scenario,
    seed: u64,
) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::from([
        ("robot".to_string(), robot.description.robot.name.clone()),
        ("scenario".to_string(), scenario.name.clone()),
        ("seed".to_string(), seed.to_string()),
    ]);
    meta.extend(crate::identify::geometry(&robot.description));
    meta
}

/// Whether a log was finished: it ends with its summary, footer and closing magic. A run that was
/// killed leaves a log without them, whose messages [`messages`] still reads up to the last
/// complete chunk.
pub fn is_complete(bytes: &[u8]) -> bool {
    bytes.len() >= 2 * mcap::MAGIC.len() && bytes.ends_with(mcap::MAGIC) && mcap::Summary::read(bytes).is_ok()
}

/// What to tell a reader of an unfinished log, or `None` for a finished one.
pub fn incomplete_note(bytes: &[u8]) -> Option<&'static str> {
    (!is_complete(bytes)).then_some(
        "the log ends without its summary (its run was killed or is still writing): read up to its last complete chunk",
    )
}

/// Every message of a log in file order. A log cut short (its writer killed in the middle of a
/// chunk: it lacks the closing magic) ends at the last chunk that is whole; in a finished log,
/// any damage is an error.
pub fn messages(bytes: &[u8]) -> Result<impl Iterator<Item = Result<mcap::Message<'_>, RecordError>>, RecordError> {
    let mut stream = mcap::MessageStream::new(bytes)?;
    let cut_short = !is_complete(bytes);
    let mut done = false;
    Ok(std::iter::from_fn(move || {
        if done {
            return None;
        }
        match stream.next()? {
            Ok(m) => Some(Ok(m)),
            Err(_) if cut_short => {
                done = true;
                None
            }
            Err(e) => {
                done = true;
                Some(Err(e.into()))
            }
        }
    }))
}

/// The run's metadata a log carries (the `fulcrum.run` record: robot, scenario, seed and the
/// geometry [`sim_metadata`] writes); empty when the log has none.
pub fn read_metadata(bytes: &[u8]) -> Result<BTreeMap<String, String>, RecordError> {
    for r in mcap::read::LinearReader::new(bytes)? {
        match r {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "fulcrum.run" => return Ok(m.metadata),
            Ok(_) => {}
            // The metadata is written before the first chunk; a log cut short has it or nothing.
            Err(_) if !is_complete(bytes) => break,
            Err(e) => return Err(e.into()),
        }
    }
    Ok(BTreeMap::new())
}

/// One field of a topic read back from a log, over its messages.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    /// Numbers, `width` per message (1 for a scalar), row-major; `null` (a failed sensor's NaN)
    /// and a missing value read as NaN.
    Numbers {
        /// Numbers per message; 0 for a scalar field.
        width: usize,
        /// The values, `max(width, 1)` per message.
        values: Vec<f64>,
    },
    /// Booleans, one per message (a missing one reads as false).
    Bools(Vec<bool>),
    /// Text, one per message.
    Text(Vec<Option<String>>),
    /// Anything else (arrays of text or of objects, fields whose shape changes between messages),
    /// as each message's JSON text.
    Json(Vec<Option<String>>),
}

/// A topic of a log: the log time of each message (s) and its fields by dotted name
/// (`header.stamp.sec`, `position`, `pose.orientation.w`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Topic {
    /// The message's log time (s).
    pub log_time: Vec<f64>,
    /// The fields.
    pub fields: BTreeMap<String, Column>,
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, serde_json::Value)>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, x, out);
            }
        }
        _ => out.push((prefix.to_string(), v.clone())),
    }
}

/// Every topic of a log whose messages are JSON, each field of a message a column: what a reader
/// in another language (`fulcrum.read_log` in Python) turns into arrays. Messages of other
/// encodings are refused, naming the topic.
pub fn read_topics(bytes: &[u8]) -> Result<BTreeMap<String, Topic>, RecordError> {
    use serde_json::Value;
    // Each topic's messages: log time and flattened fields.
    type Message = (u64, Vec<(String, Value)>);
    let mut messages: BTreeMap<String, Vec<Message>> = BTreeMap::new();
    for m in self::messages(bytes)? {
        let m = m?;
        if m.channel.message_encoding != "json" {
            return Err(RecordError::Content(format!(
                "topic {}: messages encoded as `{}`, only JSON is read",
                m.channel.topic, m.channel.message_encoding
            )));
        }
        let v: Value = serde_json::from_slice(&m.data)?;
        let mut fields = Vec::new();
        flatten("", &v, &mut fields);
        messages.entry(m.channel.topic.clone()).or_default().push((m.log_time, fields));
    }
    let mut topics = BTreeMap::new();
    for (name, mut msgs) in messages {
        msgs.sort_by_key(|(t, _)| *t);
        let n = msgs.len();
        let mut topic = Topic { log_time: msgs.iter().map(|(t, _)| *t as f64 * 1e-9).collect(), ..Default::default() };
        // Each field's values by message; a field a message lacks is None there.
        let mut by_key: BTreeMap<String, Vec<Option<Value>>> = BTreeMap::new();
        for (i, (_, fields)) in msgs.iter_mut().enumerate() {
            for (k, v) in fields.drain(..) {
                by_key.entry(k).or_insert_with(|| vec![None; n])[i] = Some(v);
            }
        }
        for (k, values) in by_key {
            topic.fields.insert(k, column(&values));
        }
        topics.insert(name, topic);
    }
    Ok(topics)
}

/// A field's column: numbers (of one width), booleans or text when every message agrees, else
/// JSON text.
fn column(values: &[Option<serde_json::Value>]) -> Column {
    use serde_json::Value;
    let number = |v: &Value| match v {
        Value::Number(x) => x.as_f64(),
        Value::Null => Some(f64::NAN),
        _ => None,
    };
    let first = values.iter().flatten().find(|v| !v.is_null());
    match first {
        Some(Value::Number(_)) | None if values.iter().flatten().all(|v| number(v).is_some()) => Column::Numbers {
            width: 0,
            values: values.iter().map(|v| v.as_ref().and_then(number).unwrap_or(f64::NAN)).collect(),
        },
        Some(Value::Array(a)) => {
            let width = a.len();
            let rows: Option<Vec<Vec<f64>>> = values
                .iter()
                .map(|v| match v {
                    Some(Value::Array(a)) if a.len() == width => a.iter().map(number).collect(),
                    None => Some(vec![f64::NAN; width]),
                    _ => None,
                })
                .collect();
            match rows {
                Some(rows) if width > 0 => Column::Numbers { width, values: rows.concat() },
                _ => json_column(values),
            }
        }
        Some(Value::Bool(_)) if values.iter().flatten().all(Value::is_boolean) => {
            Column::Bools(values.iter().map(|v| v.as_ref().and_then(Value::as_bool).unwrap_or(false)).collect())
        }
        Some(Value::String(_)) if values.iter().flatten().all(Value::is_string) => {
            Column::Text(values.iter().map(|v| v.as_ref().and_then(Value::as_str).map(str::to_string)).collect())
        }
        _ => json_column(values),
    }
}

fn json_column(values: &[Option<serde_json::Value>]) -> Column {
    Column::Json(values.iter().map(|v| v.as_ref().map(|v| v.to_string())).collect())
}

/// The tracking trace read back from a log: time, setpoint, measured and actual joints of every
/// cycle, and whether teleoperation was engaged.
pub fn read_tracking(bytes: &[u8]) -> Result<crate::metrics::Trace, RecordError> {
    read_arm_tracking(bytes, "")
}

/// The arms a log holds, by the prefix of their topics: `[""]` for a one-arm log, the arms'
/// names (`arm1`, `arm2`) for a setup's ([`McapRecorder::with_arms`]).
pub fn log_arms(bytes: &[u8]) -> Result<Vec<String>, RecordError> {
    let arm = |topic: &str| topic.strip_suffix("/slave/setpoint_js").map(|p| p.trim_start_matches('/').to_string());
    let mut arms = std::collections::BTreeSet::new();
    // The summary's channels where the log has one, else every message's.
    match mcap::Summary::read(bytes).ok().flatten() {
        Some(s) if is_complete(bytes) => arms.extend(s.channels.values().filter_map(|c| arm(&c.topic))),
        _ => {
            for m in messages(bytes)? {
                arms.extend(arm(&m?.channel.topic));
            }
        }
    }
    Ok(arms.into_iter().collect())
}

/// [`read_tracking`] of one arm of a setup's log, its topics under `/arm` (`""`: a one-arm log).
pub fn read_arm_tracking(bytes: &[u8], arm: &str) -> Result<crate::metrics::Trace, RecordError> {
    let prefix = if arm.is_empty() { String::new() } else { format!("/{arm}") };
    let topic = |name: &str| format!("{prefix}/slave/{name}");
    let names = [topic("setpoint_js"), topic("measured_js"), topic("actual_js"), topic("operating_state")];
    let mut setpoints: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut measured: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut actual: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut engaged: BTreeMap<u64, bool> = BTreeMap::new();
    for m in messages(bytes)? {
        let m = m?;
        let Some(k) = names.iter().position(|n| *n == m.channel.topic) else { continue };
        let joints = |into: &mut BTreeMap<u64, Vec<f64>>| -> Result<(), RecordError> {
            into.insert(m.log_time, serde_json::from_slice::<JointStateRead>(&m.data)?.position);
            Ok(())
        };
        match k {
            0 => joints(&mut setpoints)?,
            1 => joints(&mut measured)?,
            2 => joints(&mut actual)?,
            _ => {
                let v: serde_json::Value = serde_json::from_slice(&m.data)?;
                engaged.insert(m.log_time, v["teleop_engaged"].as_bool().unwrap_or(false));
            }
        }
    }
    for (name, messages) in names.iter().zip([&setpoints, &measured, &actual]) {
        if messages.is_empty() {
            return Err(RecordError::Content(format!("the log has no {name} messages")));
        }
    }
    let mut trace = crate::metrics::Trace::default();
    for (t, sp) in &setpoints {
        let (Some(m), Some(a), Some(&e)) = (measured.get(t), actual.get(t), engaged.get(t)) else { continue };
        if let Some(n) = [sp, m, a].iter().map(|v| v.len()).find(|&n| n != 7) {
            return Err(RecordError::Content(format!("a joint state at {t} ns has {n} positions, expected 7")));
        }
        let at = |v: &[f64]| std::array::from_fn(|k| v[k]);
        trace.push(*t as f64 * 1e-9, at(sp), at(m), at(a), e);
    }
    Ok(trace)
}

#[cfg(test)]
mod columns {
    use super::*;
    use serde_json::json;

    fn col(values: &[Option<serde_json::Value>]) -> Column {
        column(values)
    }

    #[test]
    fn a_log_reads_back_topic_by_topic() {
        let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
        let ws = Workstation::new(robot).unwrap();
        let s = crate::experiments::enabled_and_homed(&ws, 1);
        let meta = BTreeMap::from([("scenario".to_string(), "palpation".to_string())]);
        let mut rec = McapRecorder::new(std::io::Cursor::new(Vec::new()), &meta).unwrap();
        rec.record(&ws, &s, &[]).unwrap();
        let bytes = rec.finish().unwrap().into_inner();
        assert_eq!(read_metadata(&bytes).unwrap(), meta);
        let topics = read_topics(&bytes).unwrap();
        let js = &topics["/slave/measured_js"];
        assert_eq!(js.log_time.len(), 1);
        assert_eq!(js.fields["position"], Column::Numbers { width: 7, values: s.slave.measured.to_vec() });
        assert!(matches!(&topics["/slave/operating_state"].fields["is_homed"], Column::Bools(v) if v == &[true]));
        assert!(
            matches!(&topics["/slave/operating_state"].fields["state"], Column::Text(v) if v[0].as_deref() == Some("ENABLED"))
        );
    }

    #[test]
    fn each_field_becomes_the_column_its_messages_agree_on() {
        match col(&[Some(json!(1.5)), Some(json!(null)), None]) {
            Column::Numbers { width: 0, values } => {
                assert_eq!(values[0], 1.5);
                assert!(values[1].is_nan() && values[2].is_nan());
            }
            c => panic!("{c:?}"),
        }
        match col(&[Some(json!([1, 2])), Some(json!([3, null])), None]) {
            Column::Numbers { width: 2, values } => {
                assert_eq!(values[..3], [1.0, 2.0, 3.0]);
                assert!(values[3..].iter().all(|v| v.is_nan()));
            }
            c => panic!("{c:?}"),
        }
        assert!(matches!(col(&[Some(json!([1, 2])), Some(json!([3]))]), Column::Json(_)));
        assert_eq!(col(&[Some(json!(true)), None]), Column::Bools(vec![true, false]));
        assert_eq!(col(&[Some(json!("a")), None]), Column::Text(vec![Some("a".into()), None]));
        assert_eq!(
            col(&[Some(json!("a")), Some(json!(1))]),
            Column::Json(vec![Some("\"a\"".into()), Some("1".into())])
        );
        assert_eq!(col(&[Some(json!(["l0", "l1"]))]), Column::Json(vec![Some("[\"l0\",\"l1\"]".into())]));
    }
}
