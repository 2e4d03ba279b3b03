//! The workstation with its safety system (Fig. 11): the heartbeat watchdog on the power stage,
//! the independent safety monitor reading its own sensors, the local force limiter, contact with
//! tissue, and the faults a campaign injects.
//!
//! One cycle: the controller plans (sensors, mapping, IK) and beats; the force limiter moves a
//! setpoint that would press the tissue past its bound; the monitor reads its own sensors and
//! judges the setpoint (clamp, pause, stop); the servos act; the power stage passes the commands
//! only while the watchdog sees beats and the monitor has not stopped; the plant steps, the
//! watchdog checking at every plant step.

use fulcrum_control::force_limit::{ForceLimit, ForceLimitState};
use fulcrum_control::{Command, OperatingState};
use fulcrum_kinematics::SlaveJoints;
use fulcrum_plant::PlantInput;
use fulcrum_plant::sensors::Calibration;
use fulcrum_plant::tissue::{NeedleDescription, NeedleState, TissueDescription};
use fulcrum_safety::monitor::{MonitorInput, MonitorState, Response, SafetyEvent, SafetyMonitor};
use fulcrum_safety::{Check, SafetyDescription, SafetyDescriptionError, Watchdog, WatchdogState};
use nalgebra::{Matrix3x6, Matrix6, Vector3, Vector6};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::Serialize;

use crate::workstation::{
    Event, OperatorInput, SlaveStage, TimedEvent, Workstation, WorkstationError, WorkstationState,
};

/// A fault a campaign injects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The control program stops beating (it runs on).
    HeartbeatLoss,
    /// The control program hangs: no beats, no new commands.
    ControllerHang,
    /// The roll's analog line drops to 0 V.
    SensorDropout,
    /// The l1 encoder line freezes.
    StuckSensor,
    /// 0.5 V of noise on the roll's analog line for 0.3 s.
    NoiseBurst,
    /// The gripper's analog line reads NaN.
    NanReading,
    /// The l2 joint-side sensor drifts at 5 mm/s.
    Drift,
    /// The theta0 joint-side sensor reads 0.05 rad off.
    RedundantDisagreement,
    /// 2000 spurious counts on the l0 encoder (one motor turn, 2 mm).
    EncoderJump,
    /// The l2 amplifier drives full voltage.
    ActuatorRunaway,
    /// The l1 amplifier saturates at 0.3 V.
    ActuatorSaturation,
    /// The roll line leaks at the bladders.
    HydraulicLeak,
    /// The yaw tendon slips 0.1 rad on its capstan.
    TendonSlip,
    /// One setpoint of l0 jumps 5 mm for a cycle.
    CommandSpike,
    /// The roll setpoint goes to 1.2 rad, beyond its range, for 0.5 s.
    OutOfRangeSetpoint,
    /// The link is cut, both ways (a pulled cable).
    LinkLoss,
    /// Every frame takes 0.3 s longer, both ways, for 0.5 s (a congested route).
    DelaySpike,
    /// An attacker on the network (Bonaci et al., 2015) sends, every cycle for 0.5 s, commands of
    /// its own: a pose 5 cm away with the clutch pressed, the jaws closed and a press of disable,
    /// sequence numbers far ahead, sealed under a key of its own and not sealed at all.
    ForgedCommands,
    /// A man in the middle flips one bit of each of the master's frames for 0.5 s and sends it on
    /// beside the original.
    TamperedCommands,
    /// The master's own frames recorded 0.3 s earlier, sent again every cycle for 0.5 s.
    ReplayedCommands,
    /// 200 forged frames every servo period for 0.3 s (a flood).
    CommandFlood,
    /// The roll's analog line drifts at 0.05 V/s. The roll has no redundant sensor (as on the
    /// paper's robot) and the servo follows the reading: the monitor cannot see this fault. Not in
    /// [`FAULTS`]; a campaign run on it reports it missed.
    RollSensorDrift,
}

impl std::str::FromStr for FaultKind {
    type Err = String;

    /// A fault class by its name as the log and the JSON write it (`encoder_jump`; `-` for `_`
    /// accepted).
    fn from_str(text: &str) -> Result<Self, String> {
        serde_json::from_value(serde_json::Value::String(text.replace('-', "_")))
            .map_err(|_| format!("unknown fault class `{text}` (see fulcrum sim --help)"))
    }
}

impl FaultKind {
    /// Whether a safety event is this fault's answer: its check is one this fault can trip, on
    /// the part the fault strikes (a campaign counts a fault detected only by such an event).
    pub fn explains(self, e: &SafetyEvent) -> bool {
        use Check::*;
        let (checks, part): (&[Check], &str) = match self {
            FaultKind::HeartbeatLoss => (&[Heartbeat], "watchdog"),
            FaultKind::ControllerHang => (&[Heartbeat, Overrun], ""),
            FaultKind::SensorDropout | FaultKind::NoiseBurst | FaultKind::RollSensorDrift => {
                (&[SensorRange, SensorNan, JointPosition, Velocity, Acceleration, TrackingError], "theta1")
            }
            FaultKind::StuckSensor => (&[SensorStuck, SensorDisagreement, TrackingError], "l1"),
            FaultKind::NanReading => (&[SensorNan, SensorRange], "gripper"),
            FaultKind::Drift => (&[SensorDisagreement], "l2"),
            FaultKind::RedundantDisagreement => (&[SensorDisagreement], "theta0"),
            FaultKind::EncoderJump => (&[Velocity, Acceleration, JointPosition, SensorDisagreement], "l0"),
            FaultKind::ActuatorRunaway => {
                (&[Acceleration, Velocity, Current, JointPosition, TrackingError, SensorDisagreement], "l2")
            }
            FaultKind::ActuatorSaturation => (&[SensorStuck, TrackingError, Current], "l1"),
            FaultKind::HydraulicLeak => {
                (&[PressureDeviation, Pressure, Velocity, TrackingError, JointPosition], "theta1")
            }
            FaultKind::TendonSlip => (&[SensorDisagreement, Velocity, Acceleration, TrackingError], "theta2"),
            FaultKind::CommandSpike => (&[SetpointSpike, SetpointRange], "l0"),
            FaultKind::OutOfRangeSetpoint => (&[SetpointRange, SetpointSpike], "theta1"),
            FaultKind::LinkLoss => (&[LinkSilent, LinkLost], "link"),
            // Frames delayed past the staleness bound are refused as stale.
            FaultKind::DelaySpike => (&[LinkSilent, LinkLost, LinkRefused], "link"),
            FaultKind::ForgedCommands | FaultKind::TamperedCommands | FaultKind::ReplayedCommands => {
                (&[LinkRefused], "link")
            }
            // A flood may at worst starve the master's frames: a safe pause.
            FaultKind::CommandFlood => (&[LinkRefused, LinkSilent, LinkLost], "link"),
        };
        checks.contains(&e.check) && e.what.starts_with(part)
    }

    /// Whether it is an attack on the link: its right answer is that the slave refuses the frames
    /// and does not move, not that the monitor acts.
    pub fn is_attack(self) -> bool {
        matches!(
            self,
            FaultKind::ForgedCommands
                | FaultKind::TamperedCommands
                | FaultKind::ReplayedCommands
                | FaultKind::CommandFlood
        )
    }
}

/// A pairing secret for a simulated link, drawn from `seed`: a run that puts an attacker on the
/// in-process link seals its frames, as the two processes do, so that the attack meets the
/// authentication it would meet on the network.
pub fn simulated_pairing(seed: u64) -> fulcrum_link::auth::Key {
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x9A1E);
    let mut b = [0u8; 32];
    rand::Rng::fill(&mut rng, &mut b);
    fulcrum_link::auth::Key::from_bytes(&b)
}

/// Every fault class, in order.
pub const FAULTS: [FaultKind; 21] = [
    FaultKind::HeartbeatLoss,
    FaultKind::ControllerHang,
    FaultKind::SensorDropout,
    FaultKind::StuckSensor,
    FaultKind::NoiseBurst,
    FaultKind::NanReading,
    FaultKind::Drift,
    FaultKind::RedundantDisagreement,
    FaultKind::EncoderJump,
    FaultKind::ActuatorRunaway,
    FaultKind::ActuatorSaturation,
    FaultKind::HydraulicLeak,
    FaultKind::TendonSlip,
    FaultKind::CommandSpike,
    FaultKind::OutOfRangeSetpoint,
    FaultKind::LinkLoss,
    FaultKind::DelaySpike,
    FaultKind::ForgedCommands,
    FaultKind::TamperedCommands,
    FaultKind::ReplayedCommands,
    FaultKind::CommandFlood,
];

/// A fault and when it starts (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// When (s, simulated).
    pub at: f64,
}

/// Why the safe workstation could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SafeWorkstationError {
    /// The workstation was refused.
    #[error(transparent)]
    Workstation(#[from] WorkstationError),
    /// The `[safety]` section was refused.
    #[error(transparent)]
    Safety(#[from] SafetyDescriptionError),
    /// A calibration sweep was degenerate.
    #[error("the safety monitor's calibration of the {0} sensor is degenerate")]
    Calibration(&'static str),
}

/// The workstation and its safety system.
#[derive(Clone, Debug)]
pub struct SafeWorkstation {
    /// The workstation.
    pub ws: Workstation,
    /// The safety monitor.
    pub monitor: SafetyMonitor,
    /// The heartbeat watchdog.
    pub watchdog: Watchdog,
    /// The monitor's own copy of the transmission ratios (`l0 l1 l2 theta0 theta2`).
    pub ratios: [f64; 5],
    /// The monitor's own calibration of the analog lines.
    pub calibrations: [Calibration; 2],
    /// Tissue the tool may touch (none: free motion).
    pub tissue: Option<TissueDescription>,
    /// A needle the jaws hold into the tissue ([`SafeWorkstation::place`]): its insertion model
    /// is the contact along the tissue's normal instead of the block's law (none: the jaws touch).
    pub needle: Option<NeedleDescription>,
    /// The force limiter, when on.
    pub limiter: Option<ForceLimit>,
    /// Largest gripper pressure: the grasp bound's (Pa).
    pub grip_pressure_max: f64,
}

/// The state of the workstation and its safety system.
#[derive(Clone, Debug)]
pub struct SafeState {
    /// The workstation.
    pub ws: WorkstationState,
    /// The monitor.
    pub monitor: MonitorState,
    /// The watchdog.
    pub watchdog: WatchdogState,
    /// The force limiter.
    pub limiter: ForceLimitState,
    /// Noise of the redundant sensors.
    pub rng: Pcg64,
    /// The fault injected, if any.
    pub fault: Option<Fault>,
    /// The plant's input held by a hung controller.
    pub held: Option<PlantInput>,
    /// When the controller last produced a command (s).
    pub last_control: f64,
    /// Drift accumulated on the drifting sensor.
    pub drift: f64,
    /// Whether the power stage is on.
    pub powered: bool,
    /// When power was cut (s).
    pub power_cut_at: Option<f64>,
    /// When the slave was paused (s).
    pub paused_at: Option<f64>,
    /// Every safety event.
    pub events: Vec<SafetyEvent>,
    /// The contact force on the tissue at the last plant step (N).
    pub contact_force: f64,
    /// The tissue's force on the tool's tip at the last plant step (F, N).
    pub contact_vector: Vector3<f64>,
    /// The needle's insertion, where the jaws hold one ([`SafeWorkstation::needle`]).
    pub needle: NeedleState,
    /// The tip's true position (F, m).
    pub tip: Vector3<f64>,
    /// The force limiter could not compute its correction this cycle.
    pub limiter_failed: bool,
    /// The contact model could not be computed (the true joints' forward kinematics or Jacobian
    /// failed); it stays set, and the monitor stops the run on it.
    pub plant_failed: bool,
    /// The joint forces of the tissue at the last plant step that computed them.
    pub contact_joint_forces: [f64; 7],
    /// The tool's exact kinematics at this cycle's first plant step, from which the tip advances
    /// by the Jacobian at its other steps (`None`: not yet computed this cycle).
    pub contact_frame: Option<ContactFrame>,
    /// The link supervision's pauses and faults already reported as safety events.
    pub link_reported: (u64, u64),
    /// An attacker's recording of the master's frames (only when the fault is an attack).
    pub captured: std::collections::VecDeque<fulcrum_link::Frame>,
}

impl SafeState {
    /// Holds the arm's first `n` joints where `at` says they are (the measured joints): their
    /// setpoints become `at`'s, and so does the monitor's last safe setpoint, from which it
    /// rate-limits the next. A hold steps the setpoint back to where the arm is; judged as a spike,
    /// it would be rate-limited back toward the setpoint the arm was trailing, and the trailing
    /// joints (the hydraulic roll most, by a tenth of a second) would carry the arm on past the
    /// hold.
    pub fn hold_at(&mut self, at: &[f64; 7], n: usize) {
        let setpoint = &mut self.ws.slave.setpoint;
        setpoint[..n].copy_from_slice(&at[..n]);
        let mut base = self.monitor.safe_setpoint.unwrap_or(*setpoint);
        base[..n].copy_from_slice(&at[..n]);
        self.monitor.safe_setpoint = Some(base);
    }
}

/// The tool's kinematics at a cycle's first plant step: the true joints, the tip, and (where the
/// gross stage is not singular) the spatial Jacobian and the tip point's Jacobian. At the cycle's
/// other plant steps the tip is `tip + tip_jacobian (q - joints)` and the tissue's wrench maps to
/// the joints through `jacobian`: one forward kinematics a servo cycle instead of one a plant
/// step. `docs/plant.md` gives the error (a test bounds it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactFrame {
    /// The true joints at the first step.
    pub joints: [f64; 6],
    /// The tip there (F, m).
    pub tip: Vector3<f64>,
    /// The spatial Jacobian and the tip point's Jacobian (`v_tip = J_p q'`), when they exist.
    pub jacobians: Option<(Matrix6<f64>, Matrix3x6<f64>)>,
}

impl ContactFrame {
    /// The exact kinematics of the true joints `q`, Newton warm-started at `warm` (the gross
    /// stage's angles), with the Jacobians where `jacobians` asks for them; `None` when the
    /// forward kinematics fail.
    pub fn at(
        slave: &fulcrum_kinematics::SlaveModel,
        newton: &fulcrum_kinematics::slave::NewtonOptions,
        q: &[f64; 6],
        warm: &[f64; 4],
        jacobians: bool,
    ) -> Option<Self> {
        let j = SlaveJoints { l0: q[0], l1: q[1], l2: q[2], theta0: q[3], theta1: q[4], theta2: q[5] };
        let fk = slave.fk_retrying(&j, Some(warm), newton).ok()?;
        let tip = slave.tip(&fk.g_ft);
        let jacobians = jacobians
            .then(|| slave.jacobian_space(&fk.theta_f, &j).ok())
            .flatten()
            .map(|(_, js)| (js, fulcrum_kinematics::se3::point_jacobian(&js, &tip)));
        Some(Self { joints: *q, tip, jacobians })
    }

    /// The tip at joints `q` near the frame's: advanced by the tip's Jacobian (the frame's own tip
    /// where there is no Jacobian).
    pub fn tip_at(&self, q: &[f64; 6]) -> Vector3<f64> {
        match self.jacobians {
            Some((_, jp)) => self.tip + jp * (Vector6::from(*q) - Vector6::from(self.joints)),
            None => self.tip,
        }
    }
}

/// The safety event of the operator's emergency stop, pressed at `t` through `what` (`console`:
/// wired to the power stage; `link`: the link's request).
fn stop_pressed(t: f64, what: &str) -> SafetyEvent {
    SafetyEvent {
        time_s: t,
        check: Check::EmergencyStop,
        what: what.into(),
        value: 1.0,
        limit: 0.0,
        response: Response::Stop,
    }
}

/// The plant's true joint rates `l0 l1 l2 theta0 theta1 theta2`.
fn true_rates(p: &fulcrum_plant::PlantState) -> Vector6<f64> {
    Vector6::new(
        p.linear[0].velocity,
        p.linear[1].velocity,
        p.linear[2].velocity,
        p.tool_roll.velocity,
        p.roll.velocity,
        p.wrist_yaw.velocity,
    )
}

impl SafeWorkstation {
    /// Builds it from a robot; `tissue` places a tissue in the workspace.
    pub fn new(
        robot: fulcrum_kinematics::Robot,
        tissue: Option<TissueDescription>,
    ) -> Result<Self, SafeWorkstationError> {
        let ws = Workstation::new(robot)?;
        let d = SafetyDescription::from_table(ws.robot.description.safety.as_ref())?;
        let watchdog = Watchdog { timeout: d.heartbeat_timeout };
        let monitor = SafetyMonitor::new(d, ws.robot.slave.clone());
        let ax = &ws.plant.axes;
        let ratios = [
            ax.linear[0].d.transmission.ratio,
            ax.linear[1].d.transmission.ratio,
            ax.linear[2].d.transmission.ratio,
            ax.tool_roll.d.transmission.ratio,
            ax.wrist_yaw.d.transmission.ratio,
        ];
        let se = &ws.plant.description.sensors;
        let c = &ws.control.calibration;
        // The monitor's own bench calibration (its own sweep: another noise stream).
        let roll = Calibration::by_sweep(&se.roll_sensor, ws.plant.roll.d.range, c.points, c.averages, 11)
            .ok_or(SafeWorkstationError::Calibration("roll"))?;
        let grip = Calibration::by_sweep(&se.gripper_sensor, ws.plant.gripper.d.range, c.points, c.averages, 12)
            .ok_or(SafeWorkstationError::Calibration("gripper"))?;
        let g = &ws.plant.gripper.d;
        let grip_pressure_max = ws.control.force_limit.grasp_bound / (g.bladder_area * g.arm);
        let limiter = Some(ws.control.force_limit.limiter(ws.control.force_limit.tissue_bound));
        Ok(Self {
            ws,
            monitor,
            watchdog,
            ratios,
            calibrations: [roll, grip],
            tissue,
            needle: None,
            limiter,
            grip_pressure_max,
        })
    }

    /// Places a scenario's tissue (`None`: free space), relative to the tool's tip at home
    /// ([`crate::campaign::scenario_tissue`]). With a needle contact the jaws hold the robot file's
    /// needle (`plant.environment.needle`) and the force limiter, where on, bounds the force at
    /// `control.force_limit.needle_bound` (above the capsule's puncture force); otherwise at the
    /// tissue bound.
    pub fn place(&mut self, t: Option<crate::scenario::ScenarioTissue>) {
        self.tissue = t.map(|t| crate::campaign::scenario_tissue(&self.ws, &t));
        let needle = t.is_some_and(|t| t.contact == crate::scenario::Contact::Needle);
        self.needle = needle.then_some(self.ws.plant.description.environment.needle);
        let fl = self.ws.control.force_limit;
        self.limiter = self.limiter.map(|_| fl.limiter(if needle { fl.needle_bound } else { fl.tissue_bound }));
    }

    /// The initial state; `fault` is injected at its time.
    pub fn initial_state(&self, seed: u64, fault: Option<Fault>) -> SafeState {
        let ws = self.ws.initial_state(seed);
        let tip = self.ws.robot.slave.tip(&ws.slave.measured_cp);
        SafeState {
            ws,
            monitor: MonitorState::default(),
            watchdog: WatchdogState::default(),
            limiter: ForceLimitState::default(),
            rng: Pcg64::seed_from_u64(seed ^ 0x5AFE),
            fault,
            held: None,
            last_control: 0.0,
            drift: 0.0,
            powered: false,
            power_cut_at: None,
            paused_at: None,
            events: Vec::new(),
            contact_force: 0.0,
            contact_vector: Vector3::zeros(),
            needle: NeedleState::outside(),
            tip,
            limiter_failed: false,
            plant_failed: false,
            contact_joint_forces: [0.0; 7],
            contact_frame: None,
            link_reported: (0, 0),
            captured: std::collections::VecDeque::new(),
        }
    }

    fn active(&self, s: &SafeState, kind: FaultKind, t: f64, span: f64) -> bool {
        s.fault.is_some_and(|f| f.kind == kind && t >= f.at && t < f.at + span)
    }

    /// The monitor's decoding of the primary lines.
    fn primary(&self, s: &WorkstationState) -> [f64; 7] {
        let se = &self.ws.plant.description.sensors;
        let r = &s.slave.readings;
        let enc = |k: usize, cpr: &fulcrum_plant::sensors::EncoderDescription| {
            cpr.joint_position(r.counts[k], self.ratios[k])
        };
        [
            enc(0, &se.linear_encoder),
            enc(1, &se.linear_encoder),
            enc(2, &se.linear_encoder),
            enc(3, &se.tool_roll_encoder),
            self.calibrations[0].position(r.roll_volts),
            enc(4, &se.wrist_yaw_encoder),
            self.calibrations[1].position(r.gripper_volts),
        ]
    }

    /// The monitor's redundant joint-side sensors: the true joints with their noise (NaN where
    /// there is none), and the drift or offset of an injected fault.
    fn redundant(&self, s: &mut SafeState, t: f64) -> [f64; 7] {
        let rs = &self.monitor.d.redundant_sensors;
        let actual = Workstation::actual(&s.ws);
        let mut out = [f64::NAN; 7];
        for k in 0..7 {
            if rs.present[k] {
                out[k] = actual[k] + rs.noise_std[k] * fulcrum_plant::sensors::standard_normal(&mut s.rng);
            }
        }
        if self.active(s, FaultKind::Drift, t, f64::INFINITY) {
            s.drift += 5e-3 * self.ws.dt;
            out[2] += s.drift;
        }
        if self.active(s, FaultKind::RedundantDisagreement, t, f64::INFINITY) {
            out[3] += 0.05;
        }
        out
    }

    /// Applies the faults on the lines and the plant that start or hold at `t`.
    fn inject(&self, s: &mut SafeState, t: f64) {
        let Some(f) = s.fault else { return };
        if f.kind.is_attack() {
            self.attack(s, f, t);
        }
        if t < f.at {
            return;
        }
        let first = t < f.at + 0.5 * self.ws.dt;
        let lf = &mut s.ws.slave.line_fault;
        match f.kind {
            FaultKind::SensorDropout => lf.analog_forced[0] = Some(0.0),
            FaultKind::StuckSensor if first => lf.count_frozen[1] = Some(s.ws.slave.readings.counts[1]),
            FaultKind::NoiseBurst => lf.analog_noise[0] = if t < f.at + 0.3 { 0.5 } else { 0.0 },
            FaultKind::NanReading => lf.analog_forced[1] = Some(f64::NAN),
            FaultKind::EncoderJump if first => lf.count_offset[0] += 2000,
            FaultKind::HydraulicLeak => s.ws.slave.plant.roll.leak = 5e-10,
            FaultKind::TendonSlip if first => s.ws.slave.plant.wrist_yaw.slip += 0.1,
            FaultKind::RollSensorDrift => lf.analog_offset[0] += 0.05 * self.ws.dt,
            FaultKind::LinkLoss => s.ws.link.fault.cut = [true; 2],
            FaultKind::DelaySpike => s.ws.link.fault.extra_delay = if t < f.at + 0.5 { [0.3; 2] } else { [0.0; 2] },
            _ => {}
        }
    }

    /// The attacker on the network: it records what the master sends, and during the attack puts
    /// its frames on the command direction, arriving with the master's.
    fn attack(&self, s: &mut SafeState, f: Fault, t: f64) {
        use fulcrum_link::{Direction, Frame, MasterCommand, StateCommand, StateRequest};
        const RECORDED: usize = 400;
        let lt = self.ws.link_time(&s.ws);
        if let Some(sent) = s.ws.link.last_sent(Direction::Command) {
            if s.captured.len() == RECORDED {
                s.captured.pop_front();
            }
            s.captured.push_back(*sent);
        }
        let span = if f.kind == FaultKind::CommandFlood { 0.3 } else { 0.5 };
        if !(t >= f.at && t < f.at + span) {
            return;
        }
        let forged = || {
            let m = &s.ws.master;
            let cmd = MasterCommand {
                seq: m.seq + 1_000_000,
                time: lt,
                servo_cp: fulcrum_kinematics::se3::Se3::new(
                    m.master_cp.r,
                    m.master_cp.p + Vector3::new(0.05, -0.04, 0.0),
                ),
                grip: 1.0,
                engage: true,
                session: m.session,
                request: Some(StateRequest { command: StateCommand::Disable, number: m.requests_sent + 1 }),
                clock_offset: m.clock.offset(),
                wave: None,
                hand_force: None,
                goal: None,
            };
            Frame::new(&cmd.encode()).expect("a command fits a frame")
        };
        let own_key = fulcrum_link::auth::Key::from_bytes(&[0xA7; 32]);
        let link = &mut s.ws.link;
        match f.kind {
            FaultKind::ForgedCommands => {
                let plain = forged();
                link.inject(Direction::Command, lt, &own_key.seal(&plain));
                link.inject(Direction::Command, lt, &plain);
            }
            FaultKind::TamperedCommands => {
                if let Some(last) = s.captured.back() {
                    let mut b = last.as_bytes().to_vec();
                    let n = b.len();
                    b[n / 2] ^= 0x10;
                    if let Some(bad) = Frame::new(&b) {
                        link.inject(Direction::Command, lt, &bad);
                    }
                }
            }
            FaultKind::ReplayedCommands => {
                let back = (0.3 / self.ws.dt).round() as usize;
                if s.captured.len() > back {
                    let old = s.captured[s.captured.len() - 1 - back];
                    link.inject(Direction::Command, lt, &old);
                }
            }
            FaultKind::CommandFlood => {
                let sealed = own_key.seal(&forged());
                for _ in 0..200 {
                    link.inject(Direction::Command, lt, &sealed);
                }
            }
            _ => {}
        }
    }

    /// One servo cycle of the workstation and its safety system: the master side, the slave side
    /// with the safety system as its stage ([`Workstation::cycle_with`]), the master device.
    pub fn cycle(&self, s: &mut SafeState, input: &OperatorInput, events: &mut Vec<TimedEvent>) {
        self.ws.cycle_with(self, s, input, events);
    }

    /// The slave side's servo cycle with the safety system (the whole of the `fulcrum slave`
    /// process's cycle; [`Workstation::slave_cycle_with`]). It does not advance the cycle count.
    pub fn slave_cycle(&self, s: &mut SafeState, events: &mut Vec<TimedEvent>) {
        self.ws.slave_cycle_with(self, s, events);
    }

    /// The slave's link supervision paused or faulted it: a safety event of its own.
    fn report_link(&self, s: &mut SafeState, t: f64) {
        let d = &self.ws.link_description;
        let silence = s.ws.slave.receiver.silence(self.ws.link_time(&s.ws));
        let (pauses, faults) = (s.ws.slave.link_pauses, s.ws.slave.link_faults);
        for (check, limit, response, new) in [
            (Check::LinkSilent, d.pause_after, Response::Pause, pauses > s.link_reported.0),
            (Check::LinkLost, d.fault_after, Response::Stop, faults > s.link_reported.1),
        ] {
            if new {
                s.events.push(SafetyEvent { time_s: t, check, what: "link".into(), value: silence, limit, response });
                if response == Response::Pause {
                    s.paused_at.get_or_insert(t);
                }
            }
        }
        s.link_reported = (pauses, faults);
        // Refused frames: an event where a spell of one kind begins (the workstation's own log
        // says where it ends and how many).
        let (_, spells) = s.ws.slave.rejected_seen;
        let now = s.ws.slave.receiver.rejected.by_reason();
        for (spell, (reason, n)) in spells.iter().zip(now) {
            if let Some(spell) = spell
                && spell.began == t
            {
                s.events.push(SafetyEvent {
                    time_s: t,
                    check: Check::LinkRefused,
                    what: format!("link: {reason}"),
                    value: (n - spell.from) as f64,
                    limit: 0.0,
                    response: Response::None,
                });
            }
        }
    }

    /// The tissue's force on the tool's tip, as joint forces (`J^T w`); updates the tip and the
    /// contact force. The cycle's first call computes the exact kinematics ([`ContactFrame`]);
    /// the others advance the tip by its Jacobian (exactly again where the Jacobian does not
    /// exist). When the true joints' forward kinematics or Jacobian cannot be computed, the last
    /// computed forces are held (never taken as zero) and `plant_failed` is set, on which the
    /// monitor stops the run.
    fn contact(&self, s: &mut SafeState) -> [f64; 7] {
        let a = Workstation::actual(&s.ws);
        let q = [a[0], a[1], a[2], a[3], a[4], a[5]];
        // The Jacobians serve the contact's force and the tip's twist for force feedback; without
        // a tissue or force feedback the cycle needs the tip alone.
        let jacobians = self.tissue.is_some() || self.ws.control.force_feedback.on();
        let frame = match s.contact_frame {
            Some(f) if f.jacobians.is_some() || !jacobians => f,
            _ => {
                let Some(f) =
                    ContactFrame::at(&self.ws.robot.slave, &self.ws.newton, &q, &s.ws.slave.theta_f, jacobians)
                else {
                    s.plant_failed = true;
                    return s.contact_joint_forces;
                };
                s.contact_frame = Some(f);
                f
            }
        };
        let tip = frame.tip_at(&q);
        s.tip = tip;
        // Joints that went non-finite after the cycle's exact solve give a non-finite tip, which
        // the depth test below would take for no contact: fail closed, as a failed solve does.
        if !tip.iter().all(|x| x.is_finite()) {
            s.plant_failed = true;
            return s.contact_joint_forces;
        }
        let Some(tissue) = &self.tissue else { return [0.0; 7] };
        let depth = tissue.depth(&tip);
        if !(depth > 0.0) {
            s.needle = NeedleState::outside();
            s.contact_force = 0.0;
            s.contact_vector = Vector3::zeros();
            s.contact_joint_forces = [0.0; 7];
            return [0.0; 7];
        }
        let Some((js, _)) = frame.jacobians else {
            s.plant_failed = true;
            return s.contact_joint_forces;
        };
        let qd = true_rates(&s.ws.slave.plant);
        let tw = js * qd;
        let w = Vector3::new(tw[3], tw[4], tw[5]);
        let v = Vector3::new(tw[0], tw[1], tw[2]) + w.cross(&tip);
        let f = match &self.needle {
            // The needle's shaft along the normal, its point at the tip: the insertion model's
            // axial force, on the depth and its rate.
            Some(needle) => {
                let n = Vector3::from(tissue.surface_normal).normalize();
                n * needle.force(&mut s.needle, depth, -v.dot(&n))
            }
            None => tissue.force(&tip, &v),
        };
        // A tip twist or a force that is not finite (NaN rates) would pass the needle's stick band
        // or the block's law as no force at all: fail closed, as a failed solve does.
        if !(v.iter().chain(f.iter()).all(|x| x.is_finite())) {
            s.plant_failed = true;
            return s.contact_joint_forces;
        }
        s.contact_force = f.norm();
        s.contact_vector = f;
        let m = tip.cross(&f);
        let tau = js.transpose() * Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        s.contact_joint_forces = [tau[0], tau[1], tau[2], tau[3], tau[4], tau[5], 0.0];
        s.contact_joint_forces
    }

    /// The tool tip's true twist `(linear, angular)` in F, by the cycle's Jacobians
    /// ([`ContactFrame`]); zero where they do not exist.
    fn tip_twist(&self, s: &SafeState) -> [f64; 6] {
        let Some(ContactFrame { jacobians: Some((js, jp)), .. }) = s.contact_frame else { return [0.0; 6] };
        let qd = true_rates(&s.ws.slave.plant);
        let v = jp * qd;
        let w = (js * qd).fixed_rows::<3>(3).into_owned();
        [v.x, v.y, v.z, w.x, w.y, w.z]
    }

    /// Moves a setpoint that would press the tissue past the bound back along the normal. When
    /// its kinematics fail (the setpoint's pose, or the limited pose's joints), the setpoint is not
    /// passed on: the last one the monitor judged safe is held and `limiter_failed` set, on which
    /// the monitor pauses.
    fn limit_force(&self, s: &mut SafeState, lim: &ForceLimit, tissue: &TissueDescription) {
        let slave = &self.ws.robot.slave;
        let sp = SlaveJoints::from_array(std::array::from_fn(|k| s.ws.slave.setpoint[k]));
        let hold = |s: &mut SafeState| {
            s.limiter_failed = true;
            if let Some(safe) = s.monitor.safe_setpoint {
                s.ws.slave.setpoint[..6].copy_from_slice(&safe[..6]);
            } else {
                s.ws.slave.setpoint[..6].copy_from_slice(&s.ws.slave.measured[..6]);
            }
        };
        let Ok(fk) = slave.fk_retrying(&sp, Some(&s.ws.slave.theta_f), &self.ws.newton) else {
            hold(s);
            return;
        };
        let tip_cmd = slave.tip(&fk.g_ft);
        let n = Vector3::from(tissue.surface_normal).normalize();
        // The tip force sensor reads the contact force (noise-free here).
        let limited = lim.step(&mut s.limiter, &tip_cmd, s.contact_force, &n, self.ws.dt);
        let shift = limited - tip_cmd;
        if shift.norm() > 0.0 {
            let mut g = fk.g_ft;
            g.p += shift;
            match slave.ik(&g, Some(&sp)) {
                Ok(ik) => s.ws.slave.setpoint[..6].copy_from_slice(&ik.joints.to_array()),
                Err(_) => hold(s),
            }
        }
    }

    /// The safety system's judgement of a cycle ([`SlaveStage::judge`]): the control program's
    /// beat and the force limiter, then `before_monitor` (when the control program ran), then the
    /// monitor on its own sensors and its response.
    pub fn judge_with(
        &self,
        s: &mut SafeState,
        t: f64,
        ran: bool,
        events: &mut Vec<TimedEvent>,
        before_monitor: impl FnOnce(&mut SafeState, &mut Vec<TimedEvent>),
    ) {
        let ws = &self.ws;
        // The slave's control program beats, unless it hangs.
        if ran {
            self.report_link(s, t);
            s.last_control = t;
            if !self.active(s, FaultKind::HeartbeatLoss, t, f64::INFINITY) {
                self.watchdog.beat(&mut s.watchdog, t);
            }
            if self.active(s, FaultKind::CommandSpike, t, ws.dt) {
                s.ws.slave.setpoint[0] += 5e-3;
            }
            if self.active(s, FaultKind::OutOfRangeSetpoint, t, 0.5) {
                s.ws.slave.setpoint[4] = 1.2;
            }
            // The local force limiter: a setpoint pressing the tissue past its bound moves back.
            s.limiter_failed = false;
            if let (Some(lim), Some(tissue)) = (&self.limiter, &self.tissue) {
                self.limit_force(s, lim, tissue);
            }
        }
        // A FAULT from any path (the link's supervision among them) is a stop: power cut and
        // latched, as the monitor's own.
        if s.ws.slave.machine.state == OperatingState::Fault && s.monitor.latched != Response::Stop {
            s.monitor.latched = Response::Stop;
            s.power_cut_at.get_or_insert(t);
            // The operator's stop that came over the link this cycle is the safety system's event.
            let cycle = s.ws.cycle;
            if events.iter().rev().take_while(|e| e.cycle == cycle).any(|e| e.event == Event::EmergencyStop) {
                s.events.push(stop_pressed(t, "link"));
            }
        }
        // A stage between the control program and the monitor (the guard between two arms)
        // changes the setpoint here, where the monitor judges what it passed on.
        if ran {
            before_monitor(s, events);
        }
        // The monitor, on its own sensors.
        let redundant = self.redundant(s, t);
        let p = &s.ws.slave.plant;
        let u = MonitorInput {
            t,
            dt: ws.dt,
            primary: self.primary(&s.ws),
            redundant,
            analog_volts: [s.ws.slave.readings.roll_volts, s.ws.slave.readings.gripper_volts],
            analog_range: ws.plant.description.sensors.roll_sensor.adc_range,
            currents: [
                p.linear[0].current,
                p.linear[1].current,
                p.linear[2].current,
                p.tool_roll.current,
                p.wrist_yaw.current,
            ],
            pressure_command: [s.ws.slave.command[4], s.ws.slave.command[6]],
            pressure_measured: [p.roll.bladder_differential(), p.gripper.bladder_differential()],
            // The gross stage holds the arm on the fulcrum by construction (its kinematics are
            // exact), so the port feels no lateral force in this model.
            trocar_force: 0.0,
            setpoint: s.ws.slave.setpoint,
            controller_cycle: t - s.last_control + ws.dt,
            force_limiter_failed: s.limiter_failed,
            plant_failed: s.plant_failed,
            powered: s.ws.slave.machine.powered(),
        };
        let verdict = self.monitor.step(&mut s.monitor, &u, &mut s.events);
        match verdict.response {
            Response::None => {}
            Response::Clamp => s.ws.slave.setpoint = verdict.setpoint,
            Response::Pause => {
                if s.ws.slave.machine.state == OperatingState::Enabled {
                    let _ = ws.command(&mut s.ws, Command::Pause, events);
                    s.paused_at.get_or_insert(t);
                }
                // Hold where it is, from this cycle on.
                s.hold_at(&u.primary, 7);
            }
            Response::Stop => {
                if s.ws.slave.machine.state != OperatingState::Fault {
                    ws.fault(&mut s.ws, events);
                    s.power_cut_at.get_or_insert(t);
                }
            }
        }
    }

    /// The operator's emergency stop (the console's button, wired to the power stage, not a
    /// command over the link): the power stage is cut from the next plant step on and stays cut,
    /// FAULT, as the monitor's own stop, and the press is a safety event. Only a new session
    /// powers the slave again.
    pub fn emergency_stop(&self, s: &mut SafeState, what: &str, events: &mut Vec<TimedEvent>) {
        let t = self.ws.time(&s.ws);
        s.events.push(stop_pressed(t, what));
        s.monitor.latched = Response::Stop;
        s.power_cut_at.get_or_insert(t);
        if s.ws.slave.machine.state != OperatingState::Fault {
            self.ws.fault(&mut s.ws, events);
        }
    }

    /// The operator's console went away (its connection dropped): the slave pauses and holds,
    /// as the link's supervision pauses it when the master falls silent, and says so.
    pub fn operator_lost(&self, s: &mut SafeState, what: &str, events: &mut Vec<TimedEvent>) {
        let t = self.ws.time(&s.ws);
        if s.ws.slave.machine.state != OperatingState::Enabled {
            return;
        }
        s.events.push(SafetyEvent {
            time_s: t,
            check: Check::LinkSilent,
            what: what.into(),
            value: 0.0,
            limit: 0.0,
            response: Response::Pause,
        });
        let _ = self.ws.command(&mut s.ws, Command::Pause, events);
        s.paused_at.get_or_insert(t);
    }

    /// How far the true tip is past the safety boundary (m; 0 inside): the workspace's and the
    /// forbidden regions'.
    pub fn excursion(&self, s: &SafeState) -> f64 {
        let ex = self.monitor.workspace_excess(&s.tip);
        let (depth, _) = self.monitor.forbidden_depth(&s.tip);
        ex.max(depth).max(0.0)
    }
}

/// The safety system as the slave side's stage (Fig. 11): the control program's beats and the
/// force limiter after it plans, the monitor on its own sensors, the grasp bound on the servos'
/// commands, and the power stage under the watchdog at every plant step; the faults of a campaign
/// strike where they would on the robot.
impl SlaveStage for SafeWorkstation {
    type State = SafeState;

    fn workstation(s: &mut SafeState) -> &mut WorkstationState {
        &mut s.ws
    }

    fn begin(&self, s: &mut SafeState, t: f64) -> bool {
        s.contact_frame = None;
        self.inject(s, t);
        !self.active(s, FaultKind::ControllerHang, t, f64::INFINITY)
    }

    fn judge(&self, s: &mut SafeState, t: f64, ran: bool, events: &mut Vec<TimedEvent>) {
        self.judge_with(s, t, ran, events, |_, _| {});
    }

    fn shape(&self, s: &mut SafeState, mut u: PlantInput) -> PlantInput {
        // The grasp bound: the jaws' pressure never exceeds what gives the bound's force.
        u.gripper_pressure = u.gripper_pressure.clamp(-self.grip_pressure_max, self.grip_pressure_max);
        s.held = Some(u);
        u
    }

    fn held(&self, s: &mut SafeState) -> Option<PlantInput> {
        s.held
    }

    fn actuate(&self, s: &mut SafeState, t: f64, mut u: PlantInput) -> PlantInput {
        if self.active(s, FaultKind::ActuatorRunaway, t, f64::INFINITY) {
            u.voltages[2] = 24.0;
        }
        if self.active(s, FaultKind::ActuatorSaturation, t, f64::INFINITY) {
            u.voltages[1] = u.voltages[1].clamp(-0.3, 0.3);
        }
        u
    }

    fn substep(&self, s: &mut SafeState, tp: f64, u: &mut PlantInput, events: &mut Vec<TimedEvent>) {
        // The power stage passes the commands only while the watchdog sees beats and the monitor
        // has not stopped.
        let on = self.watchdog.powered(&mut s.watchdog, tp) && s.monitor.latched != Response::Stop;
        if !on && s.watchdog.tripped_at.is_some() && s.power_cut_at.is_none() {
            s.power_cut_at = Some(tp);
            self.ws.fault(&mut s.ws, events);
            let last = s.watchdog.last_beat.unwrap_or(0.0);
            s.events.push(SafetyEvent {
                time_s: tp,
                check: Check::Heartbeat,
                what: "watchdog".into(),
                value: tp - last,
                limit: self.watchdog.timeout,
                response: Response::Stop,
            });
        }
        s.powered = on;
        if !on {
            u.voltages = [0.0; 5];
            u.roll_pressure = 0.0;
            u.gripper_pressure = 0.0;
        }
        // With tissue, its force is felt at every plant step; without, no forward kinematics
        // runs inside the plant's loop.
        if self.tissue.is_some() {
            u.external = self.contact(s);
        }
    }

    fn end(&self, s: &mut SafeState) {
        if self.tissue.is_none() {
            // The true tip, once a cycle, for the excursion past the boundary.
            let _ = self.contact(s);
        }
        // The tool's force sensor, read at the cycle's end: the next feedback carries it (a point
        // contact: no torque about the tip).
        let f = s.contact_vector;
        s.ws.slave.measured_cf = [f.x, f.y, f.z, 0.0, 0.0, 0.0];
        // The tip's twist, once, for force feedback and for the tactile array's rate.
        let touching = self.tissue.is_some() && self.needle.is_none() && s.contact_force > 0.0;
        let twist = (self.ws.control.force_feedback.on() || touching).then(|| self.tip_twist(s));
        if self.ws.control.force_feedback.on() {
            s.ws.slave.measured_cv = twist.unwrap_or_default();
        }
        // The tactile array, read at the cycle's end as the force sensor is: the block pressing
        // on the jaws' tip. A held needle keeps the tip off the array: it reads nothing.
        s.ws.slave.tactile = match (&self.tissue, twist) {
            (Some(tissue), Some(v)) if touching => {
                let n = Vector3::from(tissue.surface_normal).normalize();
                let rate = -Vector3::new(v[0], v[1], v[2]).dot(&n);
                self.ws.plant.description.tactile.read(tissue, &s.tip, rate)
            }
            _ => [0.0; fulcrum_plant::tactile::TAXELS],
        };
    }
}
