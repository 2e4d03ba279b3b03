//! The two sides as two processes: the cycle each runs when the link between them is a network
//! (`fulcrum master`, `fulcrum slave`), on the wall clock.
//!
//! Each side runs the same code as in process ([`Workstation::master_side`],
//! [`SafeWorkstation::slave_cycle`]); the link's in-process queues are its boundary with the
//! network. Frames that arrived from the network are put on the queue of their direction, stamped
//! with the link's clock at the cycle that takes them; what a side sends goes through its own
//! direction's impairment (`--delay-ms` and the rest, for experiments) and leaves for the network
//! when its arrival time comes. The link's clock is each machine's wall clock; across two
//! machines the master measures the offset between them from the exchanges and corrects for it
//! ([`fulcrum_link::clock`]).

use fulcrum_control::OperatingState;
use fulcrum_link::sim::SimTransport;
use fulcrum_link::{Direction, Frame, StateCommand, Transport};

use crate::safety::{SafeState, SafeWorkstation};
use crate::workstation::{OperatorInput, SlaveStage, TimedEvent, Workstation, WorkstationState};

/// Frames the slave takes from the network in one cycle, at most: a flood costs the servo loop
/// this many openings a cycle, and at worst crowds out the master's command (a safe pause).
pub const MAX_FRAMES_PER_CYCLE: usize = 64;

/// Takes the frames that have arrived from the network, at most [`MAX_FRAMES_PER_CYCLE`], into
/// `into` (cleared first): a cycle takes its frames before it reads its clock, so that every
/// frame it acts on arrived before the cycle's time. The measure of the clocks' offset rests on
/// that order ([`fulcrum_link::clock`]): a frame stamped with a time before its own arrival would
/// make a bound false.
pub fn take_arrived(into: &mut Vec<Frame>, incoming: &mut dyn FnMut() -> Option<Frame>) {
    into.clear();
    while into.len() < MAX_FRAMES_PER_CYCLE {
        let Some(f) = incoming() else { break };
        into.push(f);
    }
}

/// One servo cycle of the slave process: the frames that arrived before `now` (taken by
/// [`take_arrived`]), the slave side's cycle with its safety system, and the feedback to send.
/// `now` is the wall clock (s).
pub fn slave_tick(
    sw: &SafeWorkstation,
    s: &mut SafeState,
    now: f64,
    arrived: &[Frame],
    send: &mut dyn FnMut(&Frame),
    events: &mut Vec<TimedEvent>,
) {
    slave_tick_with(&sw.ws, sw, s, now, arrived, send, events);
}

/// [`slave_tick`] with the slave stage `stage` in the cycle: an arm's safety system with the guard
/// between the arms of a setup ([`crate::bimanual::ArmGuard`]).
pub fn slave_tick_with<G: SlaveStage>(
    ws: &Workstation,
    stage: &G,
    s: &mut G::State,
    now: f64,
    arrived: &[Frame],
    send: &mut dyn FnMut(&Frame),
    events: &mut Vec<TimedEvent>,
) {
    let w = G::workstation(s);
    w.link_epoch = now - ws.time(w);
    let t = ws.link_time(w);
    for f in arrived {
        w.link.inject(Direction::Command, t, f);
    }
    ws.slave_cycle_with(stage, s, events);
    let w = G::workstation(s);
    let mut out = SimTransport { link: &ws.link, state: &mut w.link };
    while let Some(f) = out.receive(Direction::Feedback, t) {
        send(&f);
    }
    w.cycle += 1;
}

/// The slave's CRTK reports for other tools and for the other arms of a setup, by their names
/// under `fulcrum/<arm>/`.
pub const REPORTS: [&str; 4] = ["measured_js", "setpoint_cp", "operating_state", "setpoint_js"];

/// How often the slave reports its `operating_state` when it does not change (s): its heartbeat
/// for a tool that watches it.
pub const STATE_REPORT_PERIOD: f64 = 0.1;

/// What the slave process needs between cycles to make its reports.
#[derive(Clone, Debug, Default)]
pub struct Reporter {
    previous: Option<[f64; 7]>,
    state: Option<((OperatingState, bool, bool, bool), f64)>,
}

impl Reporter {
    /// The cycle's reports, after the slave's cycle: `measured_js`, `setpoint_cp` and `setpoint_js`
    /// every cycle, `operating_state` when it changed or [`STATE_REPORT_PERIOD`] after the last;
    /// each sealed as the feedback and numbered in the slave's sequence. Each with its index in
    /// [`REPORTS`].
    /// `now` is the wall clock the cycle ran at (s), the reports' send time as the feedback's.
    pub fn reports(
        &mut self,
        ws: &Workstation,
        s: &mut WorkstationState,
        now: f64,
        out: &mut dyn FnMut(usize, &Frame),
    ) {
        use fulcrum_link::{MeasuredJs, OperatingStateReport, SetpointCp, SetpointJs};
        let t = now;
        let sl = &mut s.slave;
        let position = sl.measured;
        let velocity = match self.previous {
            Some(p) => std::array::from_fn(|k| {
                let v = (position[k] - p[k]) / ws.dt;
                if v.is_finite() { v } else { f64::NAN }
            }),
            None => [0.0; 7],
        };
        self.previous = Some(position);
        let mut frames: [Option<Frame>; 4] = [None; 4];
        sl.seq += 1;
        frames[0] = Frame::new(&MeasuredJs { seq: sl.seq, time: t, position, velocity }.encode());
        sl.seq += 1;
        frames[1] = Frame::new(&SetpointCp { seq: sl.seq, time: t, setpoint_cp: sl.setpoint_cp }.encode());
        let m = &sl.machine;
        let now = (m.state, m.is_homed, m.is_busy, m.teleop_engaged);
        if self.state.is_none_or(|(was, at)| was != now || t - at >= STATE_REPORT_PERIOD - 1e-9) {
            self.state = Some((now, t));
            sl.seq += 1;
            let (state, is_homed, is_busy, teleop_engaged) = now;
            frames[2] = Frame::new(
                &OperatingStateReport { seq: sl.seq, time: t, state, is_homed, is_busy, teleop_engaged }.encode(),
            );
        }
        sl.seq += 1;
        frames[3] = Frame::new(&SetpointJs { seq: sl.seq, time: t, position: sl.setpoint }.encode());
        for (k, f) in frames.into_iter().enumerate() {
            if let Some(f) = f {
                out(k, &ws.seal(f));
            }
        }
    }
}

/// One servo cycle of the master process: the feedback that arrived before `now` (taken by
/// [`take_arrived`]), the master side's cycle, the command to send, and the master device's
/// steps. `now` is the wall clock (s).
pub fn master_tick(
    ws: &Workstation,
    s: &mut WorkstationState,
    input: &OperatorInput,
    now: f64,
    arrived: &[Frame],
    send: &mut dyn FnMut(&Frame),
) {
    s.link_epoch = now - ws.time(s);
    let t = ws.link_time(s);
    for f in arrived {
        s.link.inject(Direction::Feedback, t, f);
    }
    ws.master_side(s, input);
    let mut out = SimTransport { link: &ws.link, state: &mut s.link };
    while let Some(f) = out.receive(Direction::Command, t) {
        send(&f);
    }
    ws.step_master_device(s, input);
    s.cycle += 1;
}

/// The operator at a console that a scenario drives: what a surgeon does when the slave pauses
/// under them. When the slave reports PAUSED (the link was silent, or its monitor paused it), the
/// operator presses resume once; when the slave is ready but not engaged while the scenario holds
/// the clutch (after a pause, or a refused engagement), the operator releases the clutch for a
/// cycle and presses it again, as after a clutch: the slave re-anchors and nothing jumps.
#[derive(Clone, Debug, Default)]
pub struct ScriptedOperator {
    resumed: bool,
    waiting_since: Option<f64>,
}

/// How long the operator waits for an engagement to show in the feedback before pressing the
/// clutch again (s): more than a round trip of any link the robot file allows.
pub const REPRESS_AFTER_S: f64 = 0.25;

impl ScriptedOperator {
    /// Adjusts the scenario's input for what the console shows; `t` is the master side's time (s).
    pub fn operate(&mut self, ws: &Workstation, s: &mut WorkstationState, input: &mut OperatorInput, t: f64) {
        let Some(fb) = s.master.feedback else { return };
        if fb.state == OperatingState::Paused {
            if !self.resumed {
                ws.request(s, StateCommand::Resume);
                self.resumed = true;
            }
        } else {
            self.resumed = false;
        }
        let ready = fb.state == OperatingState::Enabled && fb.is_homed && !fb.is_busy;
        if input.engage && ready && !fb.teleop_engaged {
            let since = *self.waiting_since.get_or_insert(t);
            if t - since > REPRESS_AFTER_S {
                input.engage = false;
                self.waiting_since = None;
            }
        } else {
            self.waiting_since = None;
        }
    }
}

/// The `p`-quantile of samples (nearest rank), 0 when there are none.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let k = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[k - 1]
}
