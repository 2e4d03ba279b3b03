//! Recording a run as MCAP (<https://mcap.dev>), one message per topic per servo cycle, in
//! protobuf by MCAP's protobuf profile: every channel's schema is the file descriptor set of the
//! log's messages ([`crate::schemas`]), so that standard MCAP tools (the `mcap` CLI, Foxglove,
//! the Python `mcap` reader with `mcap-protobuf-support`) open it.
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
//! wrench the tissue applies to the tool, fulcrum frame, about the tip), as `fulcrum.TwistStamped`
//! and `fulcrum.WrenchStamped`, the fields of ROS `geometry_msgs/TwistStamped` and
//! `WrenchStamped` (SI units). From the first cycle the tool
//! touches tissue, every cycle: `/slave/tactile` (`fulcrum.TactileArray`, the tactile array's
//! pressures) and `/master/tactile_display` (`foxglove.RawImage`, the console's display of the
//! array the last feedback carried). Poses use
//! the well-known `foxglove.PoseInFrame` schema, events `foxglove.Log`; joint states
//! (`fulcrum.JointState`) mirror the fields of ROS `sensor_msgs/JointState`.
//!
//! The loop only encodes; a thread of its own compresses the chunks with zstd and writes them
//! (the crate's `log_writer`). Messages are stamped with simulated time only, so the same run gives
//! the same bytes. The readers ([`read_topics`], [`read_tracking`], [`read_joint_state`]) also read
//! the JSON-encoded logs of the project's earlier versions.

use crate::log_writer::LogWriter;
pub use crate::log_writer::QueueFull;
use crate::schemas::{foxglove as fg, fulcrum as fm, timestamp};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

use fulcrum_kinematics::master::MASTER_JOINT_NAMES;
use fulcrum_kinematics::se3::Se3;
use mcap::records::MessageHeader;
use nalgebra::{Rotation3, UnitQuaternion};
use serde::Deserialize;

use crate::workstation::{TimedEvent, Workstation, WorkstationState};
use fulcrum_control::SERVO_JOINTS;

pub use crate::schemas::foxglove::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
    Vector3 as Vector,
};
pub use prost_types::Timestamp as Time;

/// Why recording or reading a log failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The MCAP library refused.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A message (of an earlier version's JSON log) could not be encoded or decoded.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A protobuf message or schema could not be read.
    #[error("protobuf: {0}")]
    Protobuf(#[from] crate::schemas::SchemaError),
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

/// The message encoding of every channel this recorder writes.
const ENCODING: &str = "protobuf";

/// Servo cycles between two messages of the 3D scene (`/tf`, `/scene`): 30 Hz at the 1 ms servo
/// period, a viewer's rate.
pub const SCENE_EVERY: u64 = 33;

fn vector(v: &nalgebra::Vector3<f64>) -> Vector {
    Vector { x: v.x, y: v.y, z: v.z }
}

fn point(v: &nalgebra::Vector3<f64>) -> fg::Point3 {
    fg::Point3 { x: v.x, y: v.y, z: v.z }
}

fn xyz(v: &[f64]) -> Option<Vector> {
    Some(Vector { x: v[0], y: v[1], z: v[2] })
}

fn quaternion(g: &Se3) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(g.r));
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn pose(g: &Se3) -> Pose {
    Pose { position: Some(vector(&g.p)), orientation: Some(quaternion(g)) }
}

/// The frames of one arm's 3D scene, under `prefix` (`""` or `arm1/`): the fulcrum frame F
/// (`fulcrum`) with the measured tool (`tool`, the slave's `measured_cp`) and its setpoint
/// (`setpoint`) in it; the master's base (`master_base`) with its handle (`handle`). A setup's arm
/// is `placed` by its port `g_pf` (its `fulcrum` in `patient`) and its master's base `g_cb` (in
/// `console`).
pub fn scene_transforms(prefix: &str, t: Time, s: &WorkstationState, placed: Option<&(Se3, Se3)>) -> FrameTransforms {
    let tf = |parent: String, child: &str, g: &Se3| FrameTransform {
        timestamp: Some(t),
        parent_frame_id: parent,
        child_frame_id: format!("{prefix}{child}"),
        translation: Some(vector(&g.p)),
        rotation: Some(quaternion(g)),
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
        position: Some(Vector { x: 0.0, y: 0.0, z: 0.0 }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    };
    let line = |points: Vec<fg::Point3>, thickness, color| LinePrimitive {
        r#type: fg::line_primitive::Type::LineList as i32,
        pose: Some(here),
        thickness,
        scale_invariant: false,
        points,
        color: Some(color),
        colors: vec![],
        indices: vec![],
    };
    let sphere = |centre: &nalgebra::Vector3<f64>, diameter, color| SpherePrimitive {
        pose: Some(Pose { position: Some(vector(centre)), ..here }),
        size: Some(Vector { x: diameter, y: diameter, z: diameter }),
        color: Some(color),
    };
    let grey = Color { r: 0.55, g: 0.58, b: 0.62, a: 1.0 };
    let steel = Color { r: 0.80, g: 0.82, b: 0.86, a: 1.0 };
    let jaws = Color { r: 0.95, g: 0.65, b: 0.15, a: 1.0 };
    let ghost = Color { r: 0.2, g: 0.8, b: 0.4, a: 0.6 };
    let trocar = Color { r: 0.3, g: 0.5, b: 0.9, a: 0.8 };
    let stage: Vec<fg::Point3> = [b.arm, b.legs[0], b.legs[1]].iter().flat_map(|seg| seg.iter().map(point)).collect();
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            timestamp: Some(t),
            frame_id: format!("{prefix}fulcrum"),
            id: format!("{prefix}slave"),
            lifetime: Some(prost_types::Duration { seconds: 0, nanos: 0 }),
            frame_locked: false,
            spheres: vec![
                sphere(&nalgebra::Vector3::zeros(), 0.012, trocar),
                sphere(&slave.tip(&s.slave.setpoint_cp), 0.004, ghost),
            ],
            lines: vec![
                line(stage, 0.006, grey),
                line(b.shaft.iter().map(point).collect(), 0.010, steel),
                line(b.jaws.iter().map(point).collect(), 0.006, jaws),
            ],
            ..Default::default()
        }],
    }
}

/// A joint state as read back from a log.
#[derive(Clone, Debug, Deserialize)]
pub struct JointStateRead {
    /// Joint names.
    pub name: Vec<String>,
    /// Positions; a value an earlier version's JSON log holds as `null` (JSON has no NaN: a
    /// failed sensor's reading is written so) reads as NaN.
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

/// The messages an arm writes every cycle, kept from one cycle to the next so that filling them
/// allocates nothing: their names and frames are set once, their numbers every cycle.
#[derive(Clone, Debug)]
struct Scratch {
    /// A joint state of the master's joints.
    master_js: fm::JointState,
    /// A joint state of the slave's servo joints.
    slave_js: fm::JointState,
    /// A pose in `master_base` and one in `fulcrum`.
    poses: [fg::PoseInFrame; 2],
    state: fm::OperatingState,
    /// Twists and wrenches in `master_base` and in `fulcrum`.
    twists: [fm::TwistStamped; 2],
    wrenches: [fm::WrenchStamped; 2],
    tactile: fm::TactileArray,
    display: fg::RawImage,
}

impl Scratch {
    fn new() -> Self {
        let header = |frame: &str| Some(fm::Header { stamp: None, frame_id: frame.into() });
        let joint_state = |frame: &str, names: &[&str]| fm::JointState {
            header: header(frame),
            name: names.iter().map(|n| n.to_string()).collect(),
            ..Default::default()
        };
        let in_frame = |frame: &str| fg::PoseInFrame { frame_id: frame.into(), ..Default::default() };
        let twist = |frame: &str| fm::TwistStamped { header: header(frame), twist: None };
        let wrench = |frame: &str| fm::WrenchStamped { header: header(frame), wrench: None };
        let side = fulcrum_plant::tactile::SIDE;
        Self {
            master_js: joint_state("master", &MASTER_JOINT_NAMES),
            slave_js: joint_state("slave", &SERVO_JOINTS),
            poses: [in_frame("master_base"), in_frame("fulcrum")],
            state: fm::OperatingState::default(),
            twists: [twist("master_base"), twist("fulcrum")],
            wrenches: [wrench("master_base"), wrench("fulcrum")],
            tactile: fm::TactileArray {
                header: header("tissue"),
                rows: side as u32,
                cols: side as u32,
                ..Default::default()
            },
            display: fg::RawImage {
                frame_id: "tactile_display".into(),
                width: side as u32,
                height: side as u32,
                encoding: "32FC1".into(),
                step: 4 * side as u32,
                ..Default::default()
            },
        }
    }
}

/// Sets a joint state's stamp and numbers.
fn fill_joints(js: &mut fm::JointState, t: Time, position: &[f64], velocity: &[f64], effort: &[f64]) {
    stamp(&mut js.header, t);
    for (v, x) in [(&mut js.position, position), (&mut js.velocity, velocity), (&mut js.effort, effort)] {
        v.clear();
        v.extend_from_slice(x);
    }
}

/// Sets a header's stamp.
fn stamp(header: &mut Option<fm::Header>, t: Time) {
    if let Some(h) = header.as_mut() {
        h.stamp = Some(t);
    }
}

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
    scratch: Scratch,
}

/// The log's schemas: each a message of [`crate::schemas`], its data the file descriptor set.
#[derive(Clone, Copy, Debug)]
struct Schemas {
    pose: u16,
    joint_state: u16,
    state: u16,
    log: u16,
    tf: u16,
    scene: u16,
}

/// An MCAP recorder: one arm's topics (`/master/...`, `/slave/...`, `/events`,
/// `/safety/events`), or, in a setup of several arms, each arm's under its own prefix
/// (`/arm1/slave/measured_js`).
pub struct McapRecorder<W: Write + Seek + Send + 'static> {
    /// The MCAP writer, on its own thread.
    writer: Out<W>,
    arms: Vec<ArmLog>,
    /// The twist and wrench schemas, added with the first force-feedback channels.
    port_schemas: Option<(u16, u16)>,
    schemas: Schemas,
}

/// The writer and the messages' sequence number.
struct Out<W: Write + Seek + Send + 'static> {
    writer: LogWriter<W>,
    sequence: u32,
}

impl<W: Write + Seek + Send + 'static> Out<W> {
    fn put(&mut self, channel_id: u16, ns: u64, msg: &impl prost::Message) -> Result<(), RecordError> {
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.writer.put(header, |buf| msg.encode(buf).map_err(|e| RecordError::Content(format!("protobuf: {e}"))))
    }
}

/// One arm's recorder in a log of several ([`McapRecorder::arm`]).
pub struct ArmRecorder<'a, W: Write + Seek + Send + 'static> {
    log: &'a mut McapRecorder<W>,
    arm: usize,
}

/// Adds the schema of the message `name` of [`crate::schemas`].
fn add_schema<W: Write + Seek>(w: &mut mcap::Writer<W>, name: &str) -> Result<u16, mcap::McapError> {
    w.add_schema(name, "protobuf", crate::schemas::FILE_DESCRIPTOR_SET)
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
        let schemas = Schemas {
            pose: add_schema(&mut writer, "foxglove.PoseInFrame")?,
            joint_state: add_schema(&mut writer, "fulcrum.JointState")?,
            state: add_schema(&mut writer, "fulcrum.OperatingState")?,
            log: add_schema(&mut writer, "foxglove.Log")?,
            tf: add_schema(&mut writer, "foxglove.FrameTransforms")?,
            scene: add_schema(&mut writer, "foxglove.SceneUpdate")?,
        };
        let mut arms = Vec::with_capacity(names.len());
        for name in names {
            let prefix = if name.is_empty() { String::new() } else { format!("/{name}") };
            let mut add =
                |schema, topic: &str| writer.add_channel(schema, &format!("{prefix}{topic}"), ENCODING, &none);
            let ch = Channels {
                master_js: add(schemas.joint_state, "/master/measured_js")?,
                master_cp: add(schemas.pose, "/master/measured_cp")?,
                setpoint_js: add(schemas.joint_state, "/slave/setpoint_js")?,
                setpoint_cp: add(schemas.pose, "/slave/setpoint_cp")?,
                measured_js: add(schemas.joint_state, "/slave/measured_js")?,
                measured_cp: add(schemas.pose, "/slave/measured_cp")?,
                actual_js: add(schemas.joint_state, "/slave/actual_js")?,
                servo_jf: add(schemas.joint_state, "/slave/servo_jf")?,
                state: add(schemas.state, "/slave/operating_state")?,
                events: add(schemas.log, "/events")?,
                safety: add(schemas.log, "/safety/events")?,
                tf: add(schemas.tf, "/tf")?,
                scene: add(schemas.scene, "/scene")?,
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
                scratch: Scratch::new(),
            });
        }
        writer.write_metadata(&mcap::records::Metadata { name: "fulcrum.run".into(), metadata: metadata.clone() })?;
        let writer = LogWriter::spawn(writer, QueueFull::Wait)?;
        Ok(Self { writer: Out { writer, sequence: 0 }, arms, port_schemas: None, schemas })
    }

    /// What the loop does when the writer's queue is full: wait (the default, a simulation's
    /// back-pressure) or drop the messages and count them (a real-time runner's:
    /// [`McapRecorder::dropped_messages`]).
    pub fn when_full(mut self, full: QueueFull) -> Self {
        self.writer.writer.full = full;
        self
    }

    /// Messages the writer's full queue made the loop drop ([`QueueFull::Drop`]).
    pub fn dropped_messages(&self) -> u64 {
        self.writer.writer.dropped()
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
        let ((twist, wrench), p) = self.writer.writer.call(move |w| -> Result<_, mcap::McapError> {
            let none = BTreeMap::new();
            let (twist, wrench) = match schemas {
                Some(s) => s,
                None => (add_schema(w, "fulcrum.TwistStamped")?, add_schema(w, "fulcrum.WrenchStamped")?),
            };
            let p = [
                w.add_channel(twist, &format!("{prefix}/master/measured_cv"), ENCODING, &none)?,
                w.add_channel(wrench, &format!("{prefix}/master/servo_cf"), ENCODING, &none)?,
                w.add_channel(twist, &format!("{prefix}/slave/measured_cv"), ENCODING, &none)?,
                w.add_channel(wrench, &format!("{prefix}/slave/measured_cf"), ENCODING, &none)?,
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
        let c = self.writer.writer.call(move |w| -> Result<_, mcap::McapError> {
            let none = BTreeMap::new();
            let array = add_schema(w, "fulcrum.TactileArray")?;
            let image = add_schema(w, "foxglove.RawImage")?;
            Ok([
                w.add_channel(array, &format!("{prefix}/slave/tactile"), ENCODING, &none)?,
                w.add_channel(image, &format!("{prefix}/master/tactile_display"), ENCODING, &none)?,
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
        let (prefix, pose) = (self.arms[k].prefix.clone(), self.schemas.pose);
        let c = self.writer.writer.call(move |w| -> Result<_, mcap::McapError> {
            let none = BTreeMap::new();
            Ok([
                w.add_channel(pose, &format!("{prefix}/master/predicted_cp"), ENCODING, &none)?,
                w.add_channel(pose, &format!("{prefix}/master/confirmed_cp"), ENCODING, &none)?,
            ])
        })??;
        self.arms[k].supervisory = Some(c);
        Ok(c)
    }

    /// Writes every message, the summary and the index, and returns the underlying writer.
    pub fn finish(self) -> Result<W, RecordError> {
        let mut w = self.writer.writer.finish()?;
        w.finish()?;
        Ok(w.into_inner())
    }
}

impl<W: Write + Seek + Send + 'static> Recorder for McapRecorder<W> {
    fn record_safety(&mut self, events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        self.arm(0).record_safety(events)
    }

    fn record(&mut self, ws: &Workstation, s: &WorkstationState, events: &[TimedEvent]) -> Result<(), RecordError> {
        self.arm(0).record(ws, s, events)
    }
}

/// A `foxglove.Log` line.
fn log_line(ns: u64, level: fg::log::Level, message: String, name: &str) -> fg::Log {
    fg::Log {
        timestamp: Some(timestamp(ns)),
        level: level as i32,
        message,
        name: name.to_string(),
        file: String::new(),
        line: 0,
    }
}

impl<W: Write + Seek + Send + 'static> Recorder for ArmRecorder<'_, W> {
    fn record_safety(&mut self, events: &[fulcrum_safety::SafetyEvent]) -> Result<(), RecordError> {
        let channel = self.log.arms[self.arm].ch.safety;
        for e in events {
            let ns = (e.time_s * 1e9).round() as u64;
            let level = match e.response {
                fulcrum_safety::Response::Stop => fg::log::Level::Fatal,
                fulcrum_safety::Response::Pause => fg::log::Level::Error,
                _ => fg::log::Level::Warning,
            };
            self.log.writer.put(channel, ns, &log_line(ns, level, serde_json::to_string(e)?, "safety monitor"))?;
        }
        Ok(())
    }

    fn record(&mut self, ws: &Workstation, s: &WorkstationState, events: &[TimedEvent]) -> Result<(), RecordError> {
        // Stamped at the end of the cycle's sample instant: cycle k's readings are at k dt.
        let cycle = s.cycle.saturating_sub(1);
        let ns = (cycle as f64 * ws.dt * 1e9).round() as u64;
        let t = timestamp(ns);
        let actual = s.slave.actual;
        let master_q = s.master.device.q;
        let arm = self.arm;
        // The channels a run adds as it goes, before the arm's parts are borrowed.
        let ports = if ws.control.force_feedback.on() { Some(self.log.port_channels(arm)?) } else { None };
        let supervisory = match (s.master.predicted_cp, &s.master.feedback) {
            (Some(predicted), Some(fb)) => Some((self.log.supervisory_channels(arm)?, predicted, fb.measured_cp)),
            _ => None,
        };
        let touched = |p: &[f64]| p.iter().any(|x| *x != 0.0);
        let tactile = if self.log.arms[arm].tactile.is_some()
            || touched(&s.slave.tactile)
            || touched(&s.master.tactile_display)
        {
            Some(self.log.tactile_channels(arm)?)
        } else {
            None
        };
        let McapRecorder { writer: out, arms, .. } = &mut *self.log;
        let a = &mut arms[arm];
        // Velocities by difference with the previous cycle.
        let (va, vm, vq) = match a.previous {
            Some((c, pa, pm, pq)) if c + 1 == cycle => {
                let h = 1.0 / ws.dt;
                (
                    std::array::from_fn::<f64, 7, _>(|k| (actual[k] - pa[k]) * h),
                    std::array::from_fn::<f64, 7, _>(|k| (s.slave.measured[k] - pm[k]) * h),
                    std::array::from_fn::<f64, 6, _>(|k| (master_q[k] - pq[k]) * h),
                )
            }
            _ => ([0.0; 7], [0.0; 7], [0.0; 6]),
        };
        a.previous = Some((cycle, actual, s.slave.measured, master_q));
        let ch = a.ch;
        let sc = &mut a.scratch;
        let mut put_pose = |out: &mut Out<W>, k: usize, channel, g: &Se3| {
            sc.poses[k].timestamp = Some(t);
            sc.poses[k].pose = Some(pose(g));
            out.put(channel, ns, &sc.poses[k])
        };
        put_pose(out, 0, ch.master_cp, &s.master.master_cp)?;
        put_pose(out, 1, ch.setpoint_cp, &s.slave.setpoint_cp)?;
        put_pose(out, 1, ch.measured_cp, &s.slave.measured_cp)?;
        if let Some(([p, c], predicted, confirmed)) = supervisory {
            put_pose(out, 1, p, &predicted)?;
            put_pose(out, 1, c, &confirmed)?;
        }
        fill_joints(&mut sc.master_js, t, &master_q, &vq, &[]);
        out.put(ch.master_js, ns, &sc.master_js)?;
        for (channel, position, velocity, effort) in [
            (ch.setpoint_js, &s.slave.setpoint[..], &[][..], &[][..]),
            (ch.measured_js, &s.slave.measured[..], &vm[..], &[][..]),
            (ch.actual_js, &actual[..], &va[..], &[][..]),
            (ch.servo_jf, &[][..], &[][..], &s.slave.command[..]),
        ] {
            fill_joints(&mut sc.slave_js, t, position, velocity, effort);
            out.put(channel, ns, &sc.slave_js)?;
        }
        if cycle.is_multiple_of(SCENE_EVERY) {
            out.put(ch.tf, ns, &scene_transforms(&a.frames, t, s, a.placement.as_ref()))?;
            out.put(ch.scene, ns, &scene_update(&a.frames, t, ws, s))?;
        }
        let state = match s.slave.machine.state {
            fulcrum_control::OperatingState::Disabled => fm::operating_state::State::Disabled,
            fulcrum_control::OperatingState::Enabled => fm::operating_state::State::Enabled,
            fulcrum_control::OperatingState::Paused => fm::operating_state::State::Paused,
            fulcrum_control::OperatingState::Fault => fm::operating_state::State::Fault,
        };
        sc.state = fm::OperatingState {
            stamp: Some(t),
            state: state as i32,
            is_homed: s.slave.machine.is_homed,
            is_busy: s.slave.machine.is_busy,
            teleop_engaged: s.slave.machine.teleop_engaged,
            setpoint_clamped: s.slave.clamped,
        };
        out.put(ch.state, ns, &sc.state)?;
        if let Some([mcv, scf, scv, mcf]) = ports {
            for (k, channel, v) in [(0, mcv, &s.master.measured_cv), (1, scv, &s.slave.measured_cv)] {
                let m = &mut sc.twists[k];
                stamp(&mut m.header, t);
                m.twist = Some(fm::Twist { linear: xyz(&v[..3]), angular: xyz(&v[3..]) });
                out.put(channel, ns, m)?;
            }
            for (k, channel, w) in [(0, scf, &s.master.servo_cf), (1, mcf, &s.slave.measured_cf)] {
                let m = &mut sc.wrenches[k];
                stamp(&mut m.header, t);
                m.wrench = Some(fm::Wrench { force: xyz(&w[..3]), torque: xyz(&w[3..]) });
                out.put(channel, ns, m)?;
            }
        }
        if let Some([array, display]) = tactile {
            let m = &mut sc.tactile;
            stamp(&mut m.header, t);
            m.pitch = ws.plant.description.tactile.pitch;
            m.pressure.clear();
            m.pressure.extend_from_slice(&s.slave.tactile);
            m.force = ws.plant.description.tactile.total(&s.slave.tactile);
            out.put(array, ns, m)?;
            // The display as an image: one pixel a taxel, its pressure in kPa as a little-endian
            // 32-bit float (`32FC1`), row by row.
            let d = &mut sc.display;
            d.timestamp = Some(t);
            d.data.clear();
            d.data.extend(s.master.tactile_display.iter().flat_map(|p| ((p / 1e3) as f32).to_le_bytes()));
            out.put(display, ns, d)?;
        }
        for e in events {
            let ens = (e.time_s * 1e9).round() as u64;
            let level = match e.event {
                crate::workstation::Event::ClampStarted { .. }
                | crate::workstation::Event::EngageRefused { .. }
                | crate::workstation::Event::CommandRefused { .. } => fg::log::Level::Warning,
                crate::workstation::Event::MeasuredPoseFailed { .. } => fg::log::Level::Error,
                _ => fg::log::Level::Info,
            };
            out.put(ch.events, ens.max(ns), &log_line(ens, level, serde_json::to_string(&e.event)?, "workstation"))?;
        }
        out.sequence = out.sequence.wrapping_add(1);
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

/// Decodes the messages of a log as JSON values, whatever their encoding: protobuf by each
/// channel's schema (its decoder built once a schema), or JSON as the project's earlier versions
/// wrote. Other encodings are refused, naming the topic.
#[derive(Default)]
pub struct JsonDecoder {
    /// By schema id.
    decoders: std::collections::HashMap<u16, crate::schemas::Decoder>,
}

impl JsonDecoder {
    /// Message `m` as a JSON value ([`crate::schemas::Decoder::to_json`] for protobuf).
    pub fn decode(&mut self, m: &mcap::Message<'_>) -> Result<serde_json::Value, RecordError> {
        let topic = &m.channel.topic;
        match m.channel.message_encoding.as_str() {
            "json" => Ok(serde_json::from_slice(&m.data)?),
            "protobuf" => {
                let schema = m.channel.schema.as_ref().ok_or_else(|| {
                    RecordError::Content(format!("topic {topic}: protobuf messages without a schema"))
                })?;
                if schema.encoding != "protobuf" {
                    return Err(RecordError::Content(format!(
                        "topic {topic}: protobuf messages with a `{}` schema",
                        schema.encoding
                    )));
                }
                let decoder = match self.decoders.entry(schema.id) {
                    std::collections::hash_map::Entry::Occupied(d) => d.into_mut(),
                    std::collections::hash_map::Entry::Vacant(v) => {
                        v.insert(crate::schemas::Decoder::new(&schema.name, &schema.data)?)
                    }
                };
                decoder
                    .to_json(&m.data)
                    .map_err(|e| RecordError::Content(format!("topic {topic} at {} ns: {e}", m.log_time)))
            }
            other => Err(RecordError::Content(format!(
                "topic {topic}: messages encoded as `{other}`; protobuf and JSON are read"
            ))),
        }
    }
}

/// Decodes a protobuf message of one of this crate's types, `name` its schema's: a channel of
/// another schema is refused (its bytes would decode into the wrong fields without an error),
/// naming the topic, as is a message that does not decode.
fn decode_as<M: prost::Message + Default>(m: &mcap::Message<'_>, name: &str) -> Result<M, RecordError> {
    let topic = &m.channel.topic;
    match m.channel.schema.as_deref().map(|s| s.name.as_str()) {
        Some(n) if n == name => {}
        other => {
            return Err(RecordError::Content(format!(
                "topic {topic}: schema `{}`, expected `{name}`",
                other.unwrap_or("(none)")
            )));
        }
    }
    M::decode(&*m.data).map_err(|e| RecordError::Content(format!("topic {topic} at {} ns: protobuf: {e}", m.log_time)))
}

/// A joint state message (`fulcrum.JointState`, or an earlier version's JSON), its topic named
/// when it does not read.
pub fn read_joint_state(m: &mcap::Message<'_>) -> Result<JointStateRead, RecordError> {
    match m.channel.message_encoding.as_str() {
        "json" => Ok(serde_json::from_slice(&m.data)?),
        "protobuf" => {
            let js: fm::JointState = decode_as(m, "fulcrum.JointState")?;
            Ok(JointStateRead { name: js.name, position: js.position, effort: js.effort })
        }
        other => Err(RecordError::Content(format!("topic {}: messages encoded as `{other}`", m.channel.topic))),
    }
}

/// An operating state as read back from a log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OperatingStateRead {
    /// CRTK's name of the state: `DISABLED`, `ENABLED`, `PAUSED`, `FAULT`.
    pub state: String,
    /// Whether the robot is homed.
    pub is_homed: bool,
    /// Whether teleoperation is engaged.
    pub teleop_engaged: bool,
}

/// An operating state message (`fulcrum.OperatingState`, or an earlier version's JSON).
pub fn read_operating_state(m: &mcap::Message<'_>) -> Result<OperatingStateRead, RecordError> {
    match m.channel.message_encoding.as_str() {
        "json" => {
            let v: serde_json::Value = serde_json::from_slice(&m.data)?;
            Ok(OperatingStateRead {
                state: v["state"].as_str().unwrap_or_default().to_string(),
                is_homed: v["is_homed"].as_bool().unwrap_or(false),
                teleop_engaged: v["teleop_engaged"].as_bool().unwrap_or(false),
            })
        }
        "protobuf" => {
            let st: fm::OperatingState = decode_as(m, "fulcrum.OperatingState")?;
            Ok(OperatingStateRead {
                state: st.state().as_str_name().to_string(),
                is_homed: st.is_homed,
                teleop_engaged: st.teleop_engaged,
            })
        }
        other => Err(RecordError::Content(format!("topic {}: messages encoded as `{other}`", m.channel.topic))),
    }
}

/// Every topic of a log, each field of a message a column: what a reader in another language
/// (`fulcrum.read_log` in Python) turns into arrays. Fields are named as the messages' schemas
/// name them (protobuf's field names; a timestamp's `seconds` and `nanos`).
pub fn read_topics(bytes: &[u8]) -> Result<BTreeMap<String, Topic>, RecordError> {
    use serde_json::Value;
    // Each topic's messages: log time and flattened fields.
    type Message = (u64, Vec<(String, Value)>);
    let mut messages: BTreeMap<String, Vec<Message>> = BTreeMap::new();
    let mut decoder = JsonDecoder::default();
    for m in self::messages(bytes)? {
        let m = m?;
        let v = decoder.decode(&m)?;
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
            into.insert(m.log_time, read_joint_state(&m)?.position);
            Ok(())
        };
        match k {
            0 => joints(&mut setpoints)?,
            1 => joints(&mut measured)?,
            2 => joints(&mut actual)?,
            _ => {
                engaged.insert(m.log_time, read_operating_state(&m)?.teleop_engaged);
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
        // Every message decodes, as its schema's type, to what the cycle held.
        let mut seen = 0;
        for m in messages(&bytes).unwrap() {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!((schema.encoding.as_str(), m.channel.message_encoding.as_str()), ("protobuf", "protobuf"));
            assert_eq!(&*schema.data, crate::schemas::FILE_DESCRIPTOR_SET);
            let g = match m.channel.topic.as_str() {
                "/slave/servo_jf" => {
                    assert_eq!(read_joint_state(&m).unwrap().effort, s.slave.command.to_vec());
                    None
                }
                "/slave/setpoint_cp" => Some(s.slave.setpoint_cp),
                "/slave/measured_cp" => Some(s.slave.measured_cp),
                "/master/measured_cp" => Some(s.master.master_cp),
                "/slave/operating_state" => {
                    let st = read_operating_state(&m).unwrap();
                    assert_eq!((st.state.as_str(), st.is_homed), ("ENABLED", true));
                    None
                }
                _ => None,
            };
            if let Some(g) = g {
                assert_eq!(schema.name, "foxglove.PoseInFrame");
                let p = <fg::PoseInFrame as prost::Message>::decode(&*m.data).unwrap();
                assert_eq!(p.pose.unwrap(), pose(&g));
                assert_eq!(p.timestamp.unwrap(), timestamp(m.log_time));
                seen += 1;
            }
        }
        assert_eq!(seen, 3);
    }

    #[test]
    fn a_typed_read_refuses_a_channel_of_another_schema() {
        // A pose where a joint state is expected: its bytes would decode as one, silently wrong.
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let schema = add_schema(&mut w, "foxglove.PoseInFrame").unwrap();
        let channel = w.add_channel(schema, "/slave/measured_js", ENCODING, &BTreeMap::new()).unwrap();
        let msg = fg::PoseInFrame { pose: Some(pose(&Se3::identity())), ..Default::default() };
        let header = MessageHeader { channel_id: channel, sequence: 0, log_time: 0, publish_time: 0 };
        w.write_to_known_channel(&header, &prost::Message::encode_to_vec(&msg)).unwrap();
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        let m = messages(&bytes).unwrap().next().unwrap().unwrap();
        let e = read_joint_state(&m).unwrap_err().to_string();
        assert!(
            e.contains("/slave/measured_js") && e.contains("foxglove.PoseInFrame") && e.contains("fulcrum.JointState"),
            "{e}"
        );
        assert!(read_operating_state(&m).is_err());
        assert!(read_tracking(&bytes).is_err());
    }

    /// A log as the project's first versions wrote it: JSON messages with JSON Schemas.
    fn json_log() -> Vec<u8> {
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let none = BTreeMap::new();
        let js = w.add_schema("fulcrum.JointState", "jsonschema", b"{}").unwrap();
        let st = w.add_schema("fulcrum.OperatingState", "jsonschema", b"{}").unwrap();
        let joints: Vec<u16> = ["setpoint_js", "measured_js", "actual_js"]
            .iter()
            .map(|t| w.add_channel(js, &format!("/slave/{t}"), "json", &none).unwrap())
            .collect();
        let state = w.add_channel(st, "/slave/operating_state", "json", &none).unwrap();
        for k in 0..3u64 {
            let ns = k * 1_000_000;
            let put = |w: &mut mcap::Writer<_>, channel_id, v: serde_json::Value| {
                let header = MessageHeader { channel_id, sequence: k as u32, log_time: ns, publish_time: ns };
                w.write_to_known_channel(&header, v.to_string().as_bytes()).unwrap();
            };
            for (i, c) in joints.iter().enumerate() {
                let position: Vec<serde_json::Value> = (0..7)
                    .map(|j| if i == 1 && j == 6 { json!(null) } else { json!(0.01 * (k + i as u64) as f64) })
                    .collect();
                put(
                    &mut w,
                    *c,
                    json!({"header": {"stamp": {"sec": 0, "nsec": ns}, "frame_id": "slave"}, "name": SERVO_JOINTS, "position": position, "velocity": [], "effort": []}),
                );
            }
            put(
                &mut w,
                state,
                json!({"stamp": {"sec": 0, "nsec": ns}, "state": "ENABLED", "is_homed": true, "is_busy": false, "teleop_engaged": k > 0, "setpoint_clamped": false}),
            );
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    #[test]
    fn an_earlier_version_s_json_log_still_reads() {
        let bytes = json_log();
        let topics = read_topics(&bytes).unwrap();
        match &topics["/slave/measured_js"].fields["position"] {
            Column::Numbers { width: 7, values } => {
                assert_eq!(values[0], 0.01);
                assert!(values[6].is_nan(), "a null reads as NaN");
            }
            c => panic!("{c:?}"),
        }
        assert!(matches!(&topics["/slave/operating_state"].fields["is_homed"], Column::Bools(v) if v == &[true; 3]));
        let trace = read_tracking(&bytes).unwrap();
        assert_eq!(trace.len(), 3);
        let m = messages(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .find(|m| m.channel.topic == "/slave/operating_state")
            .unwrap();
        assert_eq!(
            read_operating_state(&m).unwrap(),
            OperatingStateRead { state: "ENABLED".into(), is_homed: true, teleop_engaged: false }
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
