//! The two messages of the link and their encoding.
//!
//! What crosses is Cartesian, as on the dVRK and Raven II: the master sends the pose of its
//! handle (`servo_cp`, in the master's base frame) with the grip and the clutch, and the slave maps
//! it, solves its inverse kinematics and servos its joints; the slave sends back its state and its
//! poses. The clutch crosses as a level (pressed or not), never as an edge, so that a lost message
//! cannot lose a press or a release: the slave finds the edges in the levels it receives. The
//! operator's buttons (enable, home, resume, ...) cross as a numbered request that every command
//! repeats until the feedback says it was applied: a lost message delays a press, never loses it
//! or applies it twice.
//!
//! Encoding, version 9, little-endian, fixed layout (`docs/link.md`):
//!
//! | bytes | command (`servo_cp`, 176 bytes) | feedback (448 bytes) |
//! |---|---|---|
//! | 0 | magic `0xF1` | magic |
//! | 1 | version `8` | version |
//! | 2 | kind `1` | kind `2` |
//! | 3 | flags: bit 0 clutch engaged, 1 wave variables, 2 four channels, 3 the pose is a `move_cp` goal (at most one of 1, 2, 3) | flags: bit 0 homed, 1 busy, 2 teleoperation engaged, 3 the goal of the last command taken reached |
//! | 4..12 | sequence number (u64) | sequence number |
//! | 12..20 | send time (f64, s) | send time |
//! | 20..116 | handle pose: `p` (3 f64, m), then `R` row by row (9 f64) | 20..28: last command sequence received (u64) |
//! | 116..124 | grip (f64, 0 open to 1 closed) | 28: operating state (0 DISABLED, 1 ENABLED, 2 PAUSED, 3 FAULT); 29: engagements refused (u8, wrapping); 30..32: zero |
//! | 124..132 | session (u64, drawn when the master side starts) | 32..128: `measured_cp`, 128..224: `setpoint_cp` (as the handle pose) |
//! | 132..144 | 132: operator's request (0 none, 1 enable, 2 disable, 3 pause, 4 resume, 5 home, 6 unhome, 7 emergency stop); 133..136 zero; 136..144: its number (u64) | 224..232: the last request number applied (u64) |
//! | 144.. | 144..152: the master's estimate of the slave's clock less its own (f64, s; [`crate::clock`]) | 232..240: the send time of the last authentic command, accepted or not, as it carried it; 240..248: when the slave took it, on its clock (f64, s; both 0 before any) |
//! | 152.. | 152..176: the wave `u` (3 f64, sqrt(W)) under flag 1, the hand's force on the handle (3 f64, N, master base frame) under flag 2; under flag 3 152..160 the goal's number (u64, from 1) and 160..176 zero; zero under none | 248..296: `measured_cf` (6 f64: N, N m); 296..320: the wave `v` (3 f64); 320..448: the tactile array (16 f64, Pa, row by row) |
//!
//! The slave also publishes, for other tools and for the other arms of a setup, four CRTK reports
//! (sealed as the feedback, on the slave's sequence numbers):
//!
//! | bytes | `measured_js` (kind `3`, 132 bytes) | `setpoint_cp` (kind `4`, 116 bytes) | `operating_state` (kind `5`, 24 bytes) | `setpoint_js` (kind `6`, 76 bytes) |
//! |---|---|---|---|---|
//! | 0..4 | magic, version, kind, zero | magic, version, kind, zero | magic, version, kind, flags: bit 0 homed, 1 busy, 2 teleoperation engaged | magic, version, kind, zero |
//! | 4..20 | sequence number, send time | sequence number, send time | sequence number, send time | sequence number, send time |
//! | 20.. | 20..76: position of `l0 l1 l2 theta0 theta1 theta2 gripper` (7 f64; m, rad; NaN where a sensor failed); 76..132: velocity (7 f64; m/s, rad/s) | 20..116: the tool's `setpoint_cp` (as the handle pose) | 20: operating state; 21..24: zero | 20..76: the servos' setpoints of the seven joints, as `measured_js` (7 f64) |
//!
//! Decoding refuses a wrong magic, version, kind or length, flags or reserved bytes that are not
//! zero where they must be, numbers that are not finite (but a joint's NaN, a failed sensor's
//! reading, in `measured_js` and `setpoint_js`), and a rotation that is not one.

use fulcrum_control::OperatingState;
use fulcrum_kinematics::se3::Se3;
use nalgebra::{Matrix3, Vector3};

/// The first byte of every frame.
pub const MAGIC: u8 = 0xF1;
/// The encoding's version.
pub const VERSION: u8 = 9;
/// The kind byte of a `servo_cp` command.
pub const KIND_SERVO_CP: u8 = 1;
/// The kind byte of the slave's feedback.
pub const KIND_FEEDBACK: u8 = 2;
/// The kind byte of the slave's `measured_js` report.
pub const KIND_MEASURED_JS: u8 = 3;
/// The kind byte of the slave's `setpoint_cp` report.
pub const KIND_SETPOINT_CP: u8 = 4;
/// The kind byte of the slave's `operating_state` report.
pub const KIND_OPERATING_STATE: u8 = 5;
/// The kind byte of the slave's `setpoint_js` report.
pub const KIND_SETPOINT_JS: u8 = 6;
/// Length of a `measured_js` frame.
pub const MEASURED_JS_LEN: usize = 132;
/// Length of a `setpoint_cp` frame.
pub const SETPOINT_CP_LEN: usize = 116;
/// Length of an `operating_state` frame.
pub const OPERATING_STATE_LEN: usize = 24;
/// Length of a `setpoint_js` frame.
pub const SETPOINT_JS_LEN: usize = 76;
/// Length of an encoded command.
pub const COMMAND_LEN: usize = 176;
/// Length of an encoded feedback.
pub const FEEDBACK_LEN: usize = 448;
/// The longest frame: a feedback frame sealed ([`crate::auth::OVERHEAD`] more), with room.
pub const FRAME_MAX: usize = 504;
/// How far from a rotation a decoded `R` may be (`|R^T R - I|`, largest entry).
pub const ROTATION_TOL: f64 = 1e-6;

/// The master side's command: CRTK `servo_cp` of the handle, with grip and clutch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterCommand {
    /// Sequence number: increases by one with every command sent.
    pub seq: u64,
    /// When it was sent, on the sender's clock (s).
    pub time: f64,
    /// The handle pose in the master's base frame (`measured_cp` of the master).
    pub servo_cp: Se3,
    /// Grip, 0 open to 1 closed.
    pub grip: f64,
    /// The clutch: whether the surgeon wants teleoperation engaged (a level).
    pub engage: bool,
    /// The master side's session, drawn when it starts: a restarted master begins a new one, and
    /// its sequence numbers begin again.
    pub session: u64,
    /// The operator's latest request (a button of the console), repeated until applied.
    pub request: Option<StateRequest>,
    /// The master's estimate of the slave's clock less its own (s; [`crate::clock`]): the
    /// slave ages the command from `time + clock_offset`.
    pub clock_offset: f64,
    /// Wave variables: the wave `u` the master sends (fulcrum frame F, sqrt(W);
    /// `fulcrum_control::force_feedback::WaveTransform`), zero while nothing is rendered; `None`
    /// when the master does not run wave variables (flag bit 1 clear), so that a slave of the
    /// other kind can refuse to engage with it.
    pub wave: Option<[f64; 3]>,
    /// Four channels: the force the hand applies to the handle, as the handle's force sensor
    /// reads it (master base frame, N), the channel the slave's admittance takes
    /// (`fulcrum_control::force_feedback::ForceAdmittance`); `None` when the master does not run
    /// four channels (flag bit 2 clear). Shares its bytes with the wave: a command carries at
    /// most one of them.
    pub hand_force: Option<[f64; 3]>,
    /// The supervisory mode: `Some(n)` when `servo_cp` is not a pose to follow but goal number
    /// `n` (from 1) of a CRTK `move_cp`, which the slave moves to on its own
    /// (`fulcrum_control::supervisory`); `None` otherwise (flag bit 3 clear). Shares its bytes
    /// with the wave and the hand's force.
    pub goal: Option<u64>,
}

/// An operator's button on the console: a CRTK `state_command`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StateCommand {
    /// `enable`.
    Enable,
    /// `disable` (also the way out of FAULT).
    Disable,
    /// `pause`.
    Pause,
    /// `resume`.
    Resume,
    /// `home`.
    Home,
    /// `unhome`.
    Unhome,
    /// The operator's emergency stop: FAULT, the power stage cut and latched, on arrival. It is
    /// not a state machine's command; the master side sends it ahead of any press waiting.
    EmergencyStop,
}

impl StateCommand {
    /// The state machine's command (none for the emergency stop, which faults the slave).
    pub fn command(self) -> Option<fulcrum_control::Command> {
        use fulcrum_control::Command as C;
        Some(match self {
            Self::Enable => C::Enable,
            Self::Disable => C::Disable,
            Self::Pause => C::Pause,
            Self::Resume => C::Resume,
            Self::Home => C::Home,
            Self::Unhome => C::Unhome,
            Self::EmergencyStop => return None,
        })
    }

    fn code(self) -> u8 {
        self as u8 + 1
    }

    fn from_code(c: u8) -> Option<Self> {
        [Self::Enable, Self::Disable, Self::Pause, Self::Resume, Self::Home, Self::Unhome, Self::EmergencyStop]
            .get(usize::from(c).checked_sub(1)?)
            .copied()
    }
}

/// A numbered request: the slave applies a number once, the first time it sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StateRequest {
    /// The button.
    pub command: StateCommand,
    /// Its number in the master side's session: 1, 2, ...
    pub number: u64,
}

/// The slave side's feedback.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feedback {
    /// Sequence number.
    pub seq: u64,
    /// When it was sent, on the sender's clock (s).
    pub time: f64,
    /// The last command sequence number the slave accepted (0: none yet).
    pub acknowledged: u64,
    /// CRTK `operating_state`.
    pub state: OperatingState,
    /// CRTK `is_homed`.
    pub is_homed: bool,
    /// CRTK `is_busy`.
    pub is_busy: bool,
    /// Whether teleoperation is engaged.
    pub teleop_engaged: bool,
    /// Engagements refused so far (wrapping): a change tells the console that its press was refused.
    pub engage_refusals: u8,
    /// CRTK `measured_cp` of the tool (fulcrum frame).
    pub measured_cp: Se3,
    /// CRTK `setpoint_cp` of the tool (fulcrum frame).
    pub setpoint_cp: Se3,
    /// The last operator request number applied (0: none).
    pub request_applied: u64,
    /// The send time the last authentic command carried, accepted or not (the master's clock, s;
    /// 0 before any): with the next field and this frame's send time, what the master measures
    /// the clocks' offset from ([`crate::clock`]), also while an offset makes every command stale.
    pub acknowledged_sent: f64,
    /// When the slave took that command (its clock, s; 0 before any).
    pub acknowledged_received: f64,
    /// CRTK `measured_cf`: the wrench the tissue applies to the tool as the tool's force sensor
    /// reads it, `(force, torque)` in the fulcrum frame about the tool's tip (N, N m): what
    /// position-force feedback renders.
    pub measured_cf: [f64; 6],
    /// Wave variables: the wave `v` the slave sends back (fulcrum frame F, sqrt(W)); zero under
    /// the other architectures.
    pub wave: [f64; 3],
    /// The tactile array at the jaws' tip: each taxel's pressure, row by row (Pa;
    /// `fulcrum_plant::tactile`), zero out of contact; what the console's tactile display shows.
    pub tactile: [f64; TAXELS],
    /// The supervisory mode: the slave's setpoint has reached the goal of the last command it
    /// took (flag bit 3).
    pub goal_reached: bool,
}

/// Taxels of the tactile array the feedback carries (four by four).
pub const TAXELS: usize = 16;

/// CRTK `measured_js` of the slave: its joints as its own sensors measure them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MeasuredJs {
    /// Sequence number (the slave side's, shared by all its frames).
    pub seq: u64,
    /// When it was sent, on the sender's clock (s).
    pub time: f64,
    /// `l0 l1 l2` (m), `theta0 theta1 theta2` (rad), gripper (m); NaN where a sensor failed.
    pub position: [f64; 7],
    /// Their rates, by the difference of successive measurements over the servo period.
    pub velocity: [f64; 7],
}

/// CRTK `setpoint_cp` of the slave's tool (fulcrum frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetpointCp {
    /// Sequence number.
    pub seq: u64,
    /// Send time (s).
    pub time: f64,
    /// The pose the slave servos to.
    pub setpoint_cp: Se3,
}

/// CRTK `setpoint_js` of the slave: the setpoints its servos hold, as its safety system passed
/// them on; what the other arms of a setup judge its way by (`docs/bimanual.md`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SetpointJs {
    /// Sequence number.
    pub seq: u64,
    /// Send time (s).
    pub time: f64,
    /// `l0 l1 l2` (m), `theta0 theta1 theta2` (rad), gripper (m), as `measured_js`; NaN where the
    /// setpoint is not a number.
    pub position: [f64; 7],
}

/// CRTK `operating_state` of the slave, with `is_homed` and `is_busy`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct OperatingStateReport {
    /// Sequence number.
    pub seq: u64,
    /// Send time (s).
    pub time: f64,
    /// `operating_state`.
    #[serde(rename = "operating_state")]
    pub state: OperatingState,
    /// `is_homed`.
    pub is_homed: bool,
    /// `is_busy`.
    pub is_busy: bool,
    /// Whether teleoperation is engaged.
    pub teleop_engaged: bool,
}

/// A decoded frame.
// The feedback, with its tactile array, is the largest by far; it is decoded on the stack at the
// servo rate, where a box would allocate once a frame.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// From the master side.
    Command(MasterCommand),
    /// From the slave side.
    Feedback(Feedback),
    /// The slave's `measured_js` report.
    MeasuredJs(MeasuredJs),
    /// The slave's `setpoint_cp` report.
    SetpointCp(SetpointCp),
    /// The slave's `operating_state` report.
    OperatingState(OperatingStateReport),
    /// The slave's `setpoint_js` report.
    SetpointJs(SetpointJs),
}

/// Why a frame could not be decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Shorter or longer than its kind.
    #[error("a frame of {found} bytes; a {kind} frame has {expected}")]
    Length {
        /// The kind read, or `unknown`.
        kind: &'static str,
        /// Its length.
        expected: usize,
        /// The frame's.
        found: usize,
    },
    /// Not a fulcrum frame.
    #[error("byte 0 is {0:#04x}, not the magic 0xf1")]
    Magic(u8),
    /// Another version of the encoding.
    #[error("encoding version {0}; this end speaks version {VERSION}")]
    Version(u8),
    /// An unknown kind.
    #[error("unknown message kind {0}")]
    Kind(u8),
    /// A flag, state or reserved byte that is not allowed.
    #[error("byte {0} holds a value this version does not define")]
    Reserved(usize),
    /// A number that is not finite.
    #[error("the number at byte {0} is not finite")]
    NonFinite(usize),
    /// A rotation that is not one.
    #[error("the rotation at byte {0} is not orthonormal")]
    NotRotation(usize),
}

fn put_f64(out: &mut [u8], at: usize, x: f64) {
    out[at..at + 8].copy_from_slice(&x.to_le_bytes());
}

fn put_pose(out: &mut [u8], at: usize, g: &Se3) {
    for k in 0..3 {
        put_f64(out, at + 8 * k, g.p[k]);
    }
    for i in 0..3 {
        for j in 0..3 {
            put_f64(out, at + 24 + 8 * (3 * i + j), g.r[(i, j)]);
        }
    }
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn f64_at(b: &[u8], at: usize) -> Result<f64, DecodeError> {
    let x = f64::from_bits(u64_at(b, at));
    if x.is_finite() { Ok(x) } else { Err(DecodeError::NonFinite(at)) }
}

fn pose_at(b: &[u8], at: usize) -> Result<Se3, DecodeError> {
    let p = Vector3::new(f64_at(b, at)?, f64_at(b, at + 8)?, f64_at(b, at + 16)?);
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = f64_at(b, at + 24 + 8 * (3 * i + j))?;
        }
    }
    if (r.transpose() * r - Matrix3::identity()).amax() > ROTATION_TOL || r.determinant() <= 0.0 {
        return Err(DecodeError::NotRotation(at + 24));
    }
    Ok(Se3::new(r, p))
}

/// The state flags of the feedback and of the `operating_state` report: bit 0 homed, 1 busy, 2
/// teleoperation engaged.
fn state_flags(is_homed: bool, is_busy: bool, teleop_engaged: bool) -> u8 {
    u8::from(is_homed) | u8::from(is_busy) << 1 | u8::from(teleop_engaged) << 2
}

fn head(b: &mut [u8], kind: u8, flags: u8, seq: u64, time: f64) {
    b[..4].copy_from_slice(&[MAGIC, VERSION, kind, flags]);
    b[4..12].copy_from_slice(&seq.to_le_bytes());
    put_f64(b, 12, time);
}

/// A joint's reading: finite, or NaN (a failed sensor); never infinite.
fn reading_at(b: &[u8], at: usize) -> Result<f64, DecodeError> {
    let x = f64::from_bits(u64_at(b, at));
    if x.is_infinite() { Err(DecodeError::NonFinite(at)) } else { Ok(x) }
}

fn state_of(code: u8, at: usize) -> Result<OperatingState, DecodeError> {
    Ok(match code {
        0 => OperatingState::Disabled,
        1 => OperatingState::Enabled,
        2 => OperatingState::Paused,
        3 => OperatingState::Fault,
        _ => return Err(DecodeError::Reserved(at)),
    })
}

impl MeasuredJs {
    /// The report's frame.
    pub fn encode(&self) -> [u8; MEASURED_JS_LEN] {
        let mut b = [0; MEASURED_JS_LEN];
        head(&mut b, KIND_MEASURED_JS, 0, self.seq, self.time);
        for k in 0..7 {
            put_f64(&mut b, 20 + 8 * k, self.position[k]);
            put_f64(&mut b, 76 + 8 * k, self.velocity[k]);
        }
        b
    }
}

impl SetpointCp {
    /// The report's frame.
    pub fn encode(&self) -> [u8; SETPOINT_CP_LEN] {
        let mut b = [0; SETPOINT_CP_LEN];
        head(&mut b, KIND_SETPOINT_CP, 0, self.seq, self.time);
        put_pose(&mut b, 20, &self.setpoint_cp);
        b
    }
}

impl SetpointJs {
    /// The report's frame.
    pub fn encode(&self) -> [u8; SETPOINT_JS_LEN] {
        let mut b = [0; SETPOINT_JS_LEN];
        head(&mut b, KIND_SETPOINT_JS, 0, self.seq, self.time);
        for k in 0..7 {
            put_f64(&mut b, 20 + 8 * k, self.position[k]);
        }
        b
    }
}

impl OperatingStateReport {
    /// The report's frame.
    pub fn encode(&self) -> [u8; OPERATING_STATE_LEN] {
        let mut b = [0; OPERATING_STATE_LEN];
        head(
            &mut b,
            KIND_OPERATING_STATE,
            state_flags(self.is_homed, self.is_busy, self.teleop_engaged),
            self.seq,
            self.time,
        );
        b[20] = state_code(self.state);
        b
    }
}

fn state_code(s: OperatingState) -> u8 {
    match s {
        OperatingState::Disabled => 0,
        OperatingState::Enabled => 1,
        OperatingState::Paused => 2,
        OperatingState::Fault => 3,
    }
}

impl MasterCommand {
    /// The command's frame.
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let mut b = [0; COMMAND_LEN];
        // A command of both kinds is not made by this side; the wave wins, as the decoder would
        // refuse the two flags together.
        let hand = self.hand_force.filter(|_| self.wave.is_none());
        let goal = self.goal.filter(|_| self.wave.is_none() && hand.is_none());
        let flags = u8::from(self.engage)
            | (u8::from(self.wave.is_some()) << 1)
            | (u8::from(hand.is_some()) << 2)
            | (u8::from(goal.is_some()) << 3);
        head(&mut b, KIND_SERVO_CP, flags, self.seq, self.time);
        put_pose(&mut b, 20, &self.servo_cp);
        put_f64(&mut b, 116, self.grip);
        b[124..132].copy_from_slice(&self.session.to_le_bytes());
        if let Some(r) = self.request {
            b[132] = r.command.code();
            b[136..144].copy_from_slice(&r.number.to_le_bytes());
        }
        put_f64(&mut b, 144, self.clock_offset);
        for (k, x) in self.wave.or(hand).unwrap_or_default().iter().enumerate() {
            put_f64(&mut b, 152 + 8 * k, *x);
        }
        if let Some(n) = goal {
            b[152..160].copy_from_slice(&n.to_le_bytes());
        }
        b
    }
}

impl Feedback {
    /// The feedback's frame.
    pub fn encode(&self) -> [u8; FEEDBACK_LEN] {
        let mut b = [0; FEEDBACK_LEN];
        let flags = state_flags(self.is_homed, self.is_busy, self.teleop_engaged) | u8::from(self.goal_reached) << 3;
        head(&mut b, KIND_FEEDBACK, flags, self.seq, self.time);
        b[20..28].copy_from_slice(&self.acknowledged.to_le_bytes());
        b[28] = state_code(self.state);
        b[29] = self.engage_refusals;
        put_pose(&mut b, 32, &self.measured_cp);
        put_pose(&mut b, 128, &self.setpoint_cp);
        b[224..232].copy_from_slice(&self.request_applied.to_le_bytes());
        put_f64(&mut b, 232, self.acknowledged_sent);
        put_f64(&mut b, 240, self.acknowledged_received);
        for (k, x) in self.measured_cf.iter().enumerate() {
            put_f64(&mut b, 248 + 8 * k, *x);
        }
        for (k, x) in self.wave.iter().enumerate() {
            put_f64(&mut b, 296 + 8 * k, *x);
        }
        for (k, x) in self.tactile.iter().enumerate() {
            put_f64(&mut b, 320 + 8 * k, *x);
        }
        b
    }
}

impl Message {
    /// Decodes a frame; never panics, whatever the bytes.
    pub fn decode(b: &[u8]) -> Result<Self, DecodeError> {
        let head = |expected, kind| {
            if b.len() == expected { Ok(()) } else { Err(DecodeError::Length { kind, expected, found: b.len() }) }
        };
        if b.len() < 4 {
            return Err(DecodeError::Length { kind: "unknown", expected: COMMAND_LEN, found: b.len() });
        }
        if b[0] != MAGIC {
            return Err(DecodeError::Magic(b[0]));
        }
        if b[1] != VERSION {
            return Err(DecodeError::Version(b[1]));
        }
        match b[2] {
            KIND_SERVO_CP => {
                head(COMMAND_LEN, "servo_cp")?;
                // At most one of the wave, the hand's force and the goal.
                if b[3] > 15 || (b[3] >> 1).count_ones() > 1 {
                    return Err(DecodeError::Reserved(3));
                }
                if b[3] & 14 == 0 && b[152..176] != [0; 24] {
                    return Err(DecodeError::Reserved(152));
                }
                let goal = if b[3] & 8 != 0 {
                    if b[160..176] != [0; 16] {
                        return Err(DecodeError::Reserved(160));
                    }
                    Some(Some(u64_at(b, 152)).filter(|n| *n > 0).ok_or(DecodeError::Reserved(152))?)
                } else {
                    None
                };
                if b[133..136] != [0; 3] {
                    return Err(DecodeError::Reserved(133));
                }
                let number = u64_at(b, 136);
                let request = match (b[132], number) {
                    (0, 0) => None,
                    (0, _) => return Err(DecodeError::Reserved(136)),
                    (c, n) => Some(StateRequest {
                        command: StateCommand::from_code(c).ok_or(DecodeError::Reserved(132))?,
                        number: n,
                    }),
                };
                Ok(Self::Command(MasterCommand {
                    seq: u64_at(b, 4),
                    time: f64_at(b, 12)?,
                    servo_cp: pose_at(b, 20)?,
                    grip: f64_at(b, 116)?,
                    engage: b[3] & 1 != 0,
                    session: u64_at(b, 124),
                    request,
                    clock_offset: f64_at(b, 144)?,
                    wave: if b[3] & 2 != 0 { Some([f64_at(b, 152)?, f64_at(b, 160)?, f64_at(b, 168)?]) } else { None },
                    hand_force: if b[3] & 4 != 0 {
                        Some([f64_at(b, 152)?, f64_at(b, 160)?, f64_at(b, 168)?])
                    } else {
                        None
                    },
                    goal,
                }))
            }
            KIND_FEEDBACK => {
                head(FEEDBACK_LEN, "feedback")?;
                if b[3] > 15 {
                    return Err(DecodeError::Reserved(3));
                }
                let state = state_of(b[28], 28)?;
                if b[30] != 0 || b[31] != 0 {
                    return Err(DecodeError::Reserved(30));
                }
                Ok(Self::Feedback(Feedback {
                    seq: u64_at(b, 4),
                    time: f64_at(b, 12)?,
                    acknowledged: u64_at(b, 20),
                    state,
                    is_homed: b[3] & 1 != 0,
                    is_busy: b[3] & 2 != 0,
                    teleop_engaged: b[3] & 4 != 0,
                    engage_refusals: b[29],
                    measured_cp: pose_at(b, 32)?,
                    setpoint_cp: pose_at(b, 128)?,
                    request_applied: u64_at(b, 224),
                    acknowledged_sent: f64_at(b, 232)?,
                    acknowledged_received: f64_at(b, 240)?,
                    measured_cf: {
                        let mut w = [0.0; 6];
                        for (k, x) in w.iter_mut().enumerate() {
                            *x = f64_at(b, 248 + 8 * k)?;
                        }
                        w
                    },
                    wave: [f64_at(b, 296)?, f64_at(b, 304)?, f64_at(b, 312)?],
                    tactile: {
                        let mut p = [0.0; TAXELS];
                        for (k, x) in p.iter_mut().enumerate() {
                            *x = f64_at(b, 320 + 8 * k)?;
                        }
                        p
                    },
                    goal_reached: b[3] & 8 != 0,
                }))
            }
            KIND_MEASURED_JS => {
                head(MEASURED_JS_LEN, "measured_js")?;
                if b[3] != 0 {
                    return Err(DecodeError::Reserved(3));
                }
                let mut position = [0.0; 7];
                let mut velocity = [0.0; 7];
                for k in 0..7 {
                    position[k] = reading_at(b, 20 + 8 * k)?;
                    velocity[k] = reading_at(b, 76 + 8 * k)?;
                }
                Ok(Self::MeasuredJs(MeasuredJs { seq: u64_at(b, 4), time: f64_at(b, 12)?, position, velocity }))
            }
            KIND_SETPOINT_CP => {
                head(SETPOINT_CP_LEN, "setpoint_cp")?;
                if b[3] != 0 {
                    return Err(DecodeError::Reserved(3));
                }
                Ok(Self::SetpointCp(SetpointCp {
                    seq: u64_at(b, 4),
                    time: f64_at(b, 12)?,
                    setpoint_cp: pose_at(b, 20)?,
                }))
            }
            KIND_OPERATING_STATE => {
                head(OPERATING_STATE_LEN, "operating_state")?;
                if b[3] > 7 {
                    return Err(DecodeError::Reserved(3));
                }
                if b[21..24] != [0; 3] {
                    return Err(DecodeError::Reserved(21));
                }
                Ok(Self::OperatingState(OperatingStateReport {
                    seq: u64_at(b, 4),
                    time: f64_at(b, 12)?,
                    state: state_of(b[20], 20)?,
                    is_homed: b[3] & 1 != 0,
                    is_busy: b[3] & 2 != 0,
                    teleop_engaged: b[3] & 4 != 0,
                }))
            }
            KIND_SETPOINT_JS => {
                head(SETPOINT_JS_LEN, "setpoint_js")?;
                if b[3] != 0 {
                    return Err(DecodeError::Reserved(3));
                }
                let mut position = [0.0; 7];
                for (k, x) in position.iter_mut().enumerate() {
                    *x = reading_at(b, 20 + 8 * k)?;
                }
                Ok(Self::SetpointJs(SetpointJs { seq: u64_at(b, 4), time: f64_at(b, 12)?, position }))
            }
            k => Err(DecodeError::Kind(k)),
        }
    }

    /// Its frame's bytes, as [`Message::decode`] reads them.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Self::Command(c) => c.encode().to_vec(),
            Self::Feedback(f) => f.encode().to_vec(),
            Self::MeasuredJs(m) => m.encode().to_vec(),
            Self::SetpointCp(p) => p.encode().to_vec(),
            Self::OperatingState(o) => o.encode().to_vec(),
            Self::SetpointJs(j) => j.encode().to_vec(),
        }
    }

    /// The direction its frames travel in: the master's commands, or the slave's feedback and
    /// reports.
    pub fn direction(&self) -> crate::Direction {
        match self {
            Self::Command(_) => crate::Direction::Command,
            _ => crate::Direction::Feedback,
        }
    }

    /// Its sequence number.
    pub fn seq(&self) -> u64 {
        match self {
            Self::Command(c) => c.seq,
            Self::Feedback(f) => f.seq,
            Self::MeasuredJs(m) => m.seq,
            Self::SetpointCp(p) => p.seq,
            Self::OperatingState(o) => o.seq,
            Self::SetpointJs(j) => j.seq,
        }
    }

    /// Its send time (s).
    pub fn time(&self) -> f64 {
        match self {
            Self::Command(c) => c.time,
            Self::Feedback(f) => f.time,
            Self::MeasuredJs(m) => m.time,
            Self::SetpointCp(p) => p.time,
            Self::OperatingState(o) => o.time,
            Self::SetpointJs(j) => j.time,
        }
    }
}
