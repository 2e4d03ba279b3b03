//! The bimanual workstation: the arms of a [`Setup`] in one deterministic loop, each with its own
//! master, link and safety system, and a guard between the arms on the distances of their bodies
//! (`docs/bimanual.md`).
//!
//! Each servo cycle, the guard takes every arm's bodies at its measured pose (the snapshot), then
//! runs each arm's cycle in the setup's order. In its slave's cycle, after the force limiter and
//! before the arm's safety monitor (which judges what the guard passed on), the guard judges the
//! setpoint against the other arms' snapshot:
//!
//! - measured, its bodies within `safety.pause_distance` of another arm's: the arm pauses and
//!   holds where it is (the other arm, judging against this one, pauses too);
//! - its way to its new setpoint (from its measured joints, straight in joint space: joints that
//!   trail their setpoints sweep the bodies along it) within `safety.warning_distance` of another
//!   arm's bodies, measured or on their way to the setpoint they hold, and closer somewhere than
//!   the arm is now: the new setpoint is not passed on, the arm holds the last one (a clamp; the
//!   gripper still follows the hand), or, where the way to that one closes in too, only as far
//!   along it as keeps the distance. A setpoint whose way keeps or opens the distance passes.
//!
//! Both raise a safety event that names the two parts (`arm1 jaws / arm2 shaft`). Where the
//! arms stay apart the guard changes nothing: each arm runs exactly as it would alone.

use std::collections::BTreeMap;
use std::sync::{Mutex, RwLock};

use fulcrum_control::{Command, OperatingState};
use fulcrum_kinematics::SlaveJoints;
use fulcrum_plant::PlantInput;
use fulcrum_safety::{Check, Response, SafetyEvent};
use serde::Serialize;

use crate::metrics::min_nan;
use crate::record::{ArmsRecorder, RecordError};
use crate::run::{RunOptions, SessionOptions, Summary, operator_input, power_up, summarise, total_cycles};
use crate::safety::{SafeState, SafeWorkstation};
use crate::scenario::Scenario;
use crate::setup::{ArmBodies, Clearance, Setup, SetupSafety};
use crate::workstation::OperatorInput;
use crate::workstation::{SlaveStage, TimedEvent, WorkstationState};

/// Beyond the warning distance plus this (m) plus the two arms' sweeps ([`sweep`]) the guard does
/// not compute the ways' bodies: no point of either arm can come within the warning distance
/// there. It covers what a setpoint moves in one servo cycle (the monitor's spike check holds it
/// to a fraction of a millimetre) with room to spare.
pub const GUARD_MARGIN: f64 = 0.005;

/// A bound on how far a body's point moves per metre of the gross stage's three leg lengths (the
/// sum of their changes): a test samples the workspace for it.
pub const LEG_LEVER: f64 = 3.0;

/// A bound on how far any point of an arm's bodies moves along its way in joint space from `from`
/// to `to` (m): [`LEG_LEVER`] times the legs' changes, and the wrist-to-gripper length times the
/// three rotations' (the shaft turns about its own axis; the jaws, at most that long, swing).
pub fn sweep(robot: &fulcrum_kinematics::Robot, from: &[f64; 7], to: &[f64; 7]) -> f64 {
    let d = |k: usize| (to[k] - from[k]).abs();
    let s = LEG_LEVER * (d(0) + d(1) + d(2)) + robot.slave.wrist_to_gripper * (d(3) + d(4) + d(5));
    // A joint that is not finite sweeps anywhere.
    if s.is_nan() { f64::INFINITY } else { s }
}

/// The longest step between two points along the way from the measured joints to a setpoint at
/// which the guard takes the clearance, as the [`sweep`] bounds it (m): between two points no body
/// comes closer than half of it less.
pub const WAY_STEP: f64 = 0.003;

/// The most points along a way's leg.
pub const WAY_POINTS_MAX: usize = 8;

/// The number of points along the way from `from` to `to`, at most [`WAY_STEP`] apart.
fn way_points(robot: &fulcrum_kinematics::Robot, from: &[f64; 7], to: &[f64; 7]) -> usize {
    let n = (sweep(robot, from, to) / WAY_STEP).ceil();
    if n >= WAY_POINTS_MAX as f64 { WAY_POINTS_MAX } else { (n as usize).max(1) }
}

/// The arms of a setup, each a workstation with its safety system, its master's motion mapped
/// through the setup's endoscope.
#[derive(Clone, Debug)]
pub struct Bimanual {
    /// The setup.
    pub setup: Setup,
    /// The arms, in the setup's order.
    pub arms: Vec<SafeWorkstation>,
}

/// One arm's state: its workstation and safety system, and the guard's.
#[derive(Clone, Debug)]
pub struct ArmState {
    /// The workstation and its safety system.
    pub safe: SafeState,
    /// The guard between the arms.
    pub guard: GuardState,
}

/// An arm's state as the snapshot reads it: the state, or a run's locked slot that holds it.
trait ArmStateRef {
    fn arm_state(&self) -> &ArmState;
}

impl ArmStateRef for ArmState {
    fn arm_state(&self) -> &ArmState {
        self
    }
}

impl ArmStateRef for std::sync::MutexGuard<'_, ArmRun> {
    fn arm_state(&self) -> &ArmState {
        &self.state
    }
}

/// The guard's state for one arm.
#[derive(Clone, Debug, Default)]
pub struct GuardState {
    /// Whether a clamp is holding the setpoint.
    pub clamping: bool,
    /// Whether the arm is in a spell of another arm not known ([`ArmGuard`]) that has raised its
    /// event: a spell raises one, however often the operator resumes into it.
    pub silent: bool,
    /// Servo cycles whose setpoint the guard held.
    pub clamped_cycles: u64,
    /// The setpoint the servos held at the end of the previous cycle.
    pub last: Option<[f64; 7]>,
    /// The last two setpoints whose ways were computed, the latest first, and their gross-stage
    /// angles (`theta_f`) by the forward kinematics: a setpoint judged in the snapshot, asked and
    /// then held by the guard, is solved once (`way_bodies`).
    pub way_ends: std::cell::Cell<[Option<WayEnd>; 2]>,
    /// The arm's bodies the guard last placed and what they were placed from (the measured pose,
    /// the port, the stage's radius): the next cycle's snapshot takes the same pose, and does not
    /// place them again where nothing else has changed.
    pub measured: Option<(BodiesAt, ArmBodies)>,
}

/// What an arm's bodies are placed from: the tool's pose (F), the port, the stage's radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodiesAt(pub fulcrum_kinematics::Se3, pub fulcrum_kinematics::Se3, pub f64);

/// A setpoint's arm joints and the gross stage's angles its forward kinematics gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WayEnd {
    /// `l0 l1 l2 theta0 theta1 theta2`.
    pub joints: [f64; 6],
    /// `theta_f`.
    pub theta_f: [f64; 4],
}

/// A clearance to another arm.
#[derive(Clone, Copy, Debug)]
struct Near {
    c: Clearance,
    /// The other arm's index.
    other: usize,
}

impl Near {
    /// The lesser of the two, NaN (a distance that failed) winning: never taken for clear.
    fn least(a: Option<Near>, b: Near) -> Option<Near> {
        match a {
            Some(a) if !(b.c.parts_distance < a.c.parts_distance || b.c.parts_distance.is_nan()) => Some(a),
            _ => Some(b),
        }
    }
}

/// The guard as the arm's slave stage: the arm's own safety system, with the guard between the
/// force limiter and the monitor.
struct Guarded<'a> {
    sw: &'a SafeWorkstation,
    /// The arm's index.
    me: usize,
    /// Every arm's bodies at the start of the cycle (this arm's own is not used).
    snapshot: &'a [Snapshot],
    setup: &'a Setup,
    /// Another arm whose bodies are not known (an arm in its own process that has not heard from
    /// it, [`ArmGuard`]): its index and how long it has been silent (s).
    silent: Option<(usize, f64)>,
}

impl Guarded<'_> {
    /// The least clearance of `bodies` to the other arms' snapshot: their measured bodies and,
    /// with `going`, also their way to their setpoints.
    ///
    /// On the ways only the instruments move far (the rotations turn them; the legs change little
    /// in a cycle): there, with `full` false, the instruments alone are compared, and the gross
    /// stages where the arms are and at the setpoint.
    ///
    /// The answer is exact where it is less than `floor`; where it is not, it is `floor` or more
    /// (all the guard asks of it then), and another arm's way may not have been computed: every
    /// body on a way lies within its [`sweep`] of the measured bodies, so where `bodies`'
    /// instruments clear the other arm's measured instruments by that sweep, [`GUARD_MARGIN`] and
    /// `floor`, none of its way's bodies can come closer than `floor`.
    fn clearance(&self, bodies: &ArmBodies, going: bool, full: bool, floor: f64) -> Option<Near> {
        let mut least: Option<Near> = None;
        for (k, other) in self.snapshot.iter().enumerate() {
            if k == self.me {
                continue;
            }
            // Exact below what the test of the way that follows compares it with.
            let exact_below = if going { floor + other.sweep + GUARD_MARGIN } else { floor };
            let c = if full {
                bodies.clearance_below(&other.measured, exact_below)
            } else {
                bodies.instruments_clearance_below(&other.measured, exact_below)
            };
            least = Near::least(least, Near { c, other: k });
            // A NaN distance or sweep computes the way.
            if !going || c.instruments - other.sweep - GUARD_MARGIN >= floor {
                continue;
            }
            for b in &other.going {
                least = Near::least(least, Near { c: bodies.instruments_clearance_below(b, floor), other: k });
            }
        }
        least
    }

    /// The two parts of a clearance, named.
    /// With how late the other arm is known, where that grew its bodies ([`ArmGuard`]).
    fn parts(&self, n: &Near) -> String {
        let other = &self.setup.arms[n.other].name;
        let parts = n.c.parts(&self.setup.arms[self.me].name, other);
        match self.snapshot[n.other].late {
            Some((age, grown)) => {
                format!("{parts} ({other} known {:.1} ms late: grown {:.1} mm)", age * 1e3, grown * 1e3)
            }
            None => parts,
        }
    }

    /// The least clearance to the other arms (and their ways) along this arm's way from its
    /// measured joints to the setpoint `to`, exact below `floor` ([`Guarded::clearance`]); `None`
    /// where a point's kinematics fail.
    fn way_clearance(&self, safe: &SafeState, g: &GuardState, to: &[f64; 7], floor: f64) -> Option<Near> {
        let mut least: Option<Near> = None;
        for n in self.way_clearances(safe, g, to, floor)?.0 {
            least = Near::least(least, n);
        }
        least
    }

    /// The clearance at each of the ways' points ([`way_bodies`]), in order, each exact below
    /// `floor`, and how many of them are the straight way's.
    fn way_clearances(
        &self,
        safe: &SafeState,
        g: &GuardState,
        to: &[f64; 7],
        floor: f64,
    ) -> Option<(Vec<Near>, usize)> {
        let arm = &self.setup.arms[self.me];
        let slave = &safe.ws.slave;
        let from = (&slave.measured, &slave.theta_f);
        let (way, straight) = way_bodies(&self.sw.ws, arm, self.setup.safety.stage_radius, from, &g.way_ends, to)?;
        let points = way.iter().enumerate().map(|(i, b)| self.clearance(b, true, i + 1 == straight, floor));
        Some((points.collect::<Option<Vec<_>>>()?, straight))
    }

    /// Pauses the arm and holds it where it is, if it is enabled (once: following the measured
    /// joints every cycle would follow the analog roll sensor's noise); whether it did.
    fn pause(&self, safe: &mut SafeState, t: f64, events: &mut Vec<TimedEvent>) -> bool {
        if safe.ws.slave.machine.state != OperatingState::Enabled {
            return false;
        }
        let held = safe.ws.slave.measured;
        safe.hold_at(&held, 6);
        let _ = self.sw.ws.command(&mut safe.ws, Command::Pause, events);
        safe.paused_at.get_or_insert(t);
        true
    }

    fn guard(&self, safe: &mut SafeState, g: &mut GuardState, t: f64, events: &mut Vec<TimedEvent>) {
        let SetupSafety { warning_distance, pause_distance, .. } = self.setup.safety;
        let arm = &self.setup.arms[self.me];
        let at = BodiesAt(safe.ws.slave.measured_cp, arm.port, self.setup.safety.stage_radius);
        let measured = ArmBodies::at(&arm.robot, &at.0, &at.1, at.2);
        g.measured = Some((at, measured));
        if let Some((k, silence)) = self.silent {
            // Where another arm is, or where it goes, is not known: the arm pauses as before a
            // contact (fail closed), an event where the spell begins.
            let limit = self.sw.ws.link_description.pause_after;
            let what = self.setup.arms[k].name.clone();
            if self.pause(safe, t, events) && !g.silent {
                g.silent = true;
                safe.events.push(SafetyEvent {
                    time_s: t,
                    check: Check::ArmSilent,
                    what,
                    value: silence,
                    limit,
                    response: Response::Pause,
                });
            }
            return;
        }
        g.silent = false;
        let Some(now) = self.clearance(&measured, false, true, f64::INFINITY) else { return };
        if !(now.c.parts_distance >= pause_distance) {
            if self.pause(safe, t, events) {
                safe.events.push(SafetyEvent {
                    time_s: t,
                    check: Check::Proximity,
                    what: self.parts(&now),
                    value: now.c.parts_distance,
                    limit: pause_distance,
                    response: Response::Pause,
                });
            }
            return;
        }
        let asked = safe.ws.slave.setpoint;
        let others =
            self.snapshot.iter().enumerate().filter(|(k, _)| *k != self.me).map(|(_, o)| o.sweep).fold(0.0, f64::max);
        let reach = sweep(&arm.robot, &safe.ws.slave.measured, &asked) + others;
        if now.c.parts_distance >= warning_distance + GUARD_MARGIN + reach {
            g.clamping = false;
            return;
        }
        // Near: judge the way to the setpoint from where the arm is (its joints trail their
        // setpoints, the hydraulic roll by a tenth of a second: on the way the jaws sweep),
        // against the other arms where they are and on their ways to their setpoints.
        let held = g.last.unwrap_or(safe.ws.slave.measured);
        // Exact below the warning distance: above it the setpoint passes, whatever the value.
        let asked_clear = self.way_clearance(safe, g, &asked, warning_distance);
        let hold = match &asked_clear {
            // A setpoint whose kinematics fail is not passed on (the monitor reports it).
            None => true,
            Some(c) if c.c.parts_distance >= warning_distance => false,
            // Inside the warning distance: passed only if nothing on its way comes closer than the
            // arm is now (it keeps or opens the distance).
            Some(c) => !(c.c.parts_distance >= now.c.parts_distance),
        };
        if hold {
            // Hold the last setpoint, or, where its own way closes inside the warning distance
            // too (the trailing joints still carry the arm on toward it), only as far along that
            // way as keeps the distance: the trailing joints are stopped where they are safe.
            let keep = warning_distance.min(now.c.parts_distance);
            let (along, straight) = match self.way_clearances(safe, g, &held, keep) {
                // Where the roll-last way closes in, the arm stops where it is.
                Some((way, straight)) if way[straight..].iter().all(|n| n.c.parts_distance >= keep) => {
                    (way[..straight].iter().take_while(|n| n.c.parts_distance >= keep).count(), straight)
                }
                _ => (0, 1),
            };
            let m = safe.ws.slave.measured;
            let f = along as f64 / straight as f64;
            let stop: [f64; 7] = std::array::from_fn(|k| m[k] + f * (held[k] - m[k]));
            safe.ws.slave.setpoint[..6].copy_from_slice(&stop[..6]);
            g.clamped_cycles += 1;
            if !g.clamping {
                g.clamping = true;
                let (what, value) =
                    asked_clear.map_or((self.parts(&now), f64::NAN), |c| (self.parts(&c), c.c.parts_distance));
                safe.events.push(SafetyEvent {
                    time_s: t,
                    check: Check::SetpointProximity,
                    what,
                    value,
                    limit: warning_distance,
                    response: Response::Clamp,
                });
            }
        } else {
            g.clamping = false;
        }
    }
}

/// An arm's bodies along its way in joint space from its measured joints to the setpoint `to`,
/// at [`way_points`] points past the measured ones: first the straight way (`to` its last
/// point; their number is the second value), then the way on which the hydraulic roll, the joint
/// that trails its setpoint most (the paper's 135 ms, Sec. V), moves last: every other joint to
/// `to` with the roll where it is, then the roll. `None` where the setpoint's forward kinematics
/// fail. One Newton solve, or none where `memo` holds the setpoint's from an earlier call: the
/// gross stage's angles are the measured pose's (`theta_f`) and the setpoint's at the ends,
/// between them interpolated with the legs (the serial part above them is closed form). Only the
/// straight way's last point has the gross stage's bodies; the others have the instrument's alone
/// ([`ArmBodies::instruments_at`]): on the ways the guard compares instruments only
/// ([`Guarded::clearance`]).
fn way_bodies(
    ws: &crate::workstation::Workstation,
    arm: &crate::setup::Arm,
    stage_radius: f64,
    (from, tf_from): (&[f64; 7], &[f64; 4]),
    memo: &std::cell::Cell<[Option<WayEnd>; 2]>,
    to: &[f64; 7],
) -> Option<(Vec<ArmBodies>, usize)> {
    use fulcrum_kinematics::SlaveModel;
    const ROLL: usize = 4;
    let (from, tf_from) = (*from, *tf_from);
    let joints: [f64; 6] = std::array::from_fn(|k| to[k]);
    let known = memo.get();
    let tf_to = match known.iter().flatten().find(|e| e.joints == joints) {
        Some(e) => e.theta_f,
        None => {
            let end = SlaveJoints::from_array(joints);
            let theta_f = ws.robot.slave.fk_retrying(&end, Some(&tf_from), &ws.newton).ok()?.theta_f;
            memo.set([Some(WayEnd { joints, theta_f }), known[0]]);
            theta_f
        }
    };
    let mut mid = *to;
    mid[ROLL] = from[ROLL];
    let mut out = Vec::new();
    // A leg from `a` to `b`, the gross stage's angles from `ta` to `tb`.
    let mut leg = |a: &[f64; 7], b: &[f64; 7], ta: &[f64; 4], tb: &[f64; 4], stage_at_end: bool| {
        let n = way_points(&arm.robot, a, b);
        for i in 1..=n {
            let f = i as f64 / n as f64;
            let q = SlaveJoints::from_array(std::array::from_fn(|k| a[k] + f * (b[k] - a[k])));
            let tf: [f64; 4] = std::array::from_fn(|k| ta[k] + f * (tb[k] - ta[k]));
            let g = SlaveModel::serial_fk(&SlaveModel::theta_s(&tf, &q));
            out.push(if stage_at_end && i == n {
                ArmBodies::at(&arm.robot, &g, &arm.port, stage_radius)
            } else {
                ArmBodies::instruments_at(&arm.robot, &g, &arm.port)
            });
        }
        n
    };
    let straight = leg(&from, to, &tf_from, &tf_to, true);
    leg(&from, &mid, &tf_from, &tf_to, false);
    leg(&mid, to, &tf_to, &tf_to, false);
    Some((out, straight))
}

impl SlaveStage for Guarded<'_> {
    type State = ArmState;

    fn workstation(s: &mut ArmState) -> &mut WorkstationState {
        &mut s.safe.ws
    }

    fn begin(&self, s: &mut ArmState, t: f64) -> bool {
        self.sw.begin(&mut s.safe, t)
    }

    fn judge(&self, s: &mut ArmState, t: f64, ran: bool, events: &mut Vec<TimedEvent>) {
        let ArmState { safe, guard } = s;
        // After the force limiter, before the monitor: the monitor judges what the guard passed.
        self.sw.judge_with(safe, t, ran, events, |safe, events| {
            if safe.ws.slave.machine.state != OperatingState::Fault {
                self.guard(safe, guard, t, events);
            }
        });
        guard.last = Some(safe.ws.slave.setpoint);
    }

    fn shape(&self, s: &mut ArmState, u: PlantInput) -> PlantInput {
        self.sw.shape(&mut s.safe, u)
    }

    fn held(&self, s: &mut ArmState) -> Option<PlantInput> {
        self.sw.held(&mut s.safe)
    }

    fn actuate(&self, s: &mut ArmState, t: f64, u: PlantInput) -> PlantInput {
        self.sw.actuate(&mut s.safe, t, u)
    }

    fn substep(&self, s: &mut ArmState, tp: f64, u: &mut PlantInput, events: &mut Vec<TimedEvent>) {
        self.sw.substep(&mut s.safe, tp, u, events);
    }

    fn end(&self, s: &mut ArmState) {
        self.sw.end(&mut s.safe);
    }
}

/// Why the arms could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BimanualError {
    /// An arm's workstation was refused.
    #[error("{arm}: {source}")]
    Arm {
        /// The arm.
        arm: String,
        /// Why.
        source: Box<crate::safety::SafeWorkstationError>,
    },
    /// The arms' servo periods differ: one loop cannot run them.
    #[error("{arm} servos at {hz} Hz and {first} at {first_hz} Hz: the arms of a setup share one servo rate")]
    Rate {
        /// The arm that differs.
        arm: String,
        /// Its rate.
        hz: f64,
        /// The first arm.
        first: String,
        /// Its rate.
        first_hz: f64,
    },
}

impl Bimanual {
    /// Every arm's workstation with its safety system, its master mapped through the endoscope,
    /// the session's link and force feedback applied.
    pub fn new(setup: Setup, session: &SessionOptions) -> Result<Self, BimanualError> {
        let mut arms = Vec::with_capacity(setup.arms.len());
        for a in &setup.arms {
            let mut sw = SafeWorkstation::new(a.robot.clone(), None)
                .map_err(|source| BimanualError::Arm { arm: a.name.clone(), source: Box::new(source) })?;
            sw.ws.remap(a.r_fm);
            session.apply(&mut sw.ws);
            arms.push(sw);
        }
        let first = &arms[0].ws;
        for (a, sw) in setup.arms.iter().zip(&arms) {
            if (sw.ws.dt - first.dt).abs() > 1e-12 {
                return Err(BimanualError::Rate {
                    arm: a.name.clone(),
                    hz: 1.0 / sw.ws.dt,
                    first: setup.arms[0].name.clone(),
                    first_hz: 1.0 / first.dt,
                });
            }
        }
        Ok(Self { setup, arms })
    }

    /// Places each arm's scenario's tissue, if it has one, relative to that arm's tip at home.
    pub fn place_tissue(&mut self, scenarios: &[Scenario]) {
        for (sw, sc) in self.arms.iter_mut().zip(scenarios) {
            sw.place(sc.tissue());
        }
    }

    /// The noise seed of arm `k` in a run of seed `seed`: `seed + k`, so that the first arm's is
    /// the run's and no two arms share one.
    pub fn arm_seed(seed: u64, k: usize) -> u64 {
        seed.wrapping_add(k as u64)
    }

    /// Every arm's bodies at its measured pose and, near another arm, along its way to the
    /// setpoint it holds (the last the guard passed on).
    pub fn snapshot(&self, states: &[ArmState]) -> Vec<Snapshot> {
        self.snapshot_and_pairs(states, &mut Vec::new())
    }

    /// [`Bimanual::snapshot`], and in `pairs` the clearance between every two arms' measured
    /// bodies (arm `i` to arm `j`, `i < j`, in that order), each pair computed once.
    fn snapshot_and_pairs<S: ArmStateRef>(&self, states: &[S], pairs: &mut Vec<Clearance>) -> Vec<Snapshot> {
        let r = self.setup.safety.stage_radius;
        let measured: Vec<ArmBodies> = self
            .setup
            .arms
            .iter()
            .zip(states)
            .map(|(a, s)| {
                let s = s.arm_state();
                let at = BodiesAt(s.safe.ws.slave.measured_cp, a.port, r);
                match &s.guard.measured {
                    Some((placed, bodies)) if *placed == at => *bodies,
                    _ => ArmBodies::at(&a.robot, &at.0, &at.1, at.2),
                }
            })
            .collect();
        let near = self.setup.safety.warning_distance + GUARD_MARGIN;
        let sweeps: Vec<f64> = self
            .setup
            .arms
            .iter()
            .zip(states)
            .map(|(a, s)| {
                let slave = &s.arm_state().safe.ws.slave;
                sweep(&a.robot, &slave.measured, &slave.setpoint)
            })
            .collect();
        let n = measured.len();
        pairs.clear();
        pairs.extend(
            (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).map(|(i, j)| measured[i].clearance(&measured[j])),
        );
        // Pair (i, j), i < j, in `pairs`.
        let pair = |i: usize, j: usize| &pairs[i * (2 * n - i - 1) / 2 + (j - i - 1)];
        (0..n)
            .map(|k| {
                let is_near = (0..n).any(|j| {
                    j != k && !(pair(k.min(j), k.max(j)).parts_distance >= near + sweeps[k] + sweeps[j] + GUARD_MARGIN)
                });
                let state = states[k].arm_state();
                let slave = &state.safe.ws.slave;
                // A way whose kinematics fail is taken as the setpoint alone: the measured bodies
                // still stand.
                let going = if is_near {
                    let from = (&slave.measured, &slave.theta_f);
                    way_bodies(&self.arms[k].ws, &self.setup.arms[k], r, from, &state.guard.way_ends, &slave.setpoint)
                        .map(|(w, _)| w)
                        .unwrap_or_default()
                } else {
                    Vec::new()
                };
                Snapshot { measured: measured[k], going, sweep: sweeps[k], late: None }
            })
            .collect()
    }

    /// One servo cycle of every arm, in the setup's order, each judged against the others'
    /// bodies at the cycle's start.
    pub fn cycle(
        &self,
        states: &mut [ArmState],
        inputs: &[OperatorInput],
        events: &mut [Vec<TimedEvent>],
    ) -> Vec<Snapshot> {
        let snapshot = self.snapshot(states);
        for (k, (s, e)) in states.iter_mut().zip(events).enumerate() {
            self.arm_cycle(k, &snapshot, s, &inputs[k], e);
        }
        snapshot
    }

    /// Arm `k`'s servo cycle, judged against the others' bodies in `snapshot`.
    fn arm_cycle(
        &self,
        k: usize,
        snapshot: &[Snapshot],
        s: &mut ArmState,
        input: &OperatorInput,
        events: &mut Vec<TimedEvent>,
    ) {
        let sw = &self.arms[k];
        let stage = Guarded { sw, me: k, snapshot, setup: &self.setup, silent: None };
        sw.ws.cycle_with(&stage, s, input, events);
    }
}

/// The guard between the arms for one arm of a setup that runs in its own process (`fulcrum slave
/// --setup FILE --arm NAME`): it knows the other arms by what their slaves report on the link every
/// cycle, `measured_js` (where each is) and `setpoint_js` (where its servos take it), and judges
/// this arm's setpoints against them as the guard in one loop does ([`Bimanual`]).
///
/// Each report is the state an arm's cycle ended with, so that an arm that hears the other's last
/// cycle judges against the snapshot the loop would have taken. A report older than that (its send
/// time more than a servo period before the cycle: the network's delay) grows the other arm's
/// bodies by what its setpoints can have moved since, at the monitor's bound on a setpoint's step
/// (`safety.setpoint_step_max`, through [`sweep`]). An arm whose last reports, both, were sent more
/// than the link's `pause_after` ago is not known: this arm pauses (an `arm_silent` event) and
/// holds where it is until it hears it again (fail closed).
#[derive(Clone, Debug)]
pub struct ArmGuard {
    /// The setup's arms (their kinematics).
    b: Bimanual,
    /// This arm's index.
    me: usize,
    /// What each arm's slave last reported (this arm's own entry is not used).
    heard: Vec<Heard>,
    /// The cycle's snapshot ([`ArmGuard::prepare`]).
    snapshot: Vec<Snapshot>,
    /// The most silent arm not known, and its silence (s).
    silent: Option<(usize, f64)>,
    /// The least distance of this arm's measured bodies to another arm's over the cycles
    /// prepared (m), and the two parts.
    closest: (f64, String),
    /// How far each arm's bodies can move in a servo period at its setpoints' bound (m).
    step_reach: Vec<f64>,
}

/// What an arm's slave last reported to another arm's guard.
#[derive(Clone, Debug, Default)]
struct Heard {
    /// `measured_js`'s position, and its send time (s, the link's clock).
    measured: Option<([f64; 7], f64)>,
    /// `setpoint_js`'s position, and its send time.
    setpoint: Option<([f64; 7], f64)>,
    /// The measured joints the tool's pose was last solved for, the pose and the gross stage's
    /// angles (the next solve's warm start), and that measurement's send time.
    placed: Option<([f64; 7], fulcrum_kinematics::Se3, [f64; 4], f64)>,
    /// The ways' solved setpoints ([`GuardState::way_ends`]).
    way_ends: std::cell::Cell<[Option<WayEnd>; 2]>,
}

impl ArmGuard {
    /// The guard of arm `me` (its index in the setup) among the setup's arms.
    pub fn new(setup: Setup, me: usize) -> Result<Self, BimanualError> {
        let b = Bimanual::new(setup, &SessionOptions::default())?;
        let n = b.arms.len();
        assert!(me < n, "arm {me} of a setup of {n}");
        let step_reach = b
            .arms
            .iter()
            .zip(&b.setup.arms)
            .map(|(sw, a)| sweep(&a.robot, &[0.0; 7], &sw.monitor.d.setpoint_step_max))
            .collect();
        Ok(Self {
            b,
            me,
            heard: vec![Heard::default(); n],
            snapshot: Vec::new(),
            silent: None,
            closest: (f64::INFINITY, String::new()),
            step_reach,
        })
    }

    /// A report of arm `k`'s slave that this slave accepted (authentic, in order, fresh): its
    /// `measured_js` or its `setpoint_js`, known from its send time on; any other message is not
    /// the guard's.
    pub fn hear(&mut self, k: usize, m: &fulcrum_link::Message) {
        use fulcrum_link::Message;
        let Some(h) = self.heard.get_mut(k) else { return };
        match m {
            Message::MeasuredJs(j) => h.measured = Some((j.position, j.time)),
            Message::SetpointJs(j) => h.setpoint = Some((j.position, j.time)),
            _ => {}
        }
    }

    /// The other arms' bodies for this arm's cycle at `now` (s, the link's clock, on which the
    /// reports were sent), `own` this arm's state at the cycle's start: as [`Bimanual::snapshot`]
    /// takes them, from what the other arms last reported, grown by what they can have moved
    /// since.
    pub fn prepare(&mut self, own: &ArmState, now: f64) {
        let setup = &self.b.setup;
        let r = setup.safety.stage_radius;
        let pause_after = self.b.arms[self.me].ws.link_description.pause_after;
        let dt = self.b.arms[self.me].ws.dt;
        let me = &setup.arms[self.me];
        let slave = &own.safe.ws.slave;
        let at = BodiesAt(slave.measured_cp, me.port, r);
        let mine = match &own.guard.measured {
            Some((placed, bodies)) if *placed == at => *bodies,
            _ => ArmBodies::at(&me.robot, &at.0, &at.1, at.2),
        };
        let my_sweep = sweep(&me.robot, &slave.measured, &slave.setpoint);
        let near = setup.safety.warning_distance + GUARD_MARGIN;
        self.silent = None;
        self.snapshot.clear();
        for (k, (arm, h)) in setup.arms.iter().zip(&mut self.heard).enumerate() {
            if k == self.me {
                self.snapshot.push(Snapshot { measured: mine, going: Vec::new(), sweep: my_sweep, late: None });
                continue;
            }
            let ws = &self.b.arms[k].ws;
            // Solved once for each measurement heard: the pose keeps the last one solved where
            // a solve fails, as the arm's own workstation keeps it.
            if let Some((q, tq)) = h.measured
                && h.placed.is_none_or(|(p, ..)| p != q)
            {
                let warm = h.placed.map(|(_, _, tf, _)| tf);
                let end = SlaveJoints::from_array(std::array::from_fn(|i| q[i]));
                if let Ok(fk) = ws.robot.slave.fk_retrying(&end, warm.as_ref(), &ws.newton) {
                    h.placed = Some((q, fk.g_ft, fk.theta_f, tq));
                }
            }
            // Aged by the older of the pose solved and the setpoint: a pose that stopped solving
            // is as old as the last measurement it was solved for (fail closed; a NaN age too).
            let age = match (h.placed, h.setpoint) {
                (Some((.., tp)), Some((_, ts))) => now - tp.min(ts),
                _ => f64::INFINITY,
            };
            let heard = match (h.placed, h.setpoint) {
                (Some((q, g, tf, _)), Some((sp, _))) if age <= pause_after => Some((q, sp, g, tf)),
                _ => None,
            };
            let Some((q, sp, g, tf)) = heard else {
                let silence = if age.is_nan() { f64::INFINITY } else { age };
                if self.silent.is_none_or(|(_, s)| !(s >= silence)) {
                    self.silent = Some((k, silence));
                }
                self.snapshot.push(Snapshot { measured: mine, going: Vec::new(), sweep: f64::INFINITY, late: None });
                continue;
            };
            let mut measured = ArmBodies::at(&arm.robot, &g, &arm.port, r);
            let c = mine.clearance(&measured);
            if c.parts_distance < self.closest.0 || c.parts_distance.is_nan() {
                self.closest = (c.parts_distance, c.parts(&me.name, &arm.name));
            }
            // Older than the loop's snapshot by `age - dt`: every body grows by what the other
            // arm's setpoints can have moved in that time, and so does its sweep. The age is a
            // number here: `heard` passes only an age within `pause_after` (a NaN is silent above).
            let grow = ((age - dt) / dt).max(0.0) * self.step_reach[k];
            let their_sweep = sweep(&arm.robot, &q, &sp) + grow;
            let c = if grow > 0.0 {
                measured.grow(grow);
                mine.clearance(&measured)
            } else {
                c
            };
            let mut going = if !(c.parts_distance >= near + my_sweep + their_sweep + GUARD_MARGIN) {
                way_bodies(ws, arm, r, (&q, &tf), &h.way_ends, &sp).map(|(w, _)| w).unwrap_or_default()
            } else {
                Vec::new()
            };
            if grow > 0.0 {
                going.iter_mut().for_each(|b| b.grow(grow));
            }
            let late = (grow > 0.0).then_some((age - dt, grow));
            self.snapshot.push(Snapshot { measured, going, sweep: their_sweep, late });
        }
    }

    /// The arm's slave stage for the cycle [`ArmGuard::prepare`] prepared: `sw`, the arm's own
    /// safety system, with the guard in it.
    pub fn stage<'a>(&'a self, sw: &'a SafeWorkstation) -> impl SlaveStage<State = ArmState> + 'a {
        Guarded { sw, me: self.me, snapshot: &self.snapshot, setup: &self.b.setup, silent: self.silent }
    }

    /// The arm not known at the last [`ArmGuard::prepare`], and how long it has been silent (s;
    /// infinite before it was first heard).
    pub fn silent(&self) -> Option<(&str, f64)> {
        self.silent.map(|(k, s)| (self.b.setup.arms[k].name.as_str(), s))
    }

    /// The least distance of this arm's measured bodies to another arm's over the cycles prepared
    /// (m; infinite before any other arm was known), and the two parts.
    pub fn closest(&self) -> (f64, &str) {
        (self.closest.0, &self.closest.1)
    }
}

/// An arm's bodies at the start of a cycle, as the other arms' guards judge against them.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// At the measured pose.
    pub measured: ArmBodies,
    /// Along the way to the setpoint it holds, where it is near another arm (empty otherwise).
    pub going: Vec<ArmBodies>,
    /// The [`sweep`] of that way (m).
    pub sweep: f64,
    /// Known later than the loop would know it (an arm in another process, [`ArmGuard`]): by how
    /// long (s), and how much its bodies and sweep were grown for it (m).
    pub late: Option<(f64, f64)>,
}

/// The summary of a run of a setup (`fulcrum sim --setup`, `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BimanualSummary {
    /// The setup's name.
    pub setup: String,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Simulated seconds per wall-clock second of the loop, every arm together.
    pub realtime_factor: f64,
    /// The run's seed (arm `k`'s noise is seeded `seed + k`).
    pub seed: u64,
    /// Servo cycles.
    pub cycles: u64,
    /// Each arm's one-arm summary, by name.
    pub arms: BTreeMap<String, Summary>,
    /// The least distance between two instruments' surfaces (shafts and jaws) over the run,
    /// measured (mm).
    pub min_instrument_distance_mm: f64,
    /// The least distance between two arms' bodies where a gross stage's part is one of them
    /// (mm).
    pub min_stage_distance_mm: f64,
    /// The two parts at the least distance of all.
    pub closest_parts: String,
    /// Servo cycles whose setpoint the guard held, by arm.
    pub proximity_clamped_cycles: BTreeMap<String, u64>,
    /// The guard's events (clamps and pauses), every arm's, in time order.
    pub collision_events: Vec<SafetyEvent>,
}

/// Everything a run of a setup produces.
#[derive(Clone, Debug)]
pub struct BimanualOutput {
    /// The summary.
    pub summary: BimanualSummary,
    /// Each arm's tracking trace.
    pub traces: Vec<crate::metrics::Trace>,
    /// Each arm's final state.
    pub states: Vec<ArmState>,
}

/// A session of a setup as `fulcrum sim --setup` runs it, ready to run: the setup's arms built
/// (`session`'s link and force feedback applied), each playing its master's hand of the
/// scenario `scenario` (a two-handed one, a one-handed one on both hands, or a recording's two
/// hands), each scenario's tissue placed. Every front end (the command line, Python) prepares a
/// setup's run here.
pub fn prepare(
    setup: Setup,
    scenario: &str,
    opts: &RunOptions,
    session: &SessionOptions,
) -> Result<(Bimanual, Vec<Scenario>), String> {
    use crate::setup::HandName;
    let find = |hand| setup.arms.iter().find(|arm| arm.hand == hand).map(|arm| arm.master_base.r);
    let identity = nalgebra::Matrix3::identity();
    let bases = [find(HandName::Left).unwrap_or(identity), find(HandName::Right).unwrap_or(identity)];
    let hands =
        Scenario::hands(scenario, &setup.arms[0].robot.master, bases).map_err(|e| format!("--scenario: {e}"))?;
    let scenarios: Vec<Scenario> =
        setup.arms.iter().map(|arm| hands[(arm.hand == HandName::Right) as usize].clone()).collect();
    for sc in &scenarios {
        crate::run::motion_duration(sc, opts)?;
    }
    let session = SessionOptions { safety: true, fault: None, ..*session };
    let mut b = Bimanual::new(setup, &session).map_err(|e| e.to_string())?;
    b.place_tissue(&scenarios);
    Ok((b, scenarios))
}

/// The metadata of a setup's log: the first arm's run, the setup's name, and each arm's robot,
/// scenario and master under its name.
pub fn metadata(b: &Bimanual, scenarios: &[Scenario], seed: u64) -> BTreeMap<String, String> {
    let mut meta = crate::record::sim_metadata(&b.setup.arms[0].robot, &scenarios[0], seed);
    meta.insert("setup".into(), b.setup.name.clone());
    for (arm, sc) in b.setup.arms.iter().zip(scenarios) {
        meta.insert(format!("{}.robot", arm.name), arm.robot.description.robot.name.clone());
        meta.insert(format!("{}.scenario", arm.name), sc.name.clone());
        meta.insert(format!("{}.master", arm.name), arm.master.clone());
    }
    meta
}

/// [`run`] with the run's MCAP log written to `w`: each arm's topics under its name, the
/// metadata of [`metadata`].
pub fn run_logged<W: std::io::Write + std::io::Seek + Send + 'static>(
    b: &Bimanual,
    scenarios: &[Scenario],
    opts: &RunOptions,
    w: W,
    progress: impl FnMut(u64, u64),
) -> Result<BimanualOutput, RecordError> {
    let names: Vec<&str> = b.setup.arms.iter().map(|a| a.name.as_str()).collect();
    let mut rec = crate::record::McapRecorder::with_arms(w, &metadata(b, scenarios, opts.seed), &names)?;
    for (k, arm) in b.setup.arms.iter().enumerate() {
        rec.place_arm(k, arm.port, arm.master_base);
    }
    // The log's writer thread compresses on a core of its own.
    let threads = crate::lockstep::threads_for(b.arms.len(), 1);
    let out = run_on_threads(b, scenarios, opts, &mut rec, progress, Some(threads))?;
    rec.finish()?;
    Ok(out)
}

/// Runs a setup, arm `k` on `scenarios[k]` (its master's hand), every cycle of every arm
/// recorded; `progress(done, total)` every 1000 cycles. Arms whose motion ends earlier hold
/// its last pose until the longest ends.
///
/// The arms of a cycle run at once, an arm a thread up to the machine's cores (on one thread
/// inside a campaign's or a sweep's pool): [`run_on_threads`] with the count
/// [`crate::lockstep::threads_for`] gives.
pub fn run<R: ArmsRecorder>(
    b: &Bimanual,
    scenarios: &[Scenario],
    opts: &RunOptions,
    recorder: &mut R,
    progress: impl FnMut(u64, u64),
) -> Result<BimanualOutput, RecordError> {
    run_on_threads(b, scenarios, opts, recorder, progress, None)
}

/// [`run`] on `threads` threads (`None`: as many as [`crate::lockstep::threads_for`] gives the
/// arms). Every count gives the same run, bit for bit.
pub fn run_on_threads<R: ArmsRecorder>(
    b: &Bimanual,
    scenarios: &[Scenario],
    opts: &RunOptions,
    recorder: &mut R,
    mut progress: impl FnMut(u64, u64),
    threads: Option<usize>,
) -> Result<BimanualOutput, RecordError> {
    assert_eq!(scenarios.len(), b.arms.len(), "one scenario per arm");
    let n = b.arms.len();
    let mut states: Vec<ArmState> = b
        .arms
        .iter()
        .enumerate()
        .map(|(k, sw)| ArmState {
            safe: sw.initial_state(Bimanual::arm_seed(opts.seed, k), None),
            guard: GuardState::default(),
        })
        .collect();
    for (sw, s) in b.arms.iter().zip(&mut states) {
        power_up(&sw.ws, &mut s.safe.ws);
    }
    let total = b.arms.iter().zip(scenarios).map(|(sw, sc)| total_cycles(&sw.ws, sc, opts)).max().unwrap_or(0);
    let mut marks = vec![(0usize, 0usize); n];
    let (mut min_instruments, mut min_stages) = (f64::INFINITY, f64::INFINITY);
    let mut closest = (f64::INFINITY, String::new());
    // Each cycle's arms run at once, one thread an arm where the machine has the cores
    // (`lockstep`): each reads its own state and the snapshot, so the run is the same on any
    // number of threads. Between the cycles, on this thread: the snapshot and the record.
    let threads = threads.unwrap_or_else(|| crate::lockstep::threads_for(n, 0)).max(1);
    let slots: Vec<Mutex<ArmRun>> = states
        .into_iter()
        .zip(&b.arms)
        .map(|(state, sw)| {
            Mutex::new(ArmRun { state, events: Vec::with_capacity(64), trace: crate::run::new_trace(&sw.ws) })
        })
        .collect();
    let round: RwLock<(Vec<Snapshot>, Vec<Clearance>)> = RwLock::new((Vec::new(), Vec::new()));
    // A lock is poisoned only by a part's panic, which the run passes on.
    const HELD: &str = "an arm's cycle panicked";
    // The slots locked between the cycles, the vector kept from one cycle to the next.
    let mut locked = Vec::with_capacity(n);
    let start = std::time::Instant::now();
    crate::lockstep::run::<RecordError>(
        threads,
        total,
        |r| {
            locked.extend(slots.iter().map(|m| m.lock().expect(HELD)));
            let arms = &locked;
            let mut rd = round.write().expect(HELD);
            let (snapshot, pairs) = &mut *rd;
            if r > 0 {
                // The distances measured at the cycle's start, every pair.
                let mut pairs = pairs.iter();
                for i in 0..n {
                    for j in i + 1..n {
                        let c = pairs.next().expect("a clearance a pair");
                        min_instruments = min_nan(min_instruments, c.instruments);
                        min_stages = min_nan(min_stages, c.stages);
                        if c.parts_distance < closest.0 || c.parts_distance.is_nan() {
                            closest = (c.parts_distance, c.parts(&b.setup.arms[i].name, &b.setup.arms[j].name));
                        }
                    }
                }
                for (k, arm) in arms.iter().enumerate() {
                    let (ws, s, events) = (&b.arms[k].ws, &arm.state.safe, &arm.events);
                    recorder.record_arm(k, ws, &s.ws, &events[marks[k].0..])?;
                    recorder.record_arm_safety(k, &s.events[marks[k].1..])?;
                    marks[k] = (events.len(), s.events.len());
                }
                let cycle = arms[0].state.safe.ws.cycle;
                if cycle.is_multiple_of(1000) {
                    progress(cycle, total);
                }
            }
            if r < total {
                *snapshot = b.snapshot_and_pairs(arms, pairs);
            }
            locked.clear();
            Ok(())
        },
        |w| {
            let rd = round.read().expect(HELD);
            for k in (w..n).step_by(threads) {
                let mut slot = slots[k].lock().expect(HELD);
                let ArmRun { state, events, trace } = &mut *slot;
                let ws = &b.arms[k].ws;
                let t = ws.time(&state.safe.ws);
                b.arm_cycle(k, &rd.0, state, &operator_input(ws, &scenarios[k], t), events);
                crate::run::trace_cycle(ws, &state.safe.ws, t, trace);
            }
        },
    )?;
    let wall = start.elapsed().as_secs_f64();
    drop(locked);
    let mut runs: Vec<ArmRun> = slots.into_iter().map(|m| m.into_inner().expect(HELD)).collect();
    progress(total, total);
    let mut arms = BTreeMap::new();
    let mut clamped = BTreeMap::new();
    let mut collision_events = Vec::new();
    for (k, (sw, run)) in b.arms.iter().zip(&mut runs).enumerate() {
        let name = b.setup.arms[k].name.clone();
        let arm_opts = RunOptions { seed: Bimanual::arm_seed(opts.seed, k), ..*opts };
        let events = std::mem::take(&mut run.events);
        let s = &run.state;
        let mut summary = summarise(&sw.ws, &scenarios[k], &arm_opts, &s.safe.ws, &run.trace, events);
        summary.safety = true;
        summary.safety_events = Some(s.safe.events.clone());
        summary.realtime_factor = summary.duration_s / wall.max(1e-9);
        collision_events.extend(s.safe.events.iter().filter(|e| e.check.is_between_arms()).cloned());
        clamped.insert(name.clone(), s.guard.clamped_cycles);
        arms.insert(name, summary);
    }
    collision_events.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    let cycles = runs[0].state.safe.ws.cycle;
    let duration_s = cycles as f64 * b.arms[0].ws.dt;
    let summary = BimanualSummary {
        setup: b.setup.name.clone(),
        duration_s,
        realtime_factor: duration_s / wall.max(1e-9),
        seed: opts.seed,
        cycles,
        arms,
        min_instrument_distance_mm: min_instruments * 1e3,
        min_stage_distance_mm: min_stages * 1e3,
        closest_parts: closest.1,
        proximity_clamped_cycles: clamped,
        collision_events,
    };
    let (traces, states) = runs.into_iter().map(|r| (r.trace, r.state)).unzip();
    Ok(BimanualOutput { summary, traces, states })
}

/// One arm's part of a run: its state, its events and its tracking trace.
struct ArmRun {
    state: ArmState,
    events: Vec<TimedEvent>,
    trace: crate::metrics::Trace,
}

#[cfg(test)]
mod tests {
    use super::*;
    use fulcrum_kinematics::slave::NewtonOptions;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// A way's end solved once and taken from the memo after gives the bodies a fresh solve
    /// gives (to the Newton solve's tolerance: the two start from different angles), and a memo of
    /// other setpoints is not taken for this one.
    #[test]
    fn a_way_end_taken_from_the_memo_is_the_one_a_solve_gives() {
        let setup = Setup::resolve("bimanual").unwrap();
        let b = Bimanual::new(setup, &Default::default()).unwrap();
        let (sw, arm) = (&b.arms[0], &b.setup.arms[0]);
        let state = sw.initial_state(1, None);
        let slave = (&state.ws.slave.measured, &state.ws.slave.theta_f);
        let mut to = state.ws.slave.setpoint;
        to[0] += 0.004;
        to[4] += 0.3;
        let r = b.setup.safety.stage_radius;
        let ends =
            |w: &[ArmBodies]| -> Vec<Vector3<f64>> { w.iter().flat_map(|b| b.0).flat_map(|c| [c.a, c.b]).collect() };
        let memo = std::cell::Cell::new([None; 2]);
        let (first, n) = way_bodies(&sw.ws, arm, r, slave, &memo, &to).unwrap();
        let kept = memo.get()[0].expect("the solve is kept");
        assert_eq!(kept.joints[..], to[..6]);
        // Another setpoint's solve pushes this one second; both are kept.
        let mut other = to;
        other[1] -= 0.003;
        way_bodies(&sw.ws, arm, r, slave, &memo, &other).unwrap();
        assert_eq!(memo.get()[1], Some(kept));
        let (again, m) = way_bodies(&sw.ws, arm, r, slave, &memo, &to).unwrap();
        assert_eq!(memo.get()[0].unwrap().joints[..], other[..6], "a hit solves nothing and keeps the order");
        assert_eq!(n, m);
        let fresh = way_bodies(&sw.ws, arm, r, slave, &std::cell::Cell::new([None; 2]), &to).unwrap().0;
        for (x, y) in ends(&again).iter().zip(ends(&fresh)) {
            assert!((x - y).norm() < 1e-9 || (x.iter().all(|v| v.is_nan()) && y.iter().all(|v| v.is_nan())), "{x} {y}");
        }
        assert_eq!(ends(&first).len(), ends(&again).len());
        // The memo of two other setpoints is not this one's: a solve, and the bodies differ.
        let mut third = other;
        third[2] += 0.002;
        way_bodies(&sw.ws, arm, r, slave, &memo, &third).unwrap();
        assert!(memo.get().iter().flatten().all(|e| e.joints[..] != to[..6]));
        let (last, _) = way_bodies(&sw.ws, arm, r, slave, &memo, &to).unwrap();
        assert_eq!(memo.get()[0].unwrap().joints[..], to[..6], "solved again");
        for (x, y) in ends(&last).iter().zip(ends(&fresh)) {
            assert!((x - y).norm() < 1e-9 || (x.iter().all(|v| v.is_nan()) && y.iter().all(|v| v.is_nan())), "{x} {y}");
        }
    }

    /// [`sweep`] bounds how far any end of the bodies moves between two configurations (so any
    /// point along the straight way between them, each segment's points lying between its ends),
    /// over the workspace about home.
    #[test]
    fn the_sweep_bounds_every_bodys_motion() {
        let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
        let home = crate::workstation::Workstation::new(robot.clone()).unwrap().home;
        let mut rng = Pcg64::seed_from_u64(7);
        let mut next = || rng.random_range(-0.5..0.5);
        let ends = |b: &ArmBodies| -> Vec<Vector3<f64>> { b.0.iter().flat_map(|c| [c.a, c.b]).collect() };
        let (mut checked, mut worst) = (0, 0.0f64);
        for _ in 0..2000 {
            let mut q = home.to_array();
            for (k, x) in q.iter_mut().enumerate() {
                *x += if k < 3 { 0.04 * next() } else { 0.8 * next() };
            }
            let mut to = q;
            for (k, x) in to.iter_mut().enumerate() {
                *x += if k < 3 { 0.01 * next() } else { 0.5 * next() };
            }
            let fk = |q: &[f64; 6]| robot.slave.fk(&SlaveJoints::from_array(*q), None, &NewtonOptions::default());
            let (Ok(a), Ok(b)) = (fk(&q), fk(&to)) else { continue };
            let id = fulcrum_kinematics::Se3::identity();
            let (ba, bb) = (ArmBodies::at(&robot, &a.g_ft, &id, 0.02), ArmBodies::at(&robot, &b.g_ft, &id, 0.02));
            let moved = ends(&ba).iter().zip(ends(&bb)).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
            let q7 = |q: [f64; 6]| [q[0], q[1], q[2], q[3], q[4], q[5], 0.0];
            let bound = sweep(&robot, &q7(q), &q7(to));
            assert!(moved <= bound, "{q:?} -> {to:?}: moved {moved} m, bound {bound} m");
            worst = worst.max(moved / bound);
            checked += 1;
        }
        assert!(checked > 1000, "{checked}");
        // The bound is not loose beyond use.
        assert!(worst > 0.2, "{worst}");
    }
}
