//! The workstation of Fig. 12 assembled from its blocks, and its multi-rate cycle.
//!
//! One servo cycle (1 kHz by default), in the order data flows around Fig. 11:
//!
//! 1. the slave's sensors are read (encoder counts, analog voltages) and compensated into joint
//!    positions (encoder through the transmission; analog through the bench calibration);
//! 2. master forward kinematics of the master's joints gives the handle pose;
//! 3. the operating state and the clutch are handled (homing, engagement with orientation
//!    alignment, disengagement);
//! 4. when engaged, the teleoperation mapping gives the slave pose setpoint and the slave inverse
//!    kinematics its joints (clamped and reported when out of reach); the grip gives the
//!    gripper's;
//! 5. slave forward kinematics of the measured joints gives `measured_cp`;
//! 6. the joint servos compute the actuator commands (zero, and the servos reset, without power);
//! 7. the plant integrates `substeps` fixed steps (10 kHz or faster) with the commands held.
//!
//! Time is the cycle count: the run is a pure function of the description, the operator's input
//! and the noise seed, so the same inputs give the same run, bit for bit.

use fulcrum_control::force_feedback::{
    Architecture, ForceAdmittance, PassivityController, WaveTransform, moved_setpoint, to_tool,
};
use fulcrum_control::supervisory::GoalMotion;
use fulcrum_control::teleop::{TeleopConfig, TeleopOutput, TeleopState};
use fulcrum_control::{
    Command, ControlDescription, ControlDescriptionError, OperatingState, Refusal, ServoBank, ServoBankState,
    StateMachine,
};
use fulcrum_kinematics::se3::Se3;
use fulcrum_kinematics::slave::NewtonOptions;
use fulcrum_kinematics::{KinematicsError, Robot, SlaveJoints};
use fulcrum_link::auth::Key;
use fulcrum_link::clock::ClockSync;
use fulcrum_link::message::TAXELS;
use fulcrum_link::sim::{SimLink, SimLinkState, SimTransport};
use fulcrum_link::{
    Direction, Feedback, Frame, LinkDescription, LinkDescriptionError, MasterCommand, Message, Receiver, Rejection,
    StateCommand, StateRequest, Transport,
};
use fulcrum_plant::master_device::HandIntent;
use fulcrum_plant::master_device::MasterState;
use fulcrum_plant::sensors::Calibration;
use fulcrum_plant::{Plant, PlantError, PlantInput, PlantReadings, PlantState};
use nalgebra::{Matrix3, Vector3, Vector6};
use serde::Serialize;

// The array the plant reads is the one the feedback carries.
const _: () = assert!(fulcrum_plant::tactile::TAXELS == TAXELS);

/// A spell of refused frames of one kind ends after this long without one (s).
pub const REJECTION_QUIET_S: f64 = 1.0;

/// Why the workstation could not be assembled.
#[derive(Debug, thiserror::Error)]
pub enum WorkstationError {
    /// The `[plant]` section was refused.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The `[control]` section was refused.
    #[error(transparent)]
    Control(#[from] ControlDescriptionError),
    /// The `[link]` section was refused.
    #[error(transparent)]
    Link(#[from] LinkDescriptionError),
    /// The plant's step does not divide the servo period.
    #[error(
        "`control.servo_rate_hz` = {servo_rate_hz}: the servo period must be a whole number of plant steps (plant.dt = {plant_dt} s)"
    )]
    Rate {
        /// Servo rate (Hz).
        servo_rate_hz: f64,
        /// Plant step (s).
        plant_dt: f64,
    },
    /// An analog sensor's calibration sweep did not determine its compensation.
    #[error("the calibration sweep of the {0} sensor is degenerate (check plant.sensors and control.calibration)")]
    Calibration(&'static str),
    /// The slave's home pose has no inverse kinematics.
    #[error("the slave's home pose is not reachable: {0}")]
    Home(KinematicsError),
}

/// The assembled workstation: every model, built once.
#[derive(Clone, Debug)]
pub struct Workstation {
    /// Kinematics of master and slave.
    pub robot: Robot,
    /// The physical plant.
    pub plant: Plant,
    /// The `[control]` section.
    pub control: ControlDescription,
    /// The joint servos.
    pub servos: ServoBank,
    /// The teleoperation mapping.
    pub teleop: TeleopConfig,
    /// Compensation of the roll's analog sensor.
    pub roll_calibration: Calibration,
    /// Compensation of the gripper's analog sensor.
    pub gripper_calibration: Calibration,
    /// Plant steps per servo cycle.
    pub substeps: u32,
    /// Servo period (s).
    pub dt: f64,
    /// Slave joints at the home pose.
    pub home: SlaveJoints,
    /// The slave's home pose `g_ft`.
    pub home_pose: Se3,
    /// The handle's pose at the master's zero configuration.
    pub handle_home: Se3,
    /// Handle axes to tool axes with the wrist straight (`v_tool = handle_to_tool v_handle`): the
    /// stylus along the gripper's axis.
    pub handle_to_tool: Matrix3<f64>,
    /// Gross-stage Newton options for `measured_cp`.
    pub newton: NewtonOptions,
    /// The in-process link's impairment (none by default).
    pub link: SimLink,
    /// The link's key: when set, both sides seal every frame and open every frame they take
    /// (`fulcrum_link::auth`).
    pub link_key: Option<Key>,
    /// The `[link]` section: supervision timeouts and staleness.
    pub link_description: LinkDescription,
}

/// Something that happened, for the log and the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// The operating state changed.
    State {
        /// Before.
        from: OperatingState,
        /// After.
        to: OperatingState,
    },
    /// Homing started.
    HomingStarted,
    /// The operator's emergency stop arrived over the link (the slave faults; its safety system
    /// cuts the power).
    EmergencyStop,
    /// Homing finished: `is_homed`.
    Homed,
    /// Teleoperation engaged.
    Engaged,
    /// Teleoperation disengaged (clutch released, pause, fault).
    Disengaged,
    /// Engagement refused.
    EngageRefused {
        /// Why.
        reason: String,
    },
    /// A command was refused by the state machine.
    CommandRefused {
        /// Why.
        reason: String,
    },
    /// Setpoints began to be clamped: the master asks for a pose the slave cannot reach.
    ClampStarted {
        /// Why the commanded pose is out of reach.
        reason: String,
    },
    /// Setpoints are reachable again.
    ClampEnded {
        /// Cycles that were clamped.
        cycles: u64,
    },
    /// The measured pose could not be computed this cycle.
    MeasuredPoseFailed {
        /// Why.
        reason: String,
    },
    /// The slave's receiver began, or stopped, refusing frames of one kind: a spell of refusals is
    /// logged when it begins and when a second has passed without one.
    FramesRejected {
        /// Why: authentication, malformed, replayed, reordered, stale, session.
        reason: &'static str,
        /// Refused: in the spell's first cycle, or (when it ends) in the whole spell.
        count: u64,
        /// Whether the spell has ended.
        ended: bool,
    },
    /// No valid command arrived for longer than the link's bound: the slave paused or faulted.
    LinkLost {
        /// How long the link had been silent (s).
        silence_s: f64,
        /// The state it put the slave in.
        response: OperatingState,
    },
}

/// An event and its cycle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimedEvent {
    /// Simulated time (s).
    pub time_s: f64,
    /// Servo cycle.
    pub cycle: u64,
    /// The event.
    #[serde(flatten)]
    pub event: Event,
}

/// Why a `servo_jp` was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ServoJpRefusal {
    /// Not ENABLED and homed.
    #[error("servo_jp refused in {0}: the slave must be ENABLED and homed")]
    State(OperatingState),
    /// Teleoperation owns the setpoints.
    #[error("servo_jp refused: teleoperation is engaged")]
    Teleoperated,
    /// The setpoint's pose cannot be computed, or puts a passive joint past its limit.
    #[error("servo_jp refused: {0}")]
    Pose(KinematicsError),
    /// Beyond a joint limit, or not finite.
    #[error("servo_jp refused: {joint} = {value} is outside [{min}, {max}]")]
    Limit {
        /// Joint.
        joint: &'static str,
        /// Value.
        value: f64,
        /// Lower limit.
        min: f64,
        /// Upper limit.
        max: f64,
    },
}

/// The master side's kinematics and torques for one cycle.
struct MasterOutput {
    handle: Se3,
    torques: [f64; 6],
    servo_cf: [f64; 6],
    measured_cv: [f64; 6],
    /// The force feedback's share of `torques` (the passivity controller's damping with it).
    feedback_torques: [f64; 6],
}

/// What the operator does in one cycle.
#[derive(Clone, Copy, Debug)]
pub struct OperatorInput {
    /// The hand on the handle.
    pub hand: HandIntent,
    /// Grip, 0 open to 1 closed.
    pub grip: f64,
    /// Clutch: whether teleoperation should be engaged.
    pub engage: bool,
    /// The supervisory mode's mark button, held: its press takes the handle's pose as the next
    /// goal (`control.force_feedback.supervisory_goals`). A scenario's hand never presses it.
    pub mark_goal: bool,
}

/// The whole changing state of the workstation: one value. The master side and the slave side
/// hold their own parts and meet only at the link, whose frames in flight are part of the value.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkstationState {
    /// Servo cycles done.
    pub cycle: u64,
    /// The link's clock less the cycle's time (s): 0 in process, where the link runs on simulated
    /// time; in the two-process mode each side sets it every cycle so that the link's clock is
    /// the wall clock (Unix time) that both sides share.
    pub link_epoch: f64,
    /// The surgeon's console.
    pub master: MasterSideState,
    /// The robot.
    pub slave: SlaveSideState,
    /// The link between them.
    pub link: SimLinkState,
}

/// What the master side (the console) holds: the master device with the hand on it, what its own
/// encoders give, and what the link last delivered from the slave.
#[derive(Clone, Debug, PartialEq)]
pub struct MasterSideState {
    /// The master device and the hand (their physics).
    pub device: MasterState,
    /// The handle pose by the master's forward kinematics of its encoders (`measured_cp`).
    pub master_cp: Se3,
    /// The master's motor torques this cycle (the handle's weight compensated, and the force
    /// feedback when it is on).
    pub torques: [f64; 6],
    /// CRTK `servo_cf`: the wrench the master's motors apply to the hand this cycle for force
    /// feedback, `(force, torque)` in the master's base frame about the handle point (N, N m);
    /// the weight compensation is not in it.
    pub servo_cf: [f64; 6],
    /// CRTK `measured_cv`: the handle's twist, `(linear, angular)` of the handle point in the
    /// master's base frame (m/s, rad/s), from the encoders.
    pub measured_cv: [f64; 6],
    /// The time-domain passivity approach's observer and controller at the hand's port (the
    /// `tdpa` architecture; it observes under every architecture with force feedback).
    pub passivity: PassivityController,
    /// Wave variables: the wave `u` this cycle's command carries (F, sqrt(W); zero otherwise).
    pub wave_out: [f64; 3],
    /// Wave variables: the arriving wave `v`, low-passed (F, sqrt(W)).
    pub wave_filtered: Vector3<f64>,
    /// Wave variables: the wave `v` of the feedback that arrived since it was last used, if one
    /// did. A cycle with none takes a zero wave, not the last one again: a wave used twice
    /// would carry its energy twice.
    pub wave_arrived: Option<[f64; 3]>,
    /// The console's tactile display: the slave's tactile array as the last feedback carried it
    /// (Pa, row by row).
    pub tactile_display: [f64; TAXELS],
    /// The supervisory mode: the goal the commands carry, its number and the handle's pose it
    /// was taken at (`None` with the clutch released).
    pub goal: Option<(u64, Se3)>,
    /// The supervisory mode: cycles since that goal was taken.
    pub goal_age: u64,
    /// The supervisory mode: whether the mark button was held last cycle (a goal is marked at
    /// its press, not while it is held).
    pub mark_held: bool,
    /// The supervisory mode: goals taken in this session (the last one's number).
    pub goals_sent: u64,
    /// The supervisory mode: the phantom handle, moving to each goal as the slave's tool moves
    /// to its image ([`fulcrum_control::supervisory`]; `None` with the clutch released).
    pub phantom: Option<Se3>,
    /// The supervisory mode: the tool's pose the console predicts (fulcrum frame): the slave's
    /// last reported setpoint moved by the phantom's motion since the command it answered.
    pub predicted_cp: Option<Se3>,
    /// The last command's sequence number.
    pub seq: u64,
    /// This run of the master side (a restarted master draws a new one).
    pub session: u64,
    /// The feedback's receiving end.
    pub receiver: Receiver,
    /// The slave as the console last heard of it.
    pub feedback: Option<Feedback>,
    /// The operator's presses not yet sent, in order.
    pub requests: std::collections::VecDeque<StateCommand>,
    /// The press being sent, repeated in every command until the feedback says it was applied.
    pub request: Option<StateRequest>,
    /// Presses sent in this session (the last one's number).
    pub requests_sent: u64,
    /// The last [`SENT_TIMES`] commands, oldest first: a feedback's echo of a send time is this
    /// side's own only if it is one of these, and position-position feedback sets the slave's
    /// pose against the handle's motion since the command the feedback answers.
    pub sent: std::collections::VecDeque<SentCommand>,
    /// The measure of the slave's clock against this side's ([`fulcrum_link::clock`]).
    pub clock: ClockSync,
}

/// Why a slave refused to engage with its master: one side runs wave variables and the other not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}", if *slave {
    "the slave runs wave variables (`wave`) and the master does not: both sides must say `wave`"
} else {
    "the master runs wave variables (`wave`) and the slave does not: both sides must say `wave`"
})]
pub struct WaveMismatch {
    /// Whether the slave is the side that runs wave variables.
    pub slave: bool,
}

/// What the master side remembers of a command it sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SentCommand {
    /// Its send time (this side's clock, s).
    pub time: f64,
    /// Its sequence number.
    pub seq: u64,
    /// The handle pose it carried (`servo_cp`, master base frame).
    pub handle: Se3,
    /// Whether it asked for the slave to follow (the clutch pressed).
    pub engage: bool,
    /// The supervisory mode's phantom handle when it was sent (the handle pose otherwise).
    pub phantom: Se3,
}

/// The command `seq` among those `sent` (consecutive, oldest first), if it is still remembered
/// and asked the slave to follow: a command sent with the clutch released moved no setpoint.
pub fn answered(sent: &std::collections::VecDeque<SentCommand>, seq: u64) -> Option<&SentCommand> {
    let first = sent.front()?.seq;
    let c = sent.get(usize::try_from(seq.checked_sub(first)?).ok()?)?;
    (c.seq == seq && c.engage).then_some(c)
}

/// How many of its commands the master side remembers: two seconds at 1 kHz, longer
/// than any round trip the robot file's staleness bound lets through.
pub const SENT_TIMES: usize = 2048;

/// What the slave side (the robot's controller) holds: its plant, servos, mapping, states, and
/// what the link last delivered from the master.
#[derive(Clone, Debug, PartialEq)]
pub struct SlaveSideState {
    /// The slave's plant.
    pub plant: PlantState,
    /// The joint servos.
    pub servo: ServoBankState,
    /// The teleoperation mapping.
    pub teleop: TeleopState,
    /// The slave's operating state.
    pub machine: StateMachine,
    /// Cycles of homing left.
    pub homing_left: u64,
    /// The clutch level last received (engagement is tried when it rises).
    pub engage_level: bool,
    /// The handle pose last received (`servo_cp`).
    pub master_cp: Se3,
    /// The grip last received, 0 open to 1 closed.
    pub grip: f64,
    /// Setpoints `l0 l1 l2 theta0 theta1 theta2 gripper` (`setpoint_js`).
    pub setpoint: [f64; 7],
    /// The slave pose setpoint (`setpoint_cp`).
    pub setpoint_cp: Se3,
    /// Compensated measurements (`measured_js`).
    pub measured: [f64; 7],
    /// The true joints at the instant the sensors were read (the simulation's ground truth).
    pub actual: [f64; 7],
    /// Forward kinematics of the measurements (`measured_cp`).
    pub measured_cp: Se3,
    /// CRTK `measured_cf`: the wrench the tissue applies to the tool, as the tool's force sensor
    /// read it at the end of the last cycle, `(force, torque)` in F about the tip (N, N m).
    pub measured_cf: [f64; 6],
    /// CRTK `measured_cv`: the tool tip's true twist at the end of the last cycle, `(linear,
    /// angular)` in F (m/s, rad/s); zero where the tissue and tip are not modelled.
    pub measured_cv: [f64; 6],
    /// Wave variables: the wave `u` of the command taken this cycle, if one was (a cycle with
    /// none takes a zero wave: a wave used twice would carry its energy twice).
    pub wave_arrived: Option<[f64; 3]>,
    /// Whether the master runs wave variables, as its last command said (`None` before any): a
    /// slave of the other kind refuses to engage with it.
    pub master_waves: Option<bool>,
    /// Wave variables: that wave low-passed (F, sqrt(W)).
    pub wave_filtered: Vector3<f64>,
    /// Wave variables: the wave `v` the feedback carries back (F, sqrt(W); zero otherwise).
    pub wave_out: [f64; 3],
    /// Wave variables: the tool position the waves have moved it to while engaged (F, m).
    pub wave_position: Option<Vector3<f64>>,
    /// The tactile array at the jaws' tip as read at the end of the last cycle: each taxel's
    /// pressure, row by row (Pa; `fulcrum_plant::tactile`); zero without tissue or contact.
    pub tactile: [f64; TAXELS],
    /// Four channels: the hand's force on the handle that the last command carried (master base
    /// frame, N; `None` when the master does not send it).
    pub hand_force: Option<[f64; 3]>,
    /// Four channels: the offset of the tool's position setpoint from the master's mapped
    /// position that the admittance on the force error has reached (F, m; zero disengaged).
    pub force_offset: Vector3<f64>,
    /// The supervisory mode: the setpoint reached the goal of the last command taken.
    pub goal_reached: bool,
    /// Whether the last cycle's forward kinematics of the measurements failed.
    pub measured_pose_failed: bool,
    /// Warm start of the gross-stage Newton.
    pub theta_f: [f64; 4],
    /// Actuator commands: V for `l0 l1 l2 theta0 theta2`, Pa for `theta1` and the gripper.
    pub command: [f64; 7],
    /// Whether this cycle's setpoint was clamped.
    pub clamped: bool,
    /// Consecutive clamped cycles.
    pub clamp_run: u64,
    /// The sensor lines as read this cycle (after any injected fault).
    pub readings: PlantReadings,
    /// Faults injected on the sensor lines (none in normal operation).
    pub line_fault: LineFault,
    /// The commands' receiving end.
    pub receiver: Receiver,
    /// The last feedback's sequence number.
    pub seq: u64,
    /// Engagements refused (wrapping), for the console.
    pub engage_refusals: u8,
    /// Times the link's silence paused the slave.
    pub link_pauses: u64,
    /// Times the link's silence put the slave in FAULT.
    pub link_faults: u64,
    /// The last operator request number applied, in the master side's current session.
    pub request_applied: u64,
    /// The session that number belongs to.
    pub request_session: Option<u64>,
    /// The receiver's counts at the last cycle, and each reason's current spell of refusals (in
    /// [`fulcrum_link::receiver::Rejected::by_reason`]'s order), for the log.
    pub rejected_seen: (fulcrum_link::receiver::Rejected, [Option<RefusalSpell>; 6]),
}

/// A spell of refusing frames of one kind.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefusalSpell {
    /// The receiver's count of the kind before the spell.
    pub from: u64,
    /// When it began (s).
    pub began: f64,
    /// When the last frame of the kind was refused (s).
    pub last: f64,
}

/// Faults on the sensor lines between the plant and the computers that read them: what a broken
/// wire, a failed encoder or a noisy ground does. Both the controller and the safety monitor read
/// these lines; the monitor's redundant joint-side sensors are on lines of their own.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineFault {
    /// Counts added to each encoder line (a jump: missed or spurious counts).
    pub count_offset: [i64; 5],
    /// An encoder line frozen at a count (stuck).
    pub count_frozen: [Option<i64>; 5],
    /// An analog line (roll, gripper) forced to a voltage (0 V: a dropout) or to NaN.
    pub analog_forced: [Option<f64>; 2],
    /// Extra noise on an analog line (V, standard deviation).
    pub analog_noise: [f64; 2],
    /// Offset on an analog line (V).
    pub analog_offset: [f64; 2],
}

impl LineFault {
    /// Applies the fault to one cycle's readings; the extra noise is a deterministic function of
    /// the cycle.
    #[inline]
    pub fn apply(&self, r: &mut PlantReadings, cycle: u64) {
        if *self == Self::default() {
            return;
        }
        for k in 0..5 {
            r.counts[k] = self.count_frozen[k].unwrap_or(r.counts[k] + self.count_offset[k]);
        }
        let mut v = [r.roll_volts, r.gripper_volts];
        for (i, v) in v.iter_mut().enumerate() {
            if self.analog_noise[i] > 0.0 {
                // A uniform deviate of unit variance from a hash of the cycle and the line.
                let mut x =
                    cycle.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (i as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                x ^= x >> 31;
                x = x.wrapping_mul(0x94D0_49BB_1331_11EB);
                x ^= x >> 29;
                let u = (x >> 11) as f64 / (1u64 << 53) as f64;
                *v += self.analog_noise[i] * 3f64.sqrt() * (2.0 * u - 1.0);
            }
            *v += self.analog_offset[i];
            if let Some(f) = self.analog_forced[i] {
                *v = f;
            }
        }
        r.roll_volts = v[0];
        r.gripper_volts = v[1];
    }
}

/// A stage of the slave side's cycle between its control program and its plant (Fig. 11): it
/// judges the setpoints, shapes the servos' commands and gates the power stage at every plant
/// step. The safety system is one ([`crate::safety::SafeWorkstation`]); [`NoSafety`], the paper's
/// Fig. 12 as built, passes everything through. The cycle, and its one loop of plant steps, is
/// [`Workstation::slave_cycle_with`]; every method but [`SlaveStage::workstation`] passes through
/// by default.
pub trait SlaveStage {
    /// The slave side's whole state: the workstation's and the stage's own.
    type State;

    /// The workstation's part of the state.
    fn workstation(s: &mut Self::State) -> &mut WorkstationState;

    /// The cycle begins at `t` (s): faults strike here. Whether the control program runs (a hung
    /// one does not).
    fn begin(&self, _s: &mut Self::State, _t: f64) -> bool {
        true
    }

    /// The control program planned (`ran`), or only the lines were read: the stage may change
    /// the setpoints and the operating state before the servos act.
    fn judge(&self, _s: &mut Self::State, _t: f64, _ran: bool, _events: &mut Vec<TimedEvent>) {}

    /// The servos' commands for the cycle, as the stage passes them on.
    fn shape(&self, _s: &mut Self::State, u: PlantInput) -> PlantInput {
        u
    }

    /// The input the power stage holds when the control program did not run (`None`: the servos
    /// compute one).
    fn held(&self, _s: &mut Self::State) -> Option<PlantInput> {
        None
    }

    /// The cycle's input as the amplifiers deliver it (a failed amplifier changes it).
    fn actuate(&self, _s: &mut Self::State, _t: f64, u: PlantInput) -> PlantInput {
        u
    }

    /// One plant step at `tp` (s): the stage may cut the power stage or add external forces.
    fn substep(&self, _s: &mut Self::State, _tp: f64, _u: &mut PlantInput, _events: &mut Vec<TimedEvent>) {}

    /// The cycle's plant steps are done.
    fn end(&self, _s: &mut Self::State) {}
}

/// The slave side without a safety system: the paper's Fig. 12 as built.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoSafety;

impl SlaveStage for NoSafety {
    type State = WorkstationState;

    fn workstation(s: &mut WorkstationState) -> &mut WorkstationState {
        s
    }
}

impl Workstation {
    /// Assembles the workstation from a robot, refusing a bad `[plant]` or `[control]` section.
    pub fn new(robot: Robot) -> Result<Self, WorkstationError> {
        let plant = Plant::new(&robot.description)?;
        let control = ControlDescription::from_table(robot.description.control.as_ref())?;
        let link_description = LinkDescription::from_table(robot.description.link.as_ref())?;
        let period = control.servo_period();
        let ratio = period / plant.description.dt;
        let substeps = ratio.round();
        if !(substeps >= 1.0 && (ratio - substeps).abs() < 1e-9 * ratio) {
            return Err(WorkstationError::Rate {
                servo_rate_hz: control.servo_rate_hz,
                plant_dt: plant.description.dt,
            });
        }
        let mut home = robot.slave.ik(&robot.slave.home_pose(), None).map_err(WorkstationError::Home)?.joints;
        home.theta2 = control.home_wrist_yaw_deg.to_radians();
        robot.slave.check_limits(&home).map_err(WorkstationError::Home)?;
        let home_pose = robot.slave.fk(&home, None, &NewtonOptions::default()).map_err(WorkstationError::Home)?.g_ft;
        let handle_home = robot.master.fk(&[0.0; 6]);
        let (teleop, handle_to_tool) = Self::mapping(&control, &home, &home_pose, &handle_home, control.r_fm());
        let sensors = &plant.description.sensors;
        let c = &control.calibration;
        let roll_calibration = Calibration::by_sweep(&sensors.roll_sensor, plant.roll.d.range, c.points, c.averages, 1)
            .ok_or(WorkstationError::Calibration("roll"))?;
        let gripper_calibration =
            Calibration::by_sweep(&sensors.gripper_sensor, plant.gripper.d.range, c.points, c.averages, 2)
                .ok_or(WorkstationError::Calibration("gripper"))?;
        Ok(Self {
            servos: ServoBank { gains: control.gains() },
            robot,
            plant,
            control,
            teleop,
            roll_calibration,
            gripper_calibration,
            substeps: substeps as u32,
            dt: period,
            home,
            home_pose,
            handle_home,
            handle_to_tool,
            newton: NewtonOptions::default(),
            link: SimLink::default(),
            link_key: None,
            link_description,
        })
    }

    /// The teleoperation mapping for a master-to-fulcrum rotation `r_fm`, and the handle-to-tool
    /// rotation of the straight wrist.
    fn mapping(
        control: &ControlDescription,
        home: &SlaveJoints,
        home_pose: &Se3,
        handle_home: &Se3,
        r_fm: Matrix3<f64>,
    ) -> (TeleopConfig, Matrix3<f64>) {
        // Orientation alignment: the handle at the master's zero configuration asks for the tool
        // at the slave's home orientation (the stylus axis along the gripper's).
        let r_handle_tool: Matrix3<f64> = (r_fm * handle_home.r).transpose() * home_pose.r;
        // The tool at home with the wrist straight: theta_s5 = theta2 turns about the tool's y last
        // but one (eq. (3)), so the straight tool is the home tool turned back by the home yaw.
        let r_straight = home_pose.r * fulcrum_kinematics::se3::rot_y(-home.theta2);
        let handle_to_tool = r_straight.transpose() * r_fm * handle_home.r;
        let teleop = TeleopConfig {
            r_fm,
            r_handle_tool,
            position_scale: control.teleop.position_scale,
            engage_tolerance: control.teleop.engage_tolerance_deg.to_radians(),
        };
        (teleop, handle_to_tool)
    }

    /// Maps the master's motion to the fulcrum frame by `r_fm` in place of the robot file's
    /// `control.teleop.master_to_fulcrum_deg` (a setup's mapping through its endoscope); the
    /// handle at the master's zero configuration still asks for the tool at home.
    pub fn remap(&mut self, r_fm: Matrix3<f64>) {
        (self.teleop, self.handle_to_tool) =
            Self::mapping(&self.control, &self.home, &self.home_pose, &self.handle_home, r_fm);
    }

    /// The workstation powered off at the home pose, the master at its zero configuration; the
    /// analog sensors' noise from `seed`.
    pub fn initial_state(&self, seed: u64) -> WorkstationState {
        let plant = self.plant.rest(&self.home, seed);
        let j = self.home;
        let gripper = self.plant.gripper.d.range[0];
        let joints = [j.l0, j.l1, j.l2, j.theta0, j.theta1, j.theta2, gripper];
        let theta_f = self
            .robot
            .slave
            .fk(&j, None, &self.newton)
            .map(|fk| fk.theta_f)
            .unwrap_or_else(|_| self.robot.slave.cold_start());
        WorkstationState {
            cycle: 0,
            link_epoch: 0.0,
            master: MasterSideState {
                device: MasterState::default(),
                master_cp: self.handle_home,
                torques: [0.0; 6],
                servo_cf: [0.0; 6],
                measured_cv: [0.0; 6],
                passivity: Default::default(),
                wave_out: [0.0; 3],
                wave_filtered: Vector3::zeros(),
                wave_arrived: None,
                tactile_display: [0.0; TAXELS],
                goal: None,
                goal_age: 0,
                mark_held: false,
                goals_sent: 0,
                phantom: None,
                predicted_cp: None,
                seq: 0,
                session: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5E55_1011,
                receiver: Receiver::default(),
                feedback: None,
                requests: std::collections::VecDeque::with_capacity(8),
                request: None,
                requests_sent: 0,
                sent: std::collections::VecDeque::with_capacity(SENT_TIMES),
                clock: ClockSync::default(),
            },
            slave: SlaveSideState {
                plant,
                servo: ServoBankState::default(),
                teleop: TeleopState::default(),
                machine: StateMachine::default(),
                homing_left: 0,
                engage_level: false,
                master_cp: self.handle_home,
                grip: 0.0,
                setpoint: joints,
                setpoint_cp: self.home_pose,
                measured: joints,
                actual: joints,
                measured_cp: self.home_pose,
                measured_cf: [0.0; 6],
                measured_cv: [0.0; 6],
                wave_arrived: None,
                master_waves: None,
                wave_filtered: Vector3::zeros(),
                wave_out: [0.0; 3],
                wave_position: None,
                hand_force: None,
                force_offset: Vector3::zeros(),
                tactile: [0.0; TAXELS],
                goal_reached: false,
                measured_pose_failed: false,
                theta_f,
                command: [0.0; 7],
                clamped: false,
                clamp_run: 0,
                readings: PlantReadings { counts: [0; 5], roll_volts: 0.0, gripper_volts: 0.0 },
                line_fault: LineFault::default(),
                receiver: Receiver::default(),
                seq: 0,
                engage_refusals: 0,
                link_pauses: 0,
                link_faults: 0,
                request_applied: 0,
                request_session: None,
                rejected_seen: Default::default(),
            },
            link: SimLinkState::new(seed),
        }
    }

    /// Simulated time of a state (s).
    pub fn time(&self, s: &WorkstationState) -> f64 {
        s.cycle as f64 * self.dt
    }

    /// The link's clock (s): what messages are stamped with and judged stale by.
    pub fn link_time(&self, s: &WorkstationState) -> f64 {
        s.link_epoch + self.time(s)
    }

    /// The operator presses a button of the console: the master side sends it to the slave, after
    /// the presses before it have been applied. The emergency stop goes at once, in place of the
    /// press in flight and of every press waiting.
    pub fn request(&self, s: &mut WorkstationState, c: StateCommand) {
        let m = &mut s.master;
        if c == StateCommand::EmergencyStop {
            m.requests.clear();
            m.requests_sent += 1;
            m.request = Some(StateRequest { command: c, number: m.requests_sent });
        } else {
            m.requests.push_back(c);
        }
    }

    /// The true joint positions of the plant, `l0 l1 l2 theta0 theta1 theta2 gripper`: what the
    /// tracking error is measured on.
    pub fn actual(s: &WorkstationState) -> [f64; 7] {
        let p = &s.slave.plant;
        [
            p.linear[0].position,
            p.linear[1].position,
            p.linear[2].position,
            p.tool_roll.position,
            p.roll.position,
            p.wrist_yaw.position,
            p.gripper.position,
        ]
    }

    fn event(&self, s: &WorkstationState, events: &mut Vec<TimedEvent>, event: Event) {
        events.push(TimedEvent { time_s: self.time(s), cycle: s.cycle, event });
    }

    /// Applies an operator's command to the slave, with its side effects; refused commands are
    /// reported as events and returned.
    pub fn command(&self, s: &mut WorkstationState, c: Command, events: &mut Vec<TimedEvent>) -> Result<(), Refusal> {
        let before = s.slave.machine;
        if let Err(r) = s.slave.machine.command(c) {
            self.event(s, events, Event::CommandRefused { reason: r.to_string() });
            return Err(r);
        }
        match c {
            Command::Home => {
                s.slave.homing_left = (self.control.homing_duration / self.dt).round() as u64;
                self.event(s, events, Event::HomingStarted);
            }
            Command::Engage => {
                // The slave stays where it is held: the anchor is the pose of the setpoint the
                // servos hold (not the measured pose, which carries the tracking error and the
                // analog sensors' noise), so engaging again moves nothing.
                let joints = SlaveJoints::from_array(std::array::from_fn(|k| s.slave.setpoint[k]));
                let tool = match self.robot.slave.fk(&joints, Some(&s.slave.theta_f), &self.newton) {
                    Ok(fk) => fk.g_ft,
                    Err(_) => s.slave.measured_cp,
                };
                // Wave variables change what both sides do: a slave that would hold still for
                // want of waves, or ignore the waves it is sent, does not engage.
                let waves = self.control.force_feedback.architecture == Architecture::Wave;
                let kinds = match s.slave.master_waves {
                    Some(master) if master != waves => Err(WaveMismatch { slave: waves }),
                    _ => Ok(()),
                };
                match kinds.map_err(|e| e.to_string()).and_then(|()| {
                    self.teleop
                        .engage(&mut s.slave.teleop, &self.robot.slave, &s.slave.master_cp, &tool, &joints)
                        .map_err(|e| e.to_string())
                }) {
                    Ok(()) => {
                        s.slave.setpoint_cp = tool;
                        self.event(s, events, Event::Engaged);
                    }
                    Err(e) => {
                        s.slave.machine.teleop_engaged = false;
                        s.slave.engage_refusals = s.slave.engage_refusals.wrapping_add(1);
                        self.event(s, events, Event::EngageRefused { reason: e });
                    }
                }
            }
            _ => {}
        }
        self.after_transition(s, &before, events);
        Ok(())
    }

    /// A fault (the safety monitor's stop, the watchdog's power cut): FAULT, teleoperation
    /// disengaged, both logged. The one path by which the slave enters FAULT.
    pub fn fault(&self, s: &mut WorkstationState, events: &mut Vec<TimedEvent>) {
        let before = s.slave.machine;
        s.slave.machine.fault();
        self.after_transition(s, &before, events);
    }

    fn after_transition(&self, s: &mut WorkstationState, before: &StateMachine, events: &mut Vec<TimedEvent>) {
        if before.state != s.slave.machine.state {
            self.event(s, events, Event::State { from: before.state, to: s.slave.machine.state });
        }
        if before.teleop_engaged && !s.slave.machine.teleop_engaged {
            self.teleop.disengage(&mut s.slave.teleop);
            self.event(s, events, Event::Disengaged);
        }
    }

    /// CRTK `servo_jp`: a joint setpoint `l0 l1 l2 theta0 theta1 theta2 gripper` for the servos,
    /// accepted only when ENABLED, homed and not teleoperated, and only within the joint limits.
    pub fn servo_jp(&self, s: &mut WorkstationState, setpoint: &[f64; 7]) -> Result<(), ServoJpRefusal> {
        self.servo_jp_accepts(s, setpoint)?;
        // The actuated limits allow configurations that pull the tool out of the trocar or swing
        // a passive joint past its stop: the setpoint's forward kinematics and passive joints too.
        let j = SlaveJoints::from_array(std::array::from_fn(|k| setpoint[k]));
        let fk =
            self.robot.slave.fk_retrying(&j, Some(&s.slave.theta_f), &self.newton).map_err(ServoJpRefusal::Pose)?;
        self.robot.slave.check_passive(&fk.theta_f).map_err(ServoJpRefusal::Pose)?;
        s.slave.setpoint = *setpoint;
        // CRTK: `setpoint_cp` is the pose of the setpoint the servos hold.
        s.slave.setpoint_cp = fk.g_ft;
        Ok(())
    }

    /// [`Workstation::servo_jp`] of a setpoint whose pose is known: the joints the slave's inverse
    /// kinematics `ik` gave for `pose`, the gripper `gripper`. Refused as `servo_jp` refuses: the
    /// state, the joint limits, and the passive joints, checked on the inverse kinematics' own
    /// gross-stage solution (`theta_f`, closed form) rather than on a Newton solve of the forward
    /// kinematics; `setpoint_cp` is `pose` (which the forward kinematics of the joints gives back
    /// to the Newton solve's tolerance).
    pub fn servo_jp_solved(
        &self,
        s: &mut WorkstationState,
        ik: &fulcrum_kinematics::slave::SlaveIk,
        gripper: f64,
        pose: &Se3,
    ) -> Result<(), ServoJpRefusal> {
        let j = ik.joints.to_array();
        let setpoint = [j[0], j[1], j[2], j[3], j[4], j[5], gripper];
        self.servo_jp_accepts(s, &setpoint)?;
        // Whoever built `ik`, a passive joint past its stop is refused (a NaN angle too).
        self.robot.slave.check_passive(&ik.theta_f).map_err(ServoJpRefusal::Pose)?;
        s.slave.setpoint = setpoint;
        s.slave.setpoint_cp = *pose;
        Ok(())
    }

    /// `servo_jp`'s checks of the state and the joint limits.
    fn servo_jp_accepts(&self, s: &WorkstationState, setpoint: &[f64; 7]) -> Result<(), ServoJpRefusal> {
        if s.slave.machine.state != OperatingState::Enabled || !s.slave.machine.is_homed || s.slave.machine.is_busy {
            return Err(ServoJpRefusal::State(s.slave.machine.state));
        }
        if s.slave.machine.teleop_engaged {
            return Err(ServoJpRefusal::Teleoperated);
        }
        let l = &self.robot.slave.limits;
        for (k, v) in setpoint.iter().enumerate() {
            let [lo, hi] = if k < 6 { l[k] } else { self.plant.gripper.d.range };
            if !(v.is_finite() && *v >= lo && *v <= hi) {
                return Err(ServoJpRefusal::Limit {
                    joint: fulcrum_control::SERVO_JOINTS[k],
                    value: *v,
                    min: lo,
                    max: hi,
                });
            }
        }
        Ok(())
    }

    /// Reads and compensates the slave's sensors: `measured_js`.
    #[inline]
    pub fn measure(&self, s: &mut WorkstationState) -> [f64; 7] {
        let mut r = self.plant.read(&mut s.slave.plant, self.dt);
        s.slave.line_fault.apply(&mut r, s.cycle);
        s.slave.readings = r;
        let se = &self.plant.description.sensors;
        let ax = &self.plant.axes;
        [
            se.linear_encoder.joint_position(r.counts[0], ax.linear[0].d.transmission.ratio),
            se.linear_encoder.joint_position(r.counts[1], ax.linear[1].d.transmission.ratio),
            se.linear_encoder.joint_position(r.counts[2], ax.linear[2].d.transmission.ratio),
            se.tool_roll_encoder.joint_position(r.counts[3], ax.tool_roll.d.transmission.ratio),
            self.roll_calibration.position(r.roll_volts),
            se.wrist_yaw_encoder.joint_position(r.counts[4], ax.wrist_yaw.d.transmission.ratio),
            self.gripper_calibration.position(r.gripper_volts),
        ]
    }

    /// The master side's kinematics and motor torques for a cycle: the handle pose, its twist
    /// (`measured_cv`), the torques (compensation of the handle's weight, plus `hand`, the force
    /// feedback's wrench on the hand, master base frame about the handle point) and the wrench
    /// those torques apply to the hand (`servo_cf`). The feedback's joint torques are scaled down
    /// together (direction kept) so that no actuated joint passes its motor's limit with the
    /// compensation; the unactuated joints carry none, so `servo_cf` is the wrench the actuated
    /// torques make (`J_s^-T tau`), not the one asked for. With `pc` (the `tdpa` architecture) the
    /// passivity controller then shapes those torques, within the motors' room.
    #[inline]
    fn master_torques(
        &self,
        q: &[f64; 6],
        qd: &[f64; 6],
        pc: Option<&mut PassivityController>,
        hand: impl FnOnce(&Se3, &[f64; 6]) -> Option<[f64; 6]>,
    ) -> MasterOutput {
        let (g, js) = self.robot.master.fk_jacobian_space(q);
        let d = &self.plant.master.d;
        let actuated = self.robot.master.actuated;
        let about_origin = |f: Vector3<f64>, m: Vector3<f64>| {
            let m0 = g.p.cross(&f) + m;
            Vector6::new(f.x, f.y, f.z, m0.x, m0.y, m0.z)
        };
        let f = -Vector3::from(d.gravity) * d.handle_mass;
        let tau_g = js.transpose() * about_origin(f, Vector3::zeros());
        let mut torques: [f64; 6] = std::array::from_fn(|i| if actuated[i] { tau_g[i] } else { 0.0 });
        let tw = js * Vector6::from(*qd);
        let w = Vector3::new(tw[3], tw[4], tw[5]);
        let v = Vector3::new(tw[0], tw[1], tw[2]) + w.cross(&g.p);
        let measured_cv = [v.x, v.y, v.z, w.x, w.y, w.z];
        let mut servo_cf = [0.0; 6];
        let mut feedback_torques = [0.0; 6];
        if let Some(h) = hand(&g, &measured_cv) {
            let tau = js.transpose() * about_origin(Vector3::new(h[0], h[1], h[2]), Vector3::new(h[3], h[4], h[5]));
            let mut tau_f = Vector6::from_fn(|i, _| if actuated[i] { tau[i] } else { 0.0 });
            let room = |i: usize, torques: &[f64; 6]| (d.motor_limit[i] - torques[i].abs()).max(0.0);
            let mut scale: f64 = 1.0;
            for i in 0..6 {
                if tau_f[i] != 0.0 {
                    scale = scale.min(room(i, &torques) / tau_f[i].abs());
                }
            }
            if scale.is_finite() && tau_f.iter().all(|x| x.is_finite()) {
                tau_f *= scale;
            } else {
                tau_f = Vector6::zeros();
            }
            // The passivity controller on what the motors can render, its damping within their
            // room too.
            if let Some(pc) = pc {
                let alpha_max: [f64; 6] = std::array::from_fn(|i| {
                    if actuated[i] { self.control.force_feedback.damping_max * d.inertia[i] / self.dt } else { 0.0 }
                });
                let t = pc.control(&tau_f.into(), qd, self.dt, &alpha_max);
                tau_f = Vector6::from_fn(|i, _| t[i].clamp(-room(i, &torques), room(i, &torques)));
            }
            // Nothing to render (free motion under pf) costs no solve.
            if tau_f != Vector6::zeros() {
                feedback_torques = tau_f.into();
                for i in 0..6 {
                    torques[i] += tau_f[i];
                }
                // The wrench the actuated torques apply, about the handle point.
                if let Some(ws) = js.transpose().lu().solve(&tau_f) {
                    let f = Vector3::new(ws[0], ws[1], ws[2]);
                    let m = Vector3::new(ws[3], ws[4], ws[5]) - g.p.cross(&f);
                    servo_cf = [f.x, f.y, f.z, m.x, m.y, m.z];
                }
            }
        }
        MasterOutput { handle: g, torques, servo_cf, measured_cv, feedback_torques }
    }

    /// The wrench the force feedback asks the master to apply to the hand this cycle (master base
    /// frame, about the handle point), from the slave's last feedback; `None` without feedback,
    /// or while the clutch is released or teleoperation is not engaged (the master is then free).
    /// Under wave variables, from the handle's twist `v` and the wave that arrived, with the wave
    /// `u` to send in `wave_out` (zero when nothing is rendered). Under position-position, from
    /// the slave's measured pose against where the handle is now, `answered` being the handle
    /// pose of the command the feedback answers ([`answered_handle`]; without it, the slave's own
    /// setpoint: position-error).
    fn feedback_wrench(
        &self,
        fb: Option<&Feedback>,
        input: &OperatorInput,
        handle: &Se3,
        v: &[f64; 6],
        wave: (&mut [f64; 3], &mut Vector3<f64>, Option<[f64; 3]>),
        answered: Option<Se3>,
    ) -> Option<[f64; 6]> {
        let ff = &self.control.force_feedback;
        let (wave_out, filtered, arrived) = wave;
        *wave_out = [0.0; 3];
        let Some(fb) = fb.filter(|fb| ff.architecture.renders() && input.engage && fb.teleop_engaged) else {
            *filtered = Vector3::zeros();
            return None;
        };
        if ff.architecture == Architecture::Wave {
            // In F, slave-side units: the handle's velocity mapped as the teleoperation maps it.
            let r_fm = &self.teleop.r_fm;
            let (xd_m, _) = to_tool(v, r_fm, self.teleop.position_scale);
            let arrived = Vector3::from(arrived.unwrap_or_default());
            WaveTransform::filter(filtered, &arrived, ff.wave_filter_hz, self.dt);
            let (f_m, u_m) = WaveTransform { b: ff.wave_impedance }.master(&xd_m, filtered);
            if !(f_m.iter().chain(u_m.iter()).all(|x| x.is_finite())) {
                return None;
            }
            *wave_out = u_m.into();
            // The operator pushes with f_m; the master pushes back on the hand, turned, scaled
            // and bounded as any other architecture's wrench.
            let stylus = handle.r.column(1).into_owned();
            return Some(ff.hand_wrench(&[-f_m.x, -f_m.y, -f_m.z, 0.0, 0.0, 0.0], r_fm, &stylus));
        }
        let setpoint = match (ff.architecture, answered) {
            (Architecture::PositionPosition | Architecture::FourChannel, Some(then)) => {
                moved_setpoint(&fb.setpoint_cp, &then, handle, &self.teleop.r_fm, self.teleop.position_scale)
            }
            _ => fb.setpoint_cp,
        };
        let slave = ff.slave_wrench(&fb.measured_cp, &setpoint, &fb.measured_cf);
        let slave = ff.with_pp_damping(slave, v, &self.teleop.r_fm, self.teleop.position_scale);
        let stylus = handle.r.column(1).into_owned();
        Some(ff.hand_wrench(&slave, &self.teleop.r_fm, &stylus))
    }

    /// One servo cycle of both sides, then `substeps` plant steps of each device:
    ///
    /// 1. the master side reads its encoders, computes the handle pose and its motor torques, and
    ///    sends its command (`servo_cp`, grip, clutch level); it takes the slave's feedback;
    /// 2. the slave side takes the commands the link delivered, supervises the link, and plans
    ///    and servos on the latest ([`Workstation::plan`], [`Workstation::servo`]); it sends its
    ///    feedback;
    /// 3. the slave's plant and the master device integrate, each with its own inputs.
    pub fn cycle(&self, s: &mut WorkstationState, input: &OperatorInput, events: &mut Vec<TimedEvent>) {
        self.cycle_with(&NoSafety, s, input, events);
    }

    /// [`Workstation::cycle`] with a stage between the slave's control program and its plant
    /// (the safety system: [`crate::safety::SafeWorkstation`]).
    pub fn cycle_with<G: SlaveStage>(
        &self,
        stage: &G,
        s: &mut G::State,
        input: &OperatorInput,
        events: &mut Vec<TimedEvent>,
    ) {
        // The console runs on its own computer: a hung slave controller does not stop it.
        self.master_side(G::workstation(s), input);
        self.slave_cycle_with(stage, s, events);
        let ws = G::workstation(s);
        self.step_master_device(ws, input);
        ws.cycle += 1;
    }

    /// The slave side's cycle without the safety system (the paper's Fig. 12 as built): its
    /// control program, its feedback, its plant's steps. It does not advance the cycle count.
    pub fn slave_cycle(&self, s: &mut WorkstationState, events: &mut Vec<TimedEvent>) {
        self.slave_cycle_with(&NoSafety, s, events);
    }

    /// The slave side's servo cycle, as the robot's computers run it (the whole of the
    /// `fulcrum slave` process's cycle), with `stage` in it:
    ///
    /// 1. the stage begins the cycle ([`SlaveStage::begin`]) and says whether the control program
    ///    runs;
    /// 2. the control program plans ([`Workstation::plan`]: sensors, the link's commands, states,
    ///    mapping, IK), or, when it does not run, only the lines are read;
    /// 3. the stage judges the setpoints ([`SlaveStage::judge`]);
    /// 4. the servos act on them ([`Workstation::servo`]) and the stage shapes their commands, and
    ///    the feedback is sent; a control program that did not run leaves the stage's held input;
    /// 5. the plant steps `substeps` times, the stage gating each step's input
    ///    ([`SlaveStage::substep`]).
    ///
    /// It does not advance the cycle count.
    pub fn slave_cycle_with<G: SlaveStage>(&self, stage: &G, s: &mut G::State, events: &mut Vec<TimedEvent>) {
        let t = self.time(G::workstation(s));
        let runs = stage.begin(s, t);
        if runs {
            self.plan(G::workstation(s), events);
        } else {
            let _ = self.measure(G::workstation(s));
        }
        stage.judge(s, t, runs, events);
        let u = if runs {
            let u = self.servo(G::workstation(s));
            let u = stage.shape(s, u);
            // The feedback carries the setpoint the stage passed on.
            self.send_feedback(G::workstation(s));
            u
        } else {
            match stage.held(s) {
                Some(u) => u,
                None => self.servo(G::workstation(s)),
            }
        };
        let u = stage.actuate(s, t, u);
        let dt = self.plant.description.dt;
        for i in 0..self.substeps {
            let mut pi = u;
            stage.substep(s, t + i as f64 * dt, &mut pi, events);
            self.plant.step(&mut G::workstation(s).slave.plant, &pi);
        }
        stage.end(s);
    }

    /// The slave side's control program (steps 1 to 6): sensors, the link, states, mapping,
    /// slave IK, slave FK, servos. Returns the slave plant's input for the cycle.
    #[inline]
    pub fn control(&self, s: &mut WorkstationState, events: &mut Vec<TimedEvent>) -> PlantInput {
        self.plan(s, events);
        self.servo(s)
    }

    /// The link as a transport, on the state's frames in flight.
    fn transport<'a>(&'a self, s: &'a mut WorkstationState) -> SimTransport<'a> {
        SimTransport { link: &self.link, state: &mut s.link }
    }

    /// The master side's cycle: its encoders (read exactly), the handle pose by master forward
    /// kinematics, the motor torques (the handle's weight compensated: the paper's master
    /// renders no force feedback, Fig. 12), the command to the slave, and the slave's feedback.
    pub fn master_side(&self, s: &mut WorkstationState, input: &OperatorInput) {
        let t = self.link_time(s);
        let m = &mut s.master;
        let pc = (self.control.force_feedback.architecture == Architecture::Tdpa).then_some(&mut m.passivity);
        let wave = (&mut m.wave_out, &mut m.wave_filtered, m.wave_arrived.take());
        let then = m.feedback.as_ref().and_then(|fb| answered(&m.sent, fb.acknowledged)).map(|c| c.handle);
        let out = self.master_torques(&m.device.q, &m.device.qd, pc, |g, v| {
            self.feedback_wrench(m.feedback.as_ref(), input, g, v, wave, then)
        });
        let handle = out.handle;
        m.master_cp = handle;
        m.torques = out.torques;
        m.servo_cf = out.servo_cf;
        m.measured_cv = out.measured_cv;
        if self.control.force_feedback.on() {
            m.passivity.observe(&out.feedback_torques, &m.device.qd, self.dt);
        }
        s.master.seq += 1;
        // The press in flight is done once the slave says it applied it; then the next.
        let m = &mut s.master;
        if let (Some(r), Some(fb)) = (m.request, &m.feedback)
            && fb.request_applied >= r.number
        {
            m.request = None;
        }
        if m.request.is_none()
            && let Some(c) = m.requests.pop_front()
        {
            m.requests_sent += 1;
            m.request = Some(StateRequest { command: c, number: m.requests_sent });
        }
        let supervisory = self.control.force_feedback.architecture == Architecture::Supervisory;
        if supervisory {
            self.next_goal(&mut s.master, &handle, input.engage, input.mark_goal);
        }
        let goal = s.master.goal.filter(|_| supervisory);
        let cmd = MasterCommand {
            seq: s.master.seq,
            time: t,
            servo_cp: goal.map_or(handle, |(_, g)| g),
            grip: input.grip,
            engage: input.engage,
            session: s.master.session,
            request: s.master.request,
            clock_offset: s.master.clock.offset(),
            wave: (self.control.force_feedback.architecture == Architecture::Wave).then_some(s.master.wave_out),
            // The handle's force sensor, read exactly as the encoders are.
            hand_force: (self.control.force_feedback.architecture == Architecture::FourChannel).then(|| {
                let w = &s.master.device.hand_wrench;
                [w[0], w[1], w[2]]
            }),
            goal: goal.map(|(n, _)| n),
        };
        let frame = self.seal(Frame::new(&cmd.encode()).expect("a command fits a frame"));
        self.transport(s).send(Direction::Command, &frame, t);
        let m = &mut s.master;
        if m.sent.len() == SENT_TIMES {
            m.sent.pop_front();
        }
        let phantom = m.phantom.unwrap_or(cmd.servo_cp);
        m.sent.push_back(SentCommand { time: t, seq: m.seq, handle: cmd.servo_cp, engage: input.engage, phantom });
        while let Some(f) = self.transport(s).receive(Direction::Feedback, t) {
            let m = &mut s.master;
            let taken = self.take(&mut m.receiver, &f, Direction::Feedback, t + m.clock.offset());
            // Every authentic feedback that echoes one of this side's commands measures the
            // clocks, fresh or not: an offset beyond the staleness bound makes them all stale
            // until it is measured. The next frame is aged on the new measure.
            let decoded = !matches!(taken, Err(Rejection::Malformed | Rejection::Authentication));
            if let (true, Some((Message::Feedback(fb), _))) = (decoded, m.receiver.last_decoded)
                && m.sent.binary_search_by(|x| x.time.total_cmp(&fb.acknowledged_sent)).is_ok()
            {
                m.clock.sample(fb.acknowledged_sent, fb.acknowledged_received, fb.time, t);
            }
            if let Ok(Message::Feedback(fb)) = taken {
                m.feedback = Some(fb);
                m.wave_arrived = Some(fb.wave);
                m.tactile_display = fb.tactile;
            }
        }
        if supervisory {
            let m = &mut s.master;
            let (r_fm, scale) = (&self.teleop.r_fm, self.teleop.position_scale);
            m.predicted_cp = match (&m.feedback, m.phantom) {
                (Some(fb), Some(now)) if fb.teleop_engaged => answered(&m.sent, fb.acknowledged)
                    .map(|c| moved_setpoint(&fb.setpoint_cp, &c.phantom, &now, r_fm, scale)),
                _ => None,
            };
        }
    }

    /// The supervisory mode's motion to a goal, the slave's bounds.
    pub fn goal_motion(&self) -> GoalMotion {
        let ff = &self.control.force_feedback;
        GoalMotion { speed: ff.supervisory_speed, turn_rate: ff.supervisory_turn_rate }
    }

    /// The supervisory mode on the master side, each cycle: with the clutch pressed, the handle's
    /// pose is the next goal at the press (where the slave engages), at each press of the mark
    /// button, and, with periodic goals, every `supervisory_period`; the phantom handle moves to
    /// the goal at the slave's bounds over the motion scale. With the clutch released, no goal and
    /// no phantom.
    fn next_goal(&self, m: &mut MasterSideState, handle: &Se3, engage: bool, mark: bool) {
        let marked = mark && !m.mark_held;
        m.mark_held = mark;
        if !engage {
            (m.goal, m.phantom, m.predicted_cp) = (None, None, None);
            return;
        }
        let ff = &self.control.force_feedback;
        let period = match ff.supervisory_goals {
            fulcrum_control::force_feedback::GoalSource::Periodic => {
                (ff.supervisory_period / self.dt).round().max(1.0) as u64
            }
            fulcrum_control::force_feedback::GoalSource::Marked => u64::MAX,
        };
        m.goal_age = m.goal_age.saturating_add(1);
        let goal = match m.goal {
            Some((_, g)) if m.goal_age < period && !marked => g,
            _ => {
                m.goals_sent += 1;
                m.goal = Some((m.goals_sent, *handle));
                m.goal_age = 0;
                *handle
            }
        };
        let from = m.phantom.unwrap_or(*handle);
        let motion = self.goal_motion().on_master(self.teleop.position_scale);
        m.phantom = Some(motion.step(&from, &goal, self.dt).0);
    }

    /// The master device and the hand for the cycle's `substeps` steps, under the master side's
    /// torques.
    pub fn step_master_device(&self, s: &mut WorkstationState, input: &OperatorInput) {
        self.plant.master.steps(&mut s.master.device, &s.master.torques, &input.hand, self.substeps as usize);
    }

    /// The slave side's feedback: its state and poses, after the cycle's setpoint is final.
    pub fn send_feedback(&self, s: &mut WorkstationState) {
        let t = self.link_time(s);
        let sl = &mut s.slave;
        sl.seq += 1;
        let m = &sl.machine;
        // The last command that was authentic, accepted or not, and when it was taken: the
        // master's measure of the clocks (fulcrum_link::clock).
        let echo = match sl.receiver.last_decoded {
            Some((Message::Command(c), at)) => (c.time, at),
            _ => (0.0, 0.0),
        };
        let fb = Feedback {
            seq: sl.seq,
            time: t,
            acknowledged: sl.receiver.last_seq.unwrap_or(0),
            state: m.state,
            is_homed: m.is_homed,
            is_busy: m.is_busy,
            teleop_engaged: m.teleop_engaged,
            engage_refusals: sl.engage_refusals,
            measured_cp: sl.measured_cp,
            setpoint_cp: sl.setpoint_cp,
            request_applied: sl.request_applied,
            acknowledged_sent: echo.0,
            acknowledged_received: echo.1,
            measured_cf: sl.measured_cf,
            wave: sl.wave_out,
            tactile: sl.tactile,
            goal_reached: sl.goal_reached,
        };
        let frame = self.seal(Frame::new(&fb.encode()).expect("a feedback fits a frame"));
        self.transport(s).send(Direction::Feedback, &frame, t);
    }

    /// A frame as it goes on the link: sealed when the link has a key.
    pub(crate) fn seal(&self, frame: Frame) -> Frame {
        self.link_key.as_ref().map_or(frame, |k| k.seal(&frame))
    }

    /// A frame taken off the link by a receiving end at `t` (s): opened first when the link has a
    /// key, then judged by `r` (authentic, in order, no older than `link.staleness`).
    pub fn take(&self, r: &mut Receiver, f: &Frame, d: Direction, t: f64) -> Result<Message, Rejection> {
        let staleness = self.link_description.staleness;
        match &self.link_key {
            Some(k) => r.accept_sealed(k, f.as_bytes(), d, t, staleness),
            None => r.accept(f.as_bytes(), d, t, staleness),
        }
    }

    /// The slave side takes the commands the link delivered by now: the latest valid one sets the
    /// handle pose and grip it maps, and its clutch level, whose edges engage and disengage. A
    /// link silent for `link.pause_after` pauses the slave (position held, teleoperation left);
    /// for `link.fault_after`, FAULT. Supervision starts with the first command accepted.
    fn receive_commands(&self, s: &mut WorkstationState, events: &mut Vec<TimedEvent>) {
        let t = self.link_time(s);
        let mut latest = None;
        // A restarted master's new session is accepted only while teleoperation is disengaged.
        s.slave.receiver.new_session_allowed = !s.slave.machine.teleop_engaged;
        while let Some(f) = self.transport(s).receive(Direction::Command, t) {
            if let Ok(Message::Command(c)) = self.take(&mut s.slave.receiver, &f, Direction::Command, t) {
                latest = Some(c);
            }
        }
        self.log_rejections(s, events);
        if let Some(c) = latest {
            s.slave.master_cp = c.servo_cp;
            s.slave.grip = c.grip;
            s.slave.wave_arrived = c.wave;
            s.slave.master_waves = Some(c.wave.is_some());
            s.slave.hand_force = c.hand_force;
            // The operator's press, once per number; a new session numbers its presses anew.
            if s.slave.request_session != Some(c.session) {
                s.slave.request_session = Some(c.session);
                s.slave.request_applied = 0;
            }
            if let Some(r) = c.request
                && r.number > s.slave.request_applied
            {
                s.slave.request_applied = r.number;
                match r.command.command() {
                    // A refusal is an event; the feedback's state tells the console.
                    Some(c) => {
                        let _ = self.command(s, c, events);
                    }
                    None => {
                        self.event(s, events, Event::EmergencyStop);
                        if s.slave.machine.state != OperatingState::Fault {
                            self.fault(s, events);
                        }
                    }
                }
            }
            if c.engage != s.slave.engage_level {
                s.slave.engage_level = c.engage;
                let cmd = if c.engage { Command::Engage } else { Command::Disengage };
                // A refusal is an event; the operator presses again.
                let _ = self.command(s, cmd, events);
            }
            return;
        }
        if s.slave.receiver.last_accepted_at.is_none() {
            return;
        }
        let silence = s.slave.receiver.silence(t);
        let d = &self.link_description;
        if silence > d.fault_after && s.slave.machine.state != OperatingState::Fault {
            s.slave.link_faults += 1;
            self.event(s, events, Event::LinkLost { silence_s: silence, response: OperatingState::Fault });
            self.fault(s, events);
        } else if silence > d.pause_after && s.slave.machine.state == OperatingState::Enabled {
            s.slave.link_pauses += 1;
            self.event(s, events, Event::LinkLost { silence_s: silence, response: OperatingState::Paused });
            let _ = self.command(s, Command::Pause, events);
        }
    }

    /// Logs where a spell of refusing frames of one kind begins, and where it ends (after
    /// [`REJECTION_QUIET_S`] without one) with its count: an attack or a failing link shows in
    /// the log once, not once a frame.
    fn log_rejections(&self, s: &mut WorkstationState, events: &mut Vec<TimedEvent>) {
        let t = self.time(s);
        let now = s.slave.receiver.rejected.by_reason();
        let (before, mut spells) = s.slave.rejected_seen;
        let before = before.by_reason();
        for k in 0..now.len() {
            let (reason, n) = now[k];
            let more = n > before[k].1;
            match &mut spells[k] {
                None if more => {
                    spells[k] = Some(RefusalSpell { from: before[k].1, began: t, last: t });
                    self.event(s, events, Event::FramesRejected { reason, count: n - before[k].1, ended: false });
                }
                Some(spell) if more => spell.last = t,
                Some(spell) if t - spell.last > REJECTION_QUIET_S => {
                    let count = n - spell.from;
                    spells[k] = None;
                    self.event(s, events, Event::FramesRejected { reason, count, ended: true });
                }
                _ => {}
            }
        }
        s.slave.rejected_seen = (s.slave.receiver.rejected, spells);
    }

    /// Steps 1 to 5 of the slave side: sensors, the link's commands, states, mapping, slave IK,
    /// slave FK; sets the setpoints. A safety layer may judge the setpoints before
    /// [`Workstation::servo`] acts on them.
    pub fn plan(&self, s: &mut WorkstationState, events: &mut Vec<TimedEvent>) {
        // 1. Sensors.
        s.slave.actual = Self::actual(s);
        s.slave.measured = self.measure(s);
        // 2. Homing, then the master's commands as the link delivers them.
        if s.slave.machine.is_busy && s.slave.machine.state == OperatingState::Enabled {
            s.slave.homing_left = s.slave.homing_left.saturating_sub(1);
            if s.slave.homing_left == 0 {
                s.slave.machine.homing_done();
                self.event(s, events, Event::Homed);
            }
        }
        self.receive_commands(s, events);
        // 4. Teleoperation: setpoints.
        if !s.slave.machine.teleop_engaged {
            // The waves move the tool only while engaged; they start again from the mapped pose.
            s.slave.wave_position = None;
            s.slave.force_offset = Vector3::zeros();
            s.slave.goal_reached = false;
            s.slave.wave_out = [0.0; 3];
            s.slave.wave_filtered = Vector3::zeros();
        }
        if !s.slave.machine.powered() {
            // Unpowered, the setpoints follow the measurements, so that power returns without a
            // jump; a reading that is not finite (a failed sensor) leaves its setpoint where it was.
            for (sp, m) in s.slave.setpoint.iter_mut().zip(s.slave.measured) {
                if m.is_finite() {
                    *sp = m;
                }
            }
            s.slave.clamped = false;
        } else if s.slave.machine.teleop_engaged {
            let out = if self.control.force_feedback.architecture == Architecture::Supervisory {
                self.move_to_goal(s)
            } else {
                let position = self.wave_position(s).or_else(|| self.four_channel_position(s));
                self.teleop.step_at(&mut s.slave.teleop, &self.robot.slave, &s.slave.master_cp, position)
            };
            if let Some(out) = out {
                if s.slave.wave_position.is_some() {
                    // What the tool was sent to, not past it: a clamped setpoint holds the waves'
                    // position where it is reachable.
                    s.slave.wave_position = Some(out.g_ft.p);
                }
                let j = out.joints.to_array();
                s.slave.setpoint[..6].copy_from_slice(&j);
                s.slave.setpoint_cp = out.g_ft;
                let was = s.slave.clamped;
                s.slave.clamped = out.clamped.is_some();
                if let Some(e) = out.clamped
                    && !was
                {
                    self.event(s, events, Event::ClampStarted { reason: e.to_string() });
                }
                if s.slave.clamped {
                    s.slave.clamp_run += 1;
                } else if was {
                    let cycles = s.slave.clamp_run;
                    s.slave.clamp_run = 0;
                    self.event(s, events, Event::ClampEnded { cycles });
                }
            }
            let [lo, hi] = self.plant.gripper.d.range;
            s.slave.setpoint[6] = lo + (hi - lo) * s.slave.grip.clamp(0.0, 1.0);
        }
        // 5. Slave forward kinematics of the measurements.
        let mj = SlaveJoints::from_array(std::array::from_fn(|k| s.slave.measured[k]));
        // Warm from the last cycle, cold when that fails; the failure is an event when it starts,
        // not every cycle it lasts, and `measured_cp` keeps the last pose computed.
        match self.robot.slave.fk_retrying(&mj, Some(&s.slave.theta_f), &self.newton) {
            Ok(fk) => {
                s.slave.measured_cp = fk.g_ft;
                s.slave.theta_f = fk.theta_f;
                s.slave.measured_pose_failed = false;
            }
            Err(e) => {
                if !s.slave.measured_pose_failed {
                    self.event(s, events, Event::MeasuredPoseFailed { reason: e.to_string() });
                }
                s.slave.measured_pose_failed = true;
            }
        }
    }

    /// Wave variables on the slave side, while engaged: the velocity the master's wave and the
    /// tool's force give (`WaveTransform::slave`, the tool pushing on the tissue with minus the
    /// sensor's `measured_cf`), integrated over the servo period from where the tool was sent last
    /// (from the mapped pose at engagement), and the wave `v` to send back. `None` under the
    /// other architectures, and the wave back zero.
    fn wave_position(&self, s: &mut WorkstationState) -> Option<Vector3<f64>> {
        let ff = &self.control.force_feedback;
        let sl = &mut s.slave;
        sl.wave_out = [0.0; 3];
        if ff.architecture != Architecture::Wave {
            return None;
        }
        let f_s = -Vector3::new(sl.measured_cf[0], sl.measured_cf[1], sl.measured_cf[2]);
        let arrived = Vector3::from(sl.wave_arrived.take().unwrap_or_default());
        WaveTransform::filter(&mut sl.wave_filtered, &arrived, ff.wave_filter_hz, self.dt);
        let (xd, v) = WaveTransform { b: ff.wave_impedance }.slave(&sl.wave_filtered, &f_s);
        if !(xd.iter().chain(v.iter()).all(|x| x.is_finite())) {
            return sl.wave_position;
        }
        let mapped = self.teleop.mapped_position(&sl.teleop, &sl.master_cp);
        let p = match (sl.wave_position, mapped) {
            // The drift correction pulls the integral towards the master's mapped position.
            (Some(p), Some(m)) => p + (xd + (m - p) * ff.wave_drift_gain) * self.dt,
            (Some(p), None) => p + xd * self.dt,
            (None, m) => m?,
        };
        sl.wave_out = v.into();
        sl.wave_position = Some(p);
        Some(p)
    }

    /// Four channels on the slave side, while engaged (C1 and C3): the master's mapped position
    /// moved by the admittance on the force error ([`ForceAdmittance`]), the hand's force as the
    /// command carried it, turned into F and divided by the force scale, less the force the tool
    /// exerts on the tissue (minus the sensor's `measured_cf`). `None` under the other
    /// architectures, and while the master sends no hand force (a master of another architecture:
    /// the slave then follows its pose alone).
    fn four_channel_position(&self, s: &mut WorkstationState) -> Option<Vector3<f64>> {
        let ff = &self.control.force_feedback;
        let sl = &mut s.slave;
        if ff.architecture != Architecture::FourChannel {
            return None;
        }
        let hand = Vector3::from(sl.hand_force?);
        let mapped = self.teleop.mapped_position(&sl.teleop, &sl.master_cp)?;
        let tool = -Vector3::new(sl.measured_cf[0], sl.measured_cf[1], sl.measured_cf[2]);
        let e = self.teleop.r_fm * hand / ff.force_scale - tool;
        let admittance = ForceAdmittance { stiffness: ff.four_channel_stiffness, damping: ff.four_channel_damping };
        admittance.step(&mut sl.force_offset, &e, self.dt);
        Some(mapped + sl.force_offset)
    }

    /// The supervisory mode on the slave side, while engaged: the tool's setpoint one servo
    /// period further on its way to the goal, the pose the last command's handle maps to (a
    /// command of a master that sends poses is a goal as well: the slave moves to it within its
    /// bounds); a clamped setpoint holds the way where it is reachable.
    fn move_to_goal(&self, s: &mut WorkstationState) -> Option<TeleopOutput> {
        let sl = &mut s.slave;
        let goal = self.teleop.mapped_pose(&sl.teleop, &sl.master_cp)?;
        // From the last setpoint: the pose at engagement, then the way so far.
        let (from, _) = sl.teleop.last?;
        let (next, reached) = self.goal_motion().step(&from, &goal, self.dt);
        let out = self.teleop.servo_to(&mut sl.teleop, &self.robot.slave, &next)?;
        sl.goal_reached = reached && out.clamped.is_none();
        Some(out)
    }

    /// Steps 6 and 7: the joint servos on the current setpoints (zero commands and reset servos
    /// without power), and the plant's input for the cycle.
    #[inline]
    pub fn servo(&self, s: &mut WorkstationState) -> PlantInput {
        // 6. Joint servos.
        if s.slave.machine.powered() {
            s.slave.command = self.servos.step(&mut s.slave.servo, &s.slave.setpoint, &s.slave.measured, self.dt);
        } else {
            s.slave.command = [0.0; 7];
            ServoBank::reset(&mut s.slave.servo);
        }
        // 7. The plant's input, held over the cycle.
        let c = &s.slave.command;
        PlantInput {
            voltages: [c[0], c[1], c[2], c[3], c[5]],
            roll_pressure: c[4],
            gripper_pressure: c[6],
            external: [0.0; 7],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_answered_command_is_found_by_its_number_while_remembered_and_engaged() {
        let sent: std::collections::VecDeque<SentCommand> = (5..10)
            .map(|seq| SentCommand {
                time: seq as f64 * 1e-3,
                seq,
                handle: Se3::from_translation(Vector3::new(seq as f64, 0.0, 0.0)),
                engage: seq != 7,
                phantom: Se3::from_translation(Vector3::new(-(seq as f64), 0.0, 0.0)),
            })
            .collect();
        assert_eq!(answered(&sent, 6).map(|c| c.handle.p.x), Some(6.0));
        assert_eq!(answered(&sent, 9).map(|c| (c.handle.p.x, c.phantom.p.x)), Some((9.0, -9.0)));
        // Sent with the clutch released: it moved no setpoint.
        assert_eq!(answered(&sent, 7), None);
        // Forgotten, not yet sent, or none answered yet.
        for seq in [0, 4, 10, u64::MAX] {
            assert_eq!(answered(&sent, seq), None, "{seq}");
        }
        assert_eq!(answered(&Default::default(), 6), None);
    }
}
