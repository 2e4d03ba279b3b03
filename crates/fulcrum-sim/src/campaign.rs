//! The fault campaign: faults injected at random times into the built-in scenarios, and fault-free
//! runs (scenarios and recorded surgeon trials) to count false alarms.
//!
//! For each fault: detected or not (a safety event at or after the injection that the fault
//! explains: a check it can trip, on the part it strikes, [`FaultKind::explains`]), the detection
//! latency, the time to a safe state (power cut, or paused and holding, or the setpoint clamped),
//! the largest excursion of the true tip past the safety boundary after the fault, and the largest
//! contact force on the tissue placed under the scenario's deepest reach.

use std::collections::BTreeMap;

use fulcrum_plant::tissue::TissueDescription;
use fulcrum_safety::monitor::{Response, SafetyEvent};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::Serialize;

use crate::run::{motion_start, operator_input, power_up};
use crate::safety::{FAULTS, Fault, FaultKind, SafeState, SafeWorkstation};
use crate::scenario::Scenario;

/// What one faulted run found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FaultResult {
    /// The fault.
    pub fault: Fault,
    /// The scenario.
    pub scenario: String,
    /// Whether a safety event caused by it answered it.
    pub detected: bool,
    /// The first answering event caused by the fault.
    pub first_event: Option<SafetyEvent>,
    /// Events after the injection that the fault does not explain (collateral trips).
    pub unexplained_events: usize,
    /// From injection to detection (ms).
    pub detection_ms: Option<f64>,
    /// From injection to a safe state (ms).
    pub time_to_safe_ms: Option<f64>,
    /// The response that made it safe.
    pub response: Option<Response>,
    /// Largest excursion of the tip past the boundary after the fault (mm).
    pub excursion_mm: f64,
    /// Largest contact force after the fault (N).
    pub contact_force_n: f64,
    /// For a heartbeat loss or hang: from the watchdog's timeout to the power cut (ms).
    pub cut_after_timeout_ms: Option<f64>,
    /// For an attack on the link: the largest distance between the tool's tip and its place in
    /// the same run without the attack, at any time after the attack began (mm): how far the
    /// attacker moved the slave, or held it from where the surgeon moved it.
    pub deviation_mm: Option<f64>,
}

/// A fault-free run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FaultFreeRun {
    /// Scenario or recording.
    pub scenario: String,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Events that paused or stopped the slave: false alarms.
    pub alarms: Vec<SafetyEvent>,
    /// Setpoint clamps (interventions, not alarms).
    pub clamps: usize,
    /// Largest contact force (N).
    pub contact_force_n: f64,
}

/// One fault class.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClassSummary {
    /// Injected.
    pub injected: usize,
    /// Detected.
    pub detected: usize,
    /// Worst detection latency (ms).
    pub worst_detection_ms: f64,
    /// Worst time to safe (ms).
    pub worst_time_to_safe_ms: f64,
    /// Worst excursion (mm).
    pub worst_excursion_mm: f64,
    /// For an attack class: the farthest the attacker moved the slave (mm).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub worst_deviation_mm: Option<f64>,
    /// The checks that answered.
    pub checks: Vec<String>,
}

/// The campaign's summary (`fulcrum safety campaign --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignSummary {
    /// Faults injected.
    pub injected: usize,
    /// Detected.
    pub detected: usize,
    /// Missed.
    pub missed: usize,
    /// Alarms in fault-free runs.
    pub false_alarms: usize,
    /// Worst detection latency (ms).
    pub worst_detection_ms: f64,
    /// Worst time to safe (ms).
    pub worst_time_to_safe_ms: f64,
    /// Worst excursion past a boundary (mm).
    pub worst_excursion_mm: f64,
    /// Worst contact force on the tissue block (N).
    pub worst_contact_force_n: f64,
    /// The tissue's force bound (N).
    pub contact_force_bound_n: f64,
    /// Worst force on a needle driven into tissue (N; 0 when no scenario drives one).
    pub worst_needle_force_n: f64,
    /// The force limiter's bound on a needle (N).
    pub needle_force_bound_n: f64,
    /// Worst time from a heartbeat timeout to the power cut (ms).
    pub worst_cut_after_timeout_ms: f64,
    /// The farthest any attack on the link moved the slave (mm; 0 when no attack was injected).
    pub worst_attack_deviation_mm: f64,
    /// By class.
    pub by_class: BTreeMap<FaultKind, ClassSummary>,
    /// Every faulted run.
    pub results: Vec<FaultResult>,
    /// The fault-free runs.
    pub fault_free: Vec<FaultFreeRun>,
}

/// A trace of one run, for plots: time, contact force, excursion, powered.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SafetyTrace {
    /// Time (s).
    pub time: Vec<f64>,
    /// True tip's depth past the boundary (mm).
    pub excursion_mm: Vec<f64>,
    /// Setpoint minus actual of the faulted joint, or of l0.
    pub error: Vec<f64>,
    /// Whether powered.
    pub powered: Vec<bool>,
    /// The true tip (F, m).
    pub tip: Vec<[f64; 3]>,
}

impl SafetyTrace {
    /// The largest distance between this run's tip and `other`'s at the same cycles from `from`
    /// (s) on (m). A cycle one run does not have counts as infinitely far: two runs of different
    /// lengths are not the same run.
    pub fn farthest_from(&self, other: &SafetyTrace, from: f64) -> f64 {
        if self.time.len() != other.time.len() {
            return f64::INFINITY;
        }
        (0..self.time.len())
            .filter(|&i| self.time[i] >= from)
            .map(|i| (0..3).map(|k| (self.tip[i][k] - other.tip[i][k]).powi(2)).sum::<f64>().sqrt())
            // NaN (a tip that could not be computed) is as far as can be.
            .fold(0.0, |m, d| if d.is_nan() { f64::INFINITY } else { m.max(d) })
    }
}

/// A tissue plane `margin` beyond the deepest tip of a fault-free run of `sc`.
pub fn tissue_below(sw: &SafeWorkstation, sc: &Scenario, margin: f64) -> TissueDescription {
    let mut bare = sw.clone();
    bare.tissue = None;
    let deepest = run_one(&bare, sc, None, None, 1, None).deepest;
    tissue_at_depth(&sw.ws, deepest + margin)
}

/// The robot file's tissue (`plant.environment.tissue`) moved so that its surface is the plane
/// `z = depth` of F, facing the fulcrum; the inclusion moves with the surface.
pub fn tissue_at_depth(ws: &crate::Workstation, depth: f64) -> TissueDescription {
    let mut t = ws.plant.description.environment.tissue;
    let below = t.inclusion_centre[2] - t.surface_point[2];
    t.surface_point = [0.0, 0.0, depth];
    t.surface_normal = [0.0, 0.0, -1.0];
    t.inclusion_centre[2] = depth + below;
    t
}

/// The workstation a campaign runs a scenario on: with the scenario's own tissue where it places
/// one, the block or a needle in it, and the force limiter's bound for that contact
/// ([`SafeWorkstation::place`]: palpation presses on its block, the needle scenario drives its
/// needle); else with the robot file's block 3 mm beyond the scenario's deepest reach
/// ([`tissue_below`], a fault-free run).
pub fn placed_for(base: &SafeWorkstation, sc: &Scenario) -> SafeWorkstation {
    let mut sw = base.clone();
    match sc.tissue() {
        Some(t) => sw.place(Some(t)),
        None => sw.tissue = Some(tissue_below(base, sc, 3e-3)),
    }
    sw
}

/// A scenario's tissue ([`crate::scenario::ScenarioTissue`]): the robot file's block with its
/// surface `surface_depth_mm` beyond the tool's tip at the slave's home pose, facing the fulcrum,
/// and its inclusion `inclusion_offset_mm` across from that tip, `inclusion_depth_mm` under the
/// surface (the robot file's depth when not given).
pub fn scenario_tissue(ws: &crate::Workstation, t: &crate::scenario::ScenarioTissue) -> TissueDescription {
    let tip = ws.robot.slave.tip(&ws.home_pose);
    let mut d = tissue_at_depth(ws, tip.z + t.surface_depth_mm * 1e-3);
    d.inclusion_centre[0] = tip.x + t.inclusion_offset_mm[0] * 1e-3;
    d.inclusion_centre[1] = tip.y + t.inclusion_offset_mm[1] * 1e-3;
    if let Some(depth) = t.inclusion_depth_mm {
        d.inclusion_centre[2] = d.surface_point[2] + depth * 1e-3;
    }
    d
}

/// What [`run_one`] ends with.
#[derive(Clone, Debug)]
pub struct FaultRun {
    /// The final state.
    pub state: SafeState,
    /// The deepest tip along F z (m).
    pub deepest: f64,
    /// The largest excursion past the boundary after the fault (m).
    pub excursion: f64,
    /// The largest contact force after the fault (N).
    pub contact_force: f64,
}

/// Runs a scenario with a fault, to `until` (s) or its end; with `trace`, records every cycle
/// into it for a plot.
pub fn run_one(
    sw: &SafeWorkstation,
    sc: &Scenario,
    fault: Option<Fault>,
    until: Option<f64>,
    seed: u64,
    mut trace: Option<&mut SafetyTrace>,
) -> FaultRun {
    let ws = &sw.ws;
    let end = motion_start(ws) + sc.duration();
    let end = until.map_or(end, |u| u.min(end));
    let total = (end / ws.dt).round() as u64;
    let mut s = sw.initial_state(seed, fault);
    let mut events = Vec::new();
    power_up(ws, &mut s.ws);
    let (mut deepest, mut excursion, mut force) = (f64::MIN, 0.0f64, 0.0f64);
    let after = |t: f64| fault.is_none_or(|f| t >= f.at);
    for _ in 0..total {
        let t = ws.time(&s.ws);
        sw.cycle(&mut s, &operator_input(ws, sc, t), &mut events);
        deepest = deepest.max(s.tip.z);
        let ex = sw.excursion(&s);
        if after(t) {
            excursion = excursion.max(ex);
            force = force.max(s.contact_force);
        }
        if let Some(tr) = trace.as_deref_mut() {
            tr.time.push(t);
            tr.excursion_mm.push(ex * 1e3);
            tr.error.push(s.ws.slave.setpoint[0] - s.ws.slave.actual[0]);
            tr.powered.push(s.powered);
            tr.tip.push(s.tip.into());
        }
        events.clear();
    }
    FaultRun { state: s, deepest, excursion, contact_force: force }
}

/// Judges one faulted run. An attack on the link runs beside the same run without it, on a
/// link sealed under a pairing secret (as between the two processes), and is answered when the
/// slave refuses its frames; how far it moved the slave is measured against the run without it.
pub fn judge(sw: &SafeWorkstation, sc: &Scenario, fault: Fault, seed: u64) -> FaultResult {
    let until = Some(fault.at + 1.5);
    let keyed;
    let sw = if fault.kind.is_attack() && sw.ws.link_key.is_none() {
        let mut k = sw.clone();
        k.ws.link_key = Some(crate::safety::simulated_pairing(seed));
        keyed = k;
        &keyed
    } else {
        sw
    };
    let (run, deviation) = if fault.kind.is_attack() {
        let (mut clean, mut attacked) = (SafetyTrace::default(), SafetyTrace::default());
        run_one(sw, sc, None, until, seed, Some(&mut clean));
        let run = run_one(sw, sc, Some(fault), until, seed, Some(&mut attacked));
        (run, Some(attacked.farthest_from(&clean, fault.at) * 1e3))
    } else {
        (run_one(sw, sc, Some(fault), until, seed, None), None)
    };
    let FaultRun { state: s, excursion, contact_force: force, .. } = run;
    // A command fault is answered by a clamp; an attack by its frames refused (the monitor need
    // not act); any other needs the slave paused or stopped (a clamp of the surgeon's own fast
    // motion is no answer to a sensor's failure).
    let needed = match fault.kind {
        FaultKind::CommandSpike | FaultKind::OutOfRangeSetpoint => Response::Clamp,
        k if k.is_attack() => Response::None,
        _ => Response::Pause,
    };
    let after: Vec<&SafetyEvent> = s.events.iter().filter(|e| e.time_s >= fault.at).collect();
    let first = after.iter().find(|e| e.response >= needed && fault.kind.explains(e)).map(|e| (*e).clone());
    let unexplained_events = after.iter().filter(|e| !fault.kind.explains(e)).count();
    let detection_ms = first.as_ref().map(|e| (e.time_s - fault.at) * 1e3);
    // The first safe state after the fault: power cut, paused and holding, or (for a command
    // fault) the setpoint clamped.
    let (safe_at, response) = [
        (s.power_cut_at.filter(|c| *c >= fault.at), Response::Stop),
        (s.paused_at.filter(|p| *p >= fault.at), Response::Pause),
        (first.as_ref().map(|e| e.time_s), first.as_ref().map_or(Response::None, |e| e.response)),
    ]
    .into_iter()
    .filter_map(|(t, r)| t.map(|t| (t, r)))
    .min_by(|a, b| a.0.total_cmp(&b.0))
    .map_or((None, None), |(t, r)| (Some(t), Some(r)));
    let cut_after_timeout_ms = match (fault.kind, s.watchdog.tripped_at, s.watchdog.last_beat) {
        (FaultKind::HeartbeatLoss | FaultKind::ControllerHang, Some(cut), Some(beat)) => {
            Some((cut - (beat + sw.watchdog.timeout)) * 1e3)
        }
        _ => None,
    };
    FaultResult {
        fault,
        scenario: sc.name.clone(),
        detected: first.is_some(),
        first_event: first,
        unexplained_events,
        detection_ms,
        time_to_safe_ms: safe_at.map(|t| (t - fault.at) * 1e3),
        response,
        excursion_mm: excursion * 1e3,
        contact_force_n: force,
        cut_after_timeout_ms,
        deviation_mm: deviation,
    }
}

/// A fault-free run of a scenario: its alarms.
pub fn fault_free(sw: &SafeWorkstation, sc: &Scenario, seed: u64) -> FaultFreeRun {
    let FaultRun { state: s, contact_force: force, .. } = run_one(sw, sc, None, None, seed, None);
    FaultFreeRun {
        scenario: sc.name.clone(),
        duration_s: sw.ws.time(&s.ws),
        alarms: s.events.iter().filter(|e| e.response >= Response::Pause).cloned().collect(),
        clamps: s.events.iter().filter(|e| e.response == Response::Clamp).count(),
        contact_force_n: force,
    }
}

/// The campaign: `faults` faults (at least one of each of `classes`, [`FAULTS`] by default), at
/// random times drawn from `seed`, into the built-in scenarios, each with its own tissue or tissue
/// under its deepest reach; and fault-free runs of the scenarios and of `recordings`. `progress(done,
/// total)` after each run.
///
/// Every trial (its scenario, fault and seed) is drawn first, in order, from `seed`; the trials
/// then run in parallel on rayon's current thread pool (every core, unless the caller installs a
/// smaller pool) and their results are put back in the order drawn. Each trial depends only on
/// what was drawn for it, so the summary is the same on any number of threads, one included.
/// `progress` is called from the worker threads, in the order the runs finish.
#[allow(clippy::too_many_arguments)]
pub fn campaign(
    base: &SafeWorkstation,
    scenarios: &[Scenario],
    recordings: &[Scenario],
    classes: &[FaultKind],
    faults: usize,
    seed: u64,
    progress: impl Fn(usize, usize) + Sync,
) -> CampaignSummary {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let classes = if classes.is_empty() { &FAULTS[..] } else { classes };
    let n = faults.max(classes.len());
    let total = n + 2 * scenarios.len() + recordings.len();
    let done = AtomicUsize::new(0);
    let tick = || progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
    // Each scenario's tissue (counted as a run: it may take one).
    let setups: Vec<(SafeWorkstation, &Scenario)> = scenarios
        .par_iter()
        .map(|sc| {
            let sw = placed_for(base, sc);
            tick();
            (sw, sc)
        })
        .collect();
    let mut rng = Pcg64::seed_from_u64(seed);
    let trials: Vec<(usize, Fault, u64)> = (0..n)
        .map(|i| {
            let kind = classes[i % classes.len()];
            let k = rng.random_range(0..setups.len());
            let (sw, sc) = &setups[k];
            let t0 = motion_start(&sw.ws);
            let at = t0 + 1.0 + rng.random::<f64>() * (sc.duration() - 3.0).max(0.5);
            // Whole servo cycles.
            let at = (at / sw.ws.dt).round() * sw.ws.dt;
            (k, Fault { kind, at }, seed.wrapping_add(i as u64))
        })
        .collect();
    // The fault-free runs and the faulted ones as one set of jobs, the fault-free first: they are
    // the longest (whole scenarios), and started first they do not finish alone at the end.
    enum Done {
        Free(FaultFreeRun),
        Faulted(FaultResult),
    }
    let free_runs: Vec<(&SafeWorkstation, &Scenario)> =
        setups.iter().map(|(sw, sc)| (sw, *sc)).chain(recordings.iter().map(|sc| (base, sc))).collect();
    let jobs = free_runs.len() + trials.len();
    let done: Vec<Done> = (0..jobs)
        .into_par_iter()
        .map(|j| {
            let r = match free_runs.get(j) {
                Some(&(sw, sc)) => Done::Free(fault_free(sw, sc, seed)),
                None => {
                    let (k, fault, s) = trials[j - free_runs.len()];
                    let (sw, sc) = &setups[k];
                    Done::Faulted(judge(sw, sc, fault, s))
                }
            };
            tick();
            r
        })
        .collect();
    let (mut free, mut results) = (Vec::new(), Vec::with_capacity(n));
    for d in done {
        match d {
            Done::Free(f) => free.push(f),
            Done::Faulted(r) => results.push(r),
        }
    }
    let mut by_class: BTreeMap<FaultKind, ClassSummary> = BTreeMap::new();
    for r in &results {
        let c = by_class.entry(r.fault.kind).or_default();
        c.injected += 1;
        if r.detected {
            c.detected += 1;
        }
        c.worst_detection_ms = c.worst_detection_ms.max(r.detection_ms.unwrap_or(0.0));
        c.worst_time_to_safe_ms = c.worst_time_to_safe_ms.max(r.time_to_safe_ms.unwrap_or(0.0));
        c.worst_excursion_mm = c.worst_excursion_mm.max(r.excursion_mm);
        if let Some(d) = r.deviation_mm {
            c.worst_deviation_mm = Some(c.worst_deviation_mm.unwrap_or(0.0).max(d));
        }
        if let Some(e) = &r.first_event {
            let name =
                serde_json::to_value(e.check).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
            if !c.checks.contains(&name) {
                c.checks.push(name);
            }
        }
    }
    let worst = |f: &dyn Fn(&FaultResult) -> f64| results.iter().map(f).fold(0.0, f64::max);
    let detected = results.iter().filter(|r| r.detected).count();
    // The contact forces by contact: a needle's against its own bound.
    let needles: Vec<&str> =
        setups.iter().filter(|(sw, _)| sw.needle.is_some()).map(|(_, sc)| sc.name.as_str()).collect();
    let largest = |needle: bool| {
        let faulted = results.iter().filter(|r| needles.contains(&r.scenario.as_str()) == needle);
        let free_ = free.iter().filter(|f| needles.contains(&f.scenario.as_str()) == needle);
        faulted.map(|r| r.contact_force_n).chain(free_.map(|f| f.contact_force_n)).fold(0.0, f64::max)
    };
    CampaignSummary {
        injected: results.len(),
        detected,
        missed: results.len() - detected,
        false_alarms: free.iter().map(|f| f.alarms.len()).sum(),
        worst_detection_ms: worst(&|r| r.detection_ms.unwrap_or(0.0)),
        worst_time_to_safe_ms: worst(&|r| r.time_to_safe_ms.unwrap_or(0.0)),
        worst_excursion_mm: worst(&|r| r.excursion_mm),
        worst_contact_force_n: largest(false),
        contact_force_bound_n: base.ws.control.force_limit.tissue_bound,
        worst_needle_force_n: largest(true),
        needle_force_bound_n: base.ws.control.force_limit.needle_bound,
        worst_cut_after_timeout_ms: worst(&|r| r.cut_after_timeout_ms.unwrap_or(0.0)),
        worst_attack_deviation_mm: worst(&|r| r.deviation_mm.unwrap_or(0.0)),
        by_class,
        results,
        fault_free: free,
    }
}

/// The tip pressed into tissue: time, force, and the force the tissue would give at the commanded
/// depth.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PressResult {
    /// Time (s).
    pub time: Vec<f64>,
    /// Contact force (N).
    pub force: Vec<f64>,
    /// The tissue's static force at the commanded depth (N).
    pub commanded_force: Vec<f64>,
    /// Largest contact force (N).
    pub peak_force: f64,
    /// Largest commanded force (N).
    pub peak_commanded_force: f64,
    /// The safety monitor's events.
    pub events: Vec<SafetyEvent>,
}

/// Presses the tool's tip 12 mm into a tissue of contact law `model` whose surface lies 3 mm
/// ahead of the home tip along the gripper's axis (so the force passes through the wrist and does
/// not bend the tendon-driven yaw), holds, and withdraws; with the force limiter on or off.
pub fn press(base: &SafeWorkstation, model: fulcrum_plant::tissue::ContactModel, limited: bool) -> PressResult {
    use fulcrum_kinematics::se3::Se3;
    use nalgebra::Vector3;
    let mut sw = base.clone();
    let ws = &sw.ws;
    let home_tip = ws.robot.slave.tip(&ws.home_pose);
    let axis = ws.home_pose.r * Vector3::z();
    let mut tissue = ws.plant.description.environment.tissue;
    tissue.contact = fulcrum_plant::tissue::Contact::from_law(model);
    tissue.surface_point = (home_tip + axis * 3e-3).into();
    tissue.surface_normal = (-axis).into();
    tissue.inclusion_radius = 1e-6; // no inclusion under this press
    tissue.inclusion_centre = [1.0, 1.0, 1.0];
    sw.tissue = Some(tissue);
    if !limited {
        sw.limiter = None;
    }
    let ws = &sw.ws;
    let mut s = sw.initial_state(3, None);
    let mut events = Vec::new();
    let rest = crate::experiments::resting_hand(ws);
    power_up(ws, &mut s.ws);
    // Homing, bounded: a monitor that stopped the slave would leave it unhomed.
    for _ in 0..((ws.control.homing_duration / ws.dt) as usize + 10) {
        if s.ws.slave.machine.is_homed {
            break;
        }
        sw.cycle(&mut s, &rest, &mut events);
    }
    let mut out = PressResult::default();
    let (t_down, t_hold, t_up, total) = (2.0, 1.0, 1.5, 5.0);
    let n = (total / ws.dt).round() as usize;
    let mut prev = ws.home;
    for i in 0..n {
        let t = i as f64 * ws.dt;
        let dz = if t < 0.5 {
            0.0
        } else if t < 0.5 + t_down {
            15e-3 * (t - 0.5) / t_down
        } else if t < 0.5 + t_down + t_hold {
            15e-3
        } else {
            15e-3 * (1.0 - ((t - 0.5 - t_down - t_hold) / t_up).min(1.0))
        };
        let g = Se3::new(ws.home_pose.r, ws.home_pose.p + axis * dz);
        if let Ok(ik) = ws.robot.slave.ik(&g, Some(&prev)) {
            prev = ik.joints;
            let mut sp = s.ws.slave.setpoint;
            sp[..6].copy_from_slice(&ik.joints.to_array());
            let _ = ws.servo_jp(&mut s.ws, &sp);
        }
        sw.cycle(&mut s, &rest, &mut events);
        let depth_cmd = tissue.depth(&(home_tip + axis * dz));
        let fc = model.force(depth_cmd, 0.0);
        out.time.push(t);
        out.force.push(s.contact_force);
        out.commanded_force.push(fc);
        out.peak_force = out.peak_force.max(s.contact_force);
        out.peak_commanded_force = out.peak_commanded_force.max(fc);
    }
    out.events = s.events;
    out
}
