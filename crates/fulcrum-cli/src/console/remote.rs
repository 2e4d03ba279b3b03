//! `fulcrum console --slave ENDPOINT`: the console as the master side of a `fulcrum slave` over
//! Zenoh. The page's hand drives the master device here; the commands and the operator's presses
//! cross the network; what the page sees is what the slave's feedback says. The emergency stop
//! goes as the link's request 7, ahead of any press waiting, and the slave applies it on arrival
//! (a fault, its power stage cut by its own safety system).

use std::time::Instant;

use fulcrum_control::OperatingState;
use fulcrum_control::force_feedback::Architecture;
use fulcrum_kinematics::Robot;
use fulcrum_kinematics::se3::Se3;
use fulcrum_link::auth::Key;
use fulcrum_link::net::{NetLink, NetOptions, wall_clock};
use fulcrum_link::sim::{Impairment, SimLink};
use fulcrum_link::{Direction, Frame, StateCommand};
use fulcrum_sim::remote::{MAX_FRAMES_PER_CYCLE, master_tick, take_arrived};
use fulcrum_sim::{Workstation, WorkstationState};
use nalgebra::Vector3;

use super::live::{Bodies, Hand, Request, StateFrame, Stats, StopRecord, pose, round_trip_ms, stop_record};

/// The master side of a remote slave.
pub struct Remote {
    ws: Workstation,
    s: WorkstationState,
    link: NetLink,
    arrived: Vec<Frame>,
    hand: Hand,
    notes: Vec<String>,
    stop: Option<StopRecord>,
    heard: bool,
}

impl Remote {
    /// Joins the slave at `endpoint` as arm `arm`'s master, the frames sealed under `secret`.
    pub fn open(
        robot: &Robot,
        endpoint: &str,
        arm: &str,
        secret: &std::path::Path,
        seed: u64,
        architecture: Option<Architecture>,
    ) -> Result<Self, String> {
        let key = Key::load(secret)?;
        let net = NetOptions { listen: Vec::new(), connect: vec![endpoint.to_string()], config_file: None };
        let mut ws = Workstation {
            link: SimLink { command: Impairment::default(), feedback: Impairment::default() },
            link_key: Some(key),
            ..Workstation::new(robot.clone()).map_err(|e| e.to_string())?
        };
        if let Some(a) = architecture {
            ws.control.force_feedback.architecture = a;
        }
        let link = NetLink::open(&net, arm, Direction::Command).map_err(|e| format!("--slave {endpoint}: {e}"))?;
        let mut s = ws.initial_state(seed);
        // A new session for every start of the console: a restarted master is a new one.
        s.master.session = rand::random();
        let hand = Hand::new(ws.handle_home);
        Ok(Self {
            ws,
            s,
            link,
            arrived: Vec::with_capacity(MAX_FRAMES_PER_CYCLE),
            hand,
            notes: vec![format!("the master side of the slave at {endpoint} (arm {arm})")],
            stop: None,
            heard: false,
        })
    }

    /// The joints of a tool pose by the slave's inverse kinematics (NaN where it has none); the
    /// gripper is not in the pose.
    fn joints(&self, g: &Se3) -> [f64; 7] {
        let q = self.ws.robot.slave.ik(g, None).map_or([f64::NAN; 6], |ik| ik.joints.to_array());
        std::array::from_fn(|k| if k < 6 { q[k] } else { f64::NAN })
    }
}

impl super::Session for Remote {
    fn dt(&self) -> f64 {
        self.ws.dt
    }

    fn cycle(&self) -> u64 {
        self.s.cycle
    }

    fn apply(&mut self, r: Request, arrived: (Instant, u64)) {
        if self.hand.apply(&r, self.s.cycle) {
            return;
        }
        let c = match r {
            Request::Enable => StateCommand::Enable,
            Request::Disable => StateCommand::Disable,
            Request::Home => StateCommand::Home,
            Request::Pause => StateCommand::Pause,
            Request::Resume => StateCommand::Resume,
            Request::Stop => {
                self.hand.release();
                self.stop = Some(stop_record(self.s.cycle, arrived));
                StateCommand::EmergencyStop
            }
            Request::Restart => {
                self.notes.push("restart: the slave's stop is latched in its process; restart `fulcrum slave`".into());
                return;
            }
            Request::Scale { .. } => {
                self.notes.push("the motion scale is the slave's (its robot file): set it there".into());
                return;
            }
            Request::Seek { .. } | Request::Play { .. } => {
                self.notes.push("seek and play are for a log played back (`fulcrum console --replay LOG`)".into());
                return;
            }
            _ => return,
        };
        self.ws.request(&mut self.s, c);
    }

    /// The page went away: the master lets go of the clutch and asks the slave to pause.
    fn operator_lost(&mut self) {
        self.hand.release();
        self.ws.request(&mut self.s, StateCommand::Pause);
        self.notes.push("the operator's page disconnected: the slave is asked to pause".into());
    }

    fn step(&mut self) {
        let input = self.hand.input(&self.ws.handle_home, self.s.cycle, self.ws.dt);
        let link = &self.link;
        take_arrived(&mut self.arrived, &mut || link.try_receive().map(|a| a.frame));
        master_tick(&self.ws, &mut self.s, &input, wall_clock(), &self.arrived, &mut |f: &Frame| {
            link.send(f);
        });
        if !self.heard && self.s.master.feedback.is_some() {
            self.heard = true;
            self.notes.push("the slave answers".into());
        }
    }

    fn frame(&mut self, stats: Stats, clients: usize) -> StateFrame {
        let fb = self.s.master.feedback;
        let slave = &self.ws.robot.slave;
        let (measured_cp, setpoint_cp) =
            fb.map_or((self.ws.home_pose, self.ws.home_pose), |f| (f.measured_cp, f.setpoint_cp));
        let v3 = |x: &Vector3<f64>| [x.x, x.y, x.z];
        let f = &self.s.master.servo_cf;
        StateFrame {
            kind: "state",
            t: self.ws.time(&self.s),
            cycle: self.s.cycle,
            session: 1,
            state: fb.map_or("DISABLED", |f| f.state.crtk()),
            homed: fb.is_some_and(|f| f.is_homed),
            busy: fb.is_some_and(|f| f.is_busy),
            engaged: fb.is_some_and(|f| f.teleop_engaged),
            powered: fb.is_some_and(|f| matches!(f.state, OperatingState::Enabled | OperatingState::Paused)),
            clutch: self.hand.clutch,
            engage: self.hand.engage,
            grip: self.hand.grip,
            scale: self.ws.teleop.position_scale,
            setpoint: self.joints(&setpoint_cp),
            measured: self.joints(&measured_cp),
            tip: v3(&slave.tip(&measured_cp)),
            setpoint_tip: v3(&slave.tip(&setpoint_cp)),
            bodies: Bodies::of(slave, &measured_cp),
            tool: pose(&measured_cp),
            handle: pose(&self.s.master.master_cp),
            hand: pose(&self.hand.pose),
            hand_force: [f[0], f[1], f[2]],
            contact_force: fb.map_or([0.0; 3], |f| [f.measured_cf[0], f.measured_cf[1], f.measured_cf[2]]),
            link_rtt_ms: round_trip_ms(&self.s.master),
            prediction: super::live::Prediction::of_master(slave, &self.s.master),
            tactile: self.s.master.tactile_display,
            events: Vec::new(),
            safety: Vec::new(),
            notes: std::mem::take(&mut self.notes),
            stop: self.stop,
            stats,
            clients,
            playing: None,
            others: Vec::new(),
        }
    }

    fn state(&self) -> &'static str {
        self.s.master.feedback.map_or("DISABLED", |f| f.state.crtk())
    }

    fn safety_events(&self) -> usize {
        0
    }
}
