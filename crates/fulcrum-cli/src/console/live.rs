//! The workstation live on the wall clock, as the console drives it: the operator's presses and
//! hand motion in, the state the page draws out.
//!
//! The console stands where the surgeon sits: its presses (enable, home, pause, resume, disable)
//! cross the link as the scripted console's do, its hand moves the master's handle, its clutch is
//! the engage level the master sends. The emergency stop is not a command over the link: it is
//! wired to the slave's power stage ([`SafeWorkstation::emergency_stop`]), applied at the start of
//! the servo cycle after the press arrives.

use std::time::Instant;

use fulcrum_kinematics::se3::{Se3, exp3};
use fulcrum_link::StateCommand;
use fulcrum_plant::master_device::HandIntent;
use fulcrum_safety::SafetyEvent;
use fulcrum_sim::safety::{SafeState, SafeWorkstation};
use fulcrum_sim::workstation::{OperatorInput, TimedEvent};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Fastest hand the console asks for (m/s): a quick surgeon's hand.
pub const MAX_SPEED: f64 = 0.25;
/// Fastest hand rotation the console asks for (rad/s).
pub const MAX_ANGULAR_SPEED: f64 = 2.0;
/// How far the hand may go from the handle's home pose along each axis of the master's base
/// frame (m): the master's own reach about its home.
pub const HAND_REACH: f64 = 0.08;
/// A hand velocity holds this long after the message that set it (s): a page that stops sending
/// (a lost connection, a key held as the tab lost focus) stops the hand.
pub const DEADMAN_S: f64 = 0.25;
/// Seconds of history the page's strip charts show (its `WINDOW_S`).
pub const PLOT_WINDOW_S: f64 = 10.0;
/// Least and largest motion scale the console sets (slave motion over master motion).
pub const SCALE_RANGE: [f64; 2] = [0.05, 1.0];

/// What the operator does at the console: one message of the page (`{"op": ...}`).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    /// CRTK `enable`.
    Enable,
    /// CRTK `disable`.
    Disable,
    /// CRTK `home`.
    Home,
    /// CRTK `pause`.
    Pause,
    /// CRTK `resume`.
    Resume,
    /// Engage teleoperation (the engage level the master sends, while the clutch is not held).
    Engage,
    /// Disengage teleoperation.
    Disengage,
    /// The clutch pressed or released: pressed, the master moves without the slave.
    Clutch {
        /// Whether it is held.
        pressed: bool,
    },
    /// The supervisory mode's mark button pressed or released: its press takes the handle's
    /// pose as the next goal.
    Mark {
        /// Whether it is held.
        pressed: bool,
    },
    /// The emergency stop.
    Stop,
    /// A new session: the slave powered down and its state fresh (the way out of an emergency
    /// stop, as a robot's power cycle).
    Restart,
    /// The hand's velocity in the master's base frame, held for [`DEADMAN_S`].
    Move {
        /// Linear (m/s).
        v: [f64; 3],
        /// Angular (rad/s).
        #[serde(default)]
        w: [f64; 3],
    },
    /// The grip, 0 open to 1 closed.
    Grip {
        /// The grip.
        value: f64,
    },
    /// The motion scale (slave over master), set while teleoperation is not engaged.
    Scale {
        /// The scale.
        value: f64,
    },
    /// Replay: go to a time of the log (s).
    Seek {
        /// The time.
        t: f64,
    },
    /// Replay: play or hold.
    Play {
        /// Whether it plays.
        playing: bool,
    },
    /// The page measures its round trip to the console: answered at once with `pong`.
    Ping {
        /// The page's number for it.
        id: u64,
    },
}

impl Request {
    /// Parses one message, checking its values: an error names the key and the value.
    pub fn parse(text: &str) -> Result<Self, String> {
        let r: Self = serde_json::from_str(text).map_err(|e| format!("not a console request: {e}"))?;
        let speed = |key: &str, x: &[f64; 3], max: f64| {
            let norm = x.iter().map(|a| a * a).sum::<f64>().sqrt();
            if x.iter().all(|a| a.is_finite()) && norm <= max {
                Ok(())
            } else {
                Err(format!("{key} = {x:?}: must be finite and of magnitude at most {max}"))
            }
        };
        match r {
            Self::Move { v, w } => {
                speed("move.v", &v, MAX_SPEED)?;
                speed("move.w", &w, MAX_ANGULAR_SPEED)?;
            }
            Self::Grip { value } if !(0.0..=1.0).contains(&value) => {
                return Err(format!("grip.value = {value}: must be in [0, 1]"));
            }
            Self::Scale { value } if !(SCALE_RANGE[0]..=SCALE_RANGE[1]).contains(&value) => {
                return Err(format!("scale.value = {value}: must be in [{}, {}]", SCALE_RANGE[0], SCALE_RANGE[1]));
            }
            Self::Seek { t } if !t.is_finite() => return Err(format!("seek.t = {t}: must be finite")),
            _ => {}
        }
        Ok(r)
    }
}

/// How the last emergency stop went: from the press's arrival at the console to the servo cycle
/// that cut the power.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct StopRecord {
    /// The servo cycle that applied it.
    pub cycle: u64,
    /// Servo cycles from the arrival to the cycle that applied it.
    pub cycles_after_arrival: u64,
    /// Wall time from the arrival to the application (ms).
    pub latency_ms: f64,
}

/// The operator's hand and controls at the console, as the page sets them: what the embedded
/// workstation and the master side of a remote slave both take each cycle.
#[derive(Clone, Debug)]
pub struct Hand {
    /// Where the hand asks the handle to be.
    pub pose: Se3,
    /// Its velocity (m/s, rad/s), held until [`DEADMAN_S`] after the request that set it.
    pub v: Vector3<f64>,
    /// Angular velocity.
    pub w: Vector3<f64>,
    moved_at: u64,
    /// The grip.
    pub grip: f64,
    /// The operator asks for teleoperation.
    pub engage: bool,
    /// The clutch is held.
    pub clutch: bool,
    /// The supervisory mode's mark button is held.
    pub mark: bool,
    /// A press of the mark button that no servo cycle has seen yet: a click whose press and
    /// release arrive before the same cycle still marks (the rising edge is the master side's).
    mark_pressed: bool,
}

impl Hand {
    /// The hand resting on the handle at `home`, open, disengaged.
    pub fn new(home: Se3) -> Self {
        Self {
            pose: home,
            v: Vector3::zeros(),
            w: Vector3::zeros(),
            moved_at: 0,
            grip: 0.0,
            engage: false,
            clutch: false,
            mark: false,
            mark_pressed: false,
        }
    }

    /// Takes the requests that are the hand's (engage, clutch, mark, move, grip) at servo cycle
    /// `cycle`; false for the others.
    pub fn apply(&mut self, r: &Request, cycle: u64) -> bool {
        match *r {
            Request::Engage => self.engage = true,
            Request::Disengage => self.engage = false,
            Request::Clutch { pressed } => self.clutch = pressed,
            Request::Mark { pressed } => {
                self.mark = pressed;
                self.mark_pressed |= pressed;
            }
            Request::Move { v, w } => {
                self.v = Vector3::from(v);
                self.w = Vector3::from(w);
                self.moved_at = cycle;
            }
            Request::Grip { value } => self.grip = value,
            _ => return false,
        }
        true
    }

    /// The hand stops and lets go of teleoperation.
    pub fn release(&mut self) {
        (self.v, self.w, self.engage, self.mark, self.mark_pressed) =
            (Vector3::zeros(), Vector3::zeros(), false, false, false);
    }

    /// The operator's input for servo cycle `cycle` of period `dt`: the hand moved by its
    /// velocity (stopped at the dead-man time, kept within [`HAND_REACH`] of `home`).
    pub fn input(&mut self, home: &Se3, cycle: u64, dt: f64) -> OperatorInput {
        if cycle.saturating_sub(self.moved_at) as f64 * dt > DEADMAN_S {
            (self.v, self.w) = (Vector3::zeros(), Vector3::zeros());
        }
        let mut v = self.v;
        for k in 0..3 {
            let next = self.pose.p[k] + v[k] * dt;
            let clamped = next.clamp(home.p[k] - HAND_REACH, home.p[k] + HAND_REACH);
            if clamped != next {
                v[k] = 0.0;
            }
            self.pose.p[k] = clamped;
        }
        // Taken every cycle, held or not: a press is seen once more at most.
        let pressed = std::mem::take(&mut self.mark_pressed);
        let angle = self.w.norm() * dt;
        if angle > 0.0 {
            self.pose.r = exp3(&self.w.normalize(), angle) * self.pose.r;
        }
        OperatorInput {
            hand: HandIntent { pose: self.pose, velocity: v, angular_velocity: self.w },
            grip: self.grip,
            engage: self.engage && !self.clutch,
            mark_goal: pressed || self.mark,
        }
    }
}

/// The link's round trip (ms) as the master side last measured it: from sending a command to
/// receiving the feedback that echoed it ([`fulcrum_link::clock::ClockSync::last_exchange`]).
pub fn round_trip_ms(m: &fulcrum_sim::workstation::MasterSideState) -> Option<f64> {
    m.clock.last_exchange.map(|(sent, back)| (back - sent) * 1e3)
}

/// The stop's record for a press that arrived at `arrived` (when, at which cycle), applied at
/// `cycle`.
pub fn stop_record(cycle: u64, arrived: (Instant, u64)) -> StopRecord {
    StopRecord {
        cycle,
        cycles_after_arrival: cycle.saturating_sub(arrived.1),
        latency_ms: arrived.0.elapsed().as_secs_f64() * 1e3,
    }
}

/// The live session: the workstation, its state and the operator's hand.
pub struct Live {
    /// The workstation with its safety system.
    pub sw: SafeWorkstation,
    /// Its state.
    pub s: SafeState,
    seed: u64,
    sessions: u64,
    /// The operator's hand.
    pub hand: Hand,
    events: Vec<TimedEvent>,
    safety_sent: usize,
    notes: Vec<String>,
    /// The last emergency stop.
    pub stop: Option<StopRecord>,
}

impl Live {
    /// A session on `sw`, its noise drawn from `seed`.
    pub fn new(sw: SafeWorkstation, seed: u64) -> Self {
        let s = sw.initial_state(seed, None);
        let hand = Hand::new(sw.ws.handle_home);
        Self {
            sw,
            s,
            seed,
            sessions: 1,
            hand,
            events: Vec::with_capacity(64),
            safety_sent: 0,
            notes: Vec::new(),
            stop: None,
        }
    }
}

impl super::Session for Live {
    fn dt(&self) -> f64 {
        self.sw.ws.dt
    }

    fn cycle(&self) -> u64 {
        self.s.ws.cycle
    }

    fn apply(&mut self, r: Request, arrived: (Instant, u64)) {
        if self.hand.apply(&r, self.s.ws.cycle) {
            return;
        }
        let press = |l: &mut Self, c| l.sw.ws.request(&mut l.s.ws, c);
        match r {
            Request::Enable => press(self, StateCommand::Enable),
            Request::Disable => press(self, StateCommand::Disable),
            Request::Home => press(self, StateCommand::Home),
            Request::Pause => press(self, StateCommand::Pause),
            Request::Resume => press(self, StateCommand::Resume),
            Request::Stop => {
                // Wired to the power stage: not a command over the link.
                self.sw.emergency_stop(&mut self.s, "console", &mut self.events);
                self.hand.release();
                self.stop = Some(stop_record(self.s.ws.cycle, arrived));
            }
            Request::Restart => {
                self.s = self.sw.initial_state(self.seed.wrapping_add(self.sessions), None);
                self.sessions += 1;
                self.hand = Hand::new(self.sw.ws.handle_home);
                self.safety_sent = 0;
                self.notes.push(format!("session {} started: the slave is powered down", self.sessions));
            }
            Request::Scale { value } => {
                if self.s.ws.slave.machine.teleop_engaged && !self.hand.clutch {
                    self.notes.push(format!(
                        "scale {value} refused: the motion scale changes only while teleoperation is disengaged or the clutch is held"
                    ));
                } else {
                    self.sw.ws.teleop.position_scale = value;
                    self.notes.push(format!("motion scale {value}"));
                }
            }
            Request::Seek { .. } | Request::Play { .. } => {
                self.notes.push("seek and play are for a log played back (`fulcrum console --replay LOG`)".into());
            }
            Request::Ping { .. }
            | Request::Engage
            | Request::Disengage
            | Request::Clutch { .. }
            | Request::Mark { .. }
            | Request::Move { .. }
            | Request::Grip { .. } => {}
        }
    }

    /// The console went away: the slave pauses, the hand stops and lets go of the clutch.
    fn operator_lost(&mut self) {
        self.sw.operator_lost(&mut self.s, "console", &mut self.events);
        self.hand.release();
        self.notes.push("the operator's page disconnected: the slave paused".into());
    }

    /// One servo cycle: the hand moves, the workstation cycles.
    fn step(&mut self) {
        let input = self.hand.input(&self.sw.ws.handle_home, self.s.ws.cycle, self.sw.ws.dt);
        self.sw.cycle(&mut self.s, &input, &mut self.events);
    }

    fn frame(&mut self, stats: Stats, clients: usize) -> StateFrame {
        self.frame_now(stats, clients)
    }

    fn state(&self) -> &'static str {
        self.s.ws.slave.machine.state.crtk()
    }

    fn safety_events(&self) -> usize {
        self.s.events.len()
    }
}

impl Live {
    /// The state now, with what happened since the last call (events, notes).
    pub fn frame_now(&mut self, stats: Stats, ws_clients: usize) -> StateFrame {
        let ws = &self.sw.ws;
        let s = &self.s;
        let m = &s.ws.slave.machine;
        let slave = &ws.robot.slave;
        let v3 = |x: &Vector3<f64>| [x.x, x.y, x.z];
        let events = std::mem::take(&mut self.events);
        let safety = s.events.get(self.safety_sent..).unwrap_or_default().to_vec();
        self.safety_sent = s.events.len();
        StateFrame {
            kind: "state",
            t: ws.time(&s.ws),
            cycle: s.ws.cycle,
            session: self.sessions,
            state: m.state.crtk(),
            homed: m.is_homed,
            busy: m.is_busy,
            engaged: m.teleop_engaged,
            powered: s.powered,
            clutch: self.hand.clutch,
            engage: self.hand.engage,
            grip: self.hand.grip,
            scale: ws.teleop.position_scale,
            setpoint: s.ws.slave.setpoint,
            measured: s.ws.slave.measured,
            tip: v3(&slave.tip(&s.ws.slave.measured_cp)),
            setpoint_tip: v3(&slave.tip(&s.ws.slave.setpoint_cp)),
            bodies: Bodies::of(slave, &s.ws.slave.measured_cp),
            tool: pose(&s.ws.slave.measured_cp),
            handle: pose(&s.ws.master.master_cp),
            hand: pose(&self.hand.pose),
            hand_force: [s.ws.master.servo_cf[0], s.ws.master.servo_cf[1], s.ws.master.servo_cf[2]],
            contact_force: v3(&s.contact_vector),
            link_rtt_ms: round_trip_ms(&s.ws.master),
            prediction: Prediction::of_master(slave, &s.ws.master),
            tactile: s.ws.master.tactile_display,
            events,
            safety,
            notes: std::mem::take(&mut self.notes),
            stop: self.stop,
            stats,
            clients: ws_clients,
            playing: None,
            others: Vec::new(),
        }
    }
}

/// What the page is told once, on connecting: the robot, its limits and the scene.
pub fn hello(sw: &SafeWorkstation, role: &'static str) -> Hello {
    let ws = &sw.ws;
    let d = &sw.monitor.d;
    Hello {
        kind: "hello",
        role,
        robot: ws.robot.description.robot.name.clone(),
        period_s: ws.dt,
        joints: fulcrum_control::SERVO_JOINTS,
        joint_limits: d.joint_limits,
        workspace: Workspace {
            tip_distance: d.tip_distance,
            cone_half_angle_deg: d.cone_half_angle_deg,
            forbidden: d.forbidden.iter().map(|f| (f.name.clone(), f.centre, f.radius)).collect(),
        },
        tissue: sw.tissue.as_ref().map(|t| Tissue {
            surface_point: t.surface_point,
            surface_normal: t.surface_normal,
            inclusion_centre: t.inclusion_centre,
            inclusion_radius: t.inclusion_radius,
        }),
        r_fm: matrix(&ws.teleop.r_fm),
        handle_home: pose(&ws.handle_home),
        hand_reach: HAND_REACH,
        scale_range: SCALE_RANGE,
        replay: None,
    }
}

/// A pose for the page: position and the rotation matrix by rows.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Pose {
    /// Position (m).
    pub p: [f64; 3],
    /// Rotation, row-major.
    pub r: [f64; 9],
}

fn matrix(r: &nalgebra::Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|k| r[(k / 3, k % 3)])
}

/// A pose for the page.
pub fn pose(g: &Se3) -> Pose {
    Pose { p: [g.p.x, g.p.y, g.p.z], r: matrix(&g.r) }
}

/// The safety monitor's workspace boundary in F: the tip's distance band from the fulcrum, its
/// cone about F z, and the forbidden spheres.
#[derive(Clone, Debug, Serialize)]
pub struct Workspace {
    /// Least and largest distance of the tip from the fulcrum (m).
    pub tip_distance: [f64; 2],
    /// Largest angle of the tip from F z (deg).
    pub cone_half_angle_deg: f64,
    /// Forbidden spheres: name, centre (m), radius (m).
    pub forbidden: Vec<(String, [f64; 3], f64)>,
}

/// The tissue in F.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Tissue {
    /// A point of its surface (m).
    pub surface_point: [f64; 3],
    /// Its outward normal.
    pub surface_normal: [f64; 3],
    /// The inclusion's centre (m).
    pub inclusion_centre: [f64; 3],
    /// The inclusion's radius (m).
    pub inclusion_radius: f64,
}

/// The page's first message.
#[derive(Clone, Debug, Serialize)]
pub struct Hello {
    /// `hello`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// `operator` (may command) or `observer` (sees only).
    pub role: &'static str,
    /// The robot's name.
    pub robot: String,
    /// Servo period (s).
    pub period_s: f64,
    /// The joints' names, in the order of every joint array.
    pub joints: [&'static str; 7],
    /// The monitor's joint ranges.
    pub joint_limits: [[f64; 2]; 7],
    /// The monitor's workspace.
    pub workspace: Workspace,
    /// The tissue, if one is placed.
    pub tissue: Option<Tissue>,
    /// The master's base frame in F (`R_FM`, row-major).
    pub r_fm: [f64; 9],
    /// The handle's home pose in the master's base frame.
    pub handle_home: Pose,
    /// [`HAND_REACH`] (m).
    pub hand_reach: f64,
    /// [`SCALE_RANGE`].
    pub scale_range: [f64; 2],
    /// The log played back, in a replay.
    pub replay: Option<super::replay::ReplayInfo>,
}

/// The slave's bodies in F, as segments (m).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Bodies {
    /// The instrument's shaft.
    pub shaft: [[f64; 3]; 2],
    /// The jaws.
    pub jaws: [[f64; 3]; 2],
    /// The five-DOF arm.
    pub arm: [[f64; 3]; 2],
    /// The two six-DOF legs.
    pub legs: [[[f64; 3]; 2]; 2],
}

impl Bodies {
    /// The bodies of the slave at tool pose `g_ft` ([`fulcrum_kinematics::SlaveModel::bodies`]).
    pub fn of(slave: &fulcrum_kinematics::SlaveModel, g_ft: &Se3) -> Self {
        Self::of_in(slave, g_ft, &Se3::identity())
    }

    /// [`Bodies::of`], moved by `g` (another frame's points in this one's).
    pub fn of_in(slave: &fulcrum_kinematics::SlaveModel, g_ft: &Se3, g: &Se3) -> Self {
        let b = slave.bodies(g_ft);
        let v3 = |x: &Vector3<f64>| {
            let y = g.transform_point(x);
            [y.x, y.y, y.z]
        };
        Self {
            shaft: b.shaft.map(|x| v3(&x)),
            jaws: b.jaws.map(|x| v3(&x)),
            arm: b.arm.map(|x| v3(&x)),
            legs: b.legs.map(|l| l.map(|x| v3(&x))),
        }
    }
}

/// What the console's server counted of the pages' messages.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Stats {
    /// Requests applied.
    pub accepted: u64,
    /// Messages that were not a valid request (not text, not JSON, an unknown op, a bad value).
    pub malformed: u64,
    /// Messages over the size bound.
    pub oversized: u64,
    /// Commands from an observer, or without a session's token.
    pub refused: u64,
}

/// The state the page draws, about 30 times a second.
#[derive(Clone, Debug, Serialize)]
pub struct StateFrame {
    /// `state`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Simulated time of the session (s).
    pub t: f64,
    /// Servo cycles done.
    pub cycle: u64,
    /// The session's number (a restart begins the next).
    pub session: u64,
    /// The CRTK operating state.
    pub state: &'static str,
    /// Homed.
    pub homed: bool,
    /// Homing.
    pub busy: bool,
    /// Teleoperation engaged.
    pub engaged: bool,
    /// The power stage passes the commands.
    pub powered: bool,
    /// The clutch is held.
    pub clutch: bool,
    /// The operator asks for teleoperation.
    pub engage: bool,
    /// The grip asked for.
    pub grip: f64,
    /// The motion scale.
    pub scale: f64,
    /// The servos' setpoint `l0 l1 l2 theta0 theta1 theta2 gripper`.
    pub setpoint: [f64; 7],
    /// The joints as the robot's sensors measure them.
    pub measured: [f64; 7],
    /// The tip by the measured joints (F, m).
    pub tip: [f64; 3],
    /// The tip of the setpoint's pose (F, m).
    pub setpoint_tip: [f64; 3],
    /// The slave's bodies by the measured pose.
    pub bodies: Bodies,
    /// The tool's measured pose in F.
    pub tool: Pose,
    /// The master's handle by its encoders, in the master's base frame.
    pub handle: Pose,
    /// Where the operator's hand asks the handle to be.
    pub hand: Pose,
    /// The force the master's motors put on the hand (master base frame, N).
    pub hand_force: [f64; 3],
    /// The tissue's force on the tool (F, N).
    pub contact_force: [f64; 3],
    /// The link's round trip between the console side and the slave side (ms): the last exchange
    /// the master side measured the clocks on ([`round_trip_ms`]).
    pub link_rtt_ms: Option<f64>,
    /// The workstation's events since the last frame.
    pub events: Vec<TimedEvent>,
    /// The safety system's events since the last frame.
    pub safety: Vec<SafetyEvent>,
    /// The console's own notes since the last frame.
    pub notes: Vec<String>,
    /// The last emergency stop.
    pub stop: Option<StopRecord>,
    /// The server's counts.
    pub stats: Stats,
    /// Pages connected.
    pub clients: usize,
    /// A replay: whether it plays (none: live).
    pub playing: Option<bool>,
    /// A setup's replay: the other arms' bodies, in this arm's fulcrum frame.
    pub others: Vec<OtherArm>,
    /// The supervisory mode: the tip where the console predicts the tool, and where the slave
    /// last confirmed it (none under the other architectures, or disengaged).
    pub prediction: Option<Prediction>,
    /// The console's tactile display: the tactile array at the jaws' tip as the last feedback
    /// carried it, row by row (Pa; zero out of contact; `docs/plant.md`).
    pub tactile: [f64; fulcrum_link::message::TAXELS],
}

/// The supervisory mode's display (`docs/teleoperation.md`): the predicted and the confirmed
/// tool tip, in F.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Prediction {
    /// The tip of the console's predicted pose (F, m).
    pub predicted_tip: [f64; 3],
    /// The tip of the pose the slave last confirmed, its `measured_cp` in the feedback (F, m).
    pub confirmed_tip: [f64; 3],
    /// The goals the master has sent in this session (live; none in a replay).
    pub goals: Option<u64>,
}

impl Prediction {
    /// The display of a predicted and a confirmed pose, each's jaws' tip.
    pub fn of(slave: &fulcrum_kinematics::SlaveModel, predicted: &Se3, confirmed: &Se3) -> Self {
        let v3 = |x: Vector3<f64>| [x.x, x.y, x.z];
        Self { predicted_tip: v3(slave.tip(predicted)), confirmed_tip: v3(slave.tip(confirmed)), goals: None }
    }

    /// The master side's: its prediction and its last feedback's pose, while it predicts.
    pub fn of_master(
        slave: &fulcrum_kinematics::SlaveModel,
        m: &fulcrum_sim::workstation::MasterSideState,
    ) -> Option<Self> {
        let (predicted, fb) = (m.predicted_cp?, m.feedback.as_ref()?);
        Some(Self { goals: Some(m.goals_sent), ..Self::of(slave, &predicted, &fb.measured_cp) })
    }
}

/// Another arm of a setup, as the page draws it beside the arm played back.
#[derive(Clone, Debug, Serialize)]
pub struct OtherArm {
    /// Its name.
    pub name: String,
    /// Its bodies, in the played arm's fulcrum frame.
    pub bodies: Bodies,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::Session;

    #[test]
    fn a_request_out_of_range_is_refused_by_its_key_and_value() {
        assert_eq!(Request::parse(r#"{"op":"enable"}"#), Ok(Request::Enable));
        assert_eq!(Request::parse(r#"{"op":"clutch","pressed":true}"#), Ok(Request::Clutch { pressed: true }));
        let e = Request::parse(r#"{"op":"move","v":[0.3,0,0]}"#).unwrap_err();
        assert!(e.contains("move.v") && e.contains("0.3"), "{e}");
        let e = Request::parse(r#"{"op":"grip","value":1.5}"#).unwrap_err();
        assert!(e.contains("grip.value = 1.5"), "{e}");
        let e = Request::parse(r#"{"op":"scale","value":0}"#).unwrap_err();
        assert!(e.contains("scale.value = 0"), "{e}");
        for bad in ["", "{", "[]", r#"{"op":"launch"}"#, r#"{"op":"move"}"#, r#"{"op":"move","v":[1e400,0,0]}"#] {
            assert!(Request::parse(bad).is_err(), "{bad}");
        }
    }

    /// A click of the mark button whose press and release arrive before the same servo cycle is
    /// seen by that cycle, once; a held button is seen while it is held.
    #[test]
    fn a_quick_click_of_the_mark_button_is_not_lost() {
        let mut hand = Hand::new(Se3::identity());
        let dt = 1e-3;
        assert!(hand.apply(&Request::Mark { pressed: true }, 0));
        assert!(hand.apply(&Request::Mark { pressed: false }, 0));
        assert!(hand.input(&Se3::identity(), 1, dt).mark_goal, "the click's cycle");
        assert!(!hand.input(&Se3::identity(), 2, dt).mark_goal, "the cycle after");
        hand.apply(&Request::Mark { pressed: true }, 2);
        for cycle in 3..6 {
            assert!(hand.input(&Se3::identity(), cycle, dt).mark_goal, "held, cycle {cycle}");
        }
        hand.apply(&Request::Mark { pressed: false }, 6);
        assert!(!hand.input(&Se3::identity(), 7, dt).mark_goal, "released");
        // Released with the hand (the page gone): no press is left over.
        hand.apply(&Request::Mark { pressed: true }, 7);
        hand.release();
        assert!(!hand.input(&Se3::identity(), 8, dt).mark_goal);
    }

    #[test]
    fn the_hand_moves_under_a_held_velocity_and_stops_at_the_deadman() {
        let sw = SafeWorkstation::new(fulcrum_kinematics::Robot::berkeley_ucsf_1999(), None).unwrap();
        let mut live = Live::new(sw, 1);
        let home = live.hand.pose.p;
        live.apply(Request::Move { v: [0.1, 0.0, 0.0], w: [0.0; 3] }, (Instant::now(), 0));
        let cycles = (2.0 * DEADMAN_S / live.sw.ws.dt) as usize;
        for _ in 0..cycles {
            live.step();
        }
        // It moved for the deadman's time, then held.
        let moved = live.hand.pose.p.x - home.x;
        assert!((moved - 0.1 * DEADMAN_S).abs() < 0.1 * 2.0 * live.sw.ws.dt, "moved {moved} m");
        assert_eq!(live.hand.v, Vector3::zeros());
        let f = live.frame(Stats::default(), 1);
        assert_eq!(f.state, "DISABLED");
        assert!((f.hand.p[0] - live.hand.pose.p.x).abs() < 1e-12);
    }
}
