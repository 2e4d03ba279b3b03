//! The needle experiment (Sec. VI-A: "the needle entering and leaving tissue"): a needle held in
//! the jaws driven through the tissue's capsule under every force-feedback architecture, at
//! several round trips. The capsule deflects until it punctures, and the force on the needle drops
//! to the shaft's friction and the cutting force (Okamura, Simone and O'Leary 2004, the robot
//! file's `plant.environment.needle`). The experiment finds that drop in the tissue's force (the
//! true puncture) and in the force on the hand over the force scale (the puncture as the hand
//! feels it), and says whether a hand could tell it, how late it came, and how far the tool
//! plunged when the capsule gave way. `docs/teleoperation.md` gives the measures and the results.

use fulcrum_control::force_feedback::Architecture;
use fulcrum_kinematics::Robot;
use fulcrum_plant::tissue::TissueDescription;
use serde::Serialize;

use crate::record::{RecordError, Recorder};
use crate::run::{RunOptions, motion_start, simulate};
use crate::scenario::{Contact, Scenario};
use crate::{Workstation, WorkstationState};

/// The round trips of the experiment (ms).
pub const ROUND_TRIPS_MS: [f64; 4] = [0.0, 70.0, 150.0, 300.0];

/// The scenario every run drives the needle with.
pub const SCENARIO: &str = "needle";

/// The phases of [`SCENARIO`] between whose starts the puncture is sought: the insertion, up to
/// the hold (where the needle stops and the cutting force ends, a drop of its own).
pub const INSERT_PHASES: (&str, &str) = ("insert", "hold");

/// How long after its start a drop is measured over (s): the force's least value within it is
/// what the force dropped to.
pub const DROP_WINDOW: f64 = 0.2;

/// How long after the puncture's feedback reaches the master (the true puncture plus the one-way
/// delay, half the round trip) the hand's fall may begin (s).
pub const FELT_WITHIN: f64 = 0.1;

/// The least fall of the force, as a fraction of the force before it, for the hand to tell the
/// puncture: the force JND of the palpation experiment ([`crate::palpation::FORCE_JND`], 10 %).
pub const FORCE_JND: f64 = crate::palpation::FORCE_JND;

/// The least fall at the hand, in newtons at the hand, that counts as felt, whatever its fraction:
/// the JNDs were measured on forces of newtons (2.5-10 N, Pang, Tan and Durlach 1991), and a
/// fraction of a force of millinewtons is no cue. A decision (docs/teleoperation.md).
pub const LEAST_FELT_DROP: f64 = 0.05;

/// How long before and after the puncture the plunge is measured over (s).
pub const PLUNGE_WINDOW: f64 = 0.2;

/// How near the master's `force_max` the force on the hand must come to count as saturated.
pub const SATURATED: f64 = 0.05;

/// Spacing of the trace a row carries for its plot (s).
pub const TRACE_STEP: f64 = 0.01;

/// A fall of a force.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Drop {
    /// When the fall began, from the motion's start (s).
    pub at_s: f64,
    /// The force there (N at the tool).
    pub peak_n: f64,
    /// The least force within [`DROP_WINDOW`] after it (N).
    pub after_n: f64,
    /// The fall (N).
    pub drop_n: f64,
    /// The fall over the force before it.
    pub fraction: f64,
}

/// One sample of a row's trace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TracePoint {
    /// From the motion's start (s).
    pub t_s: f64,
    /// The tissue's force on the needle (N).
    pub tissue_n: f64,
    /// The force on the hand over the force scale (N at the tool).
    pub hand_n: f64,
    /// The needle's point under the surface (mm; negative: above it), where it could be solved.
    pub depth_mm: Option<f64>,
}

/// One run of the experiment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NeedleRow {
    /// The architecture's name.
    pub architecture: &'static str,
    /// Round-trip delay (ms), split evenly between the two directions.
    pub delay_ms: f64,
    /// The puncture: the fall of the tissue's force from its largest over the insertion
    /// ([`drop_from_peak`]), where it is at least [`FORCE_JND`] of that force (`None`: the needle
    /// did not go through).
    pub puncture: Option<Drop>,
    /// How deep the needle's point was at the puncture (mm).
    pub puncture_depth_mm: Option<f64>,
    /// The largest fall of the force on the hand over the force scale that began between just
    /// before the puncture and [`FELT_WITHIN`] after its feedback reached the master.
    pub hand: Option<Drop>,
    /// The hand's fall over the tissue's (both in N at the tool): how much of the puncture's fall
    /// reaches the hand.
    pub transmitted: Option<f64>,
    /// The hand could tell the puncture: its force fell by [`FORCE_JND`] (`felt_after_ms`), and
    /// its fall is at least [`LEAST_FELT_DROP`] at the hand.
    pub felt: bool,
    /// How long after the true puncture the hand's force had fallen by [`FORCE_JND`] of what it
    /// was at the puncture (ms; `None`: it never did, within the hand's span).
    pub felt_after_ms: Option<f64>,
    /// How much farther the needle's point went in the [`PLUNGE_WINDOW`] after the puncture than
    /// in the one before it (mm): the jump forward when the capsule gives way.
    pub plunge_mm: Option<f64>,
    /// The largest force on the hand (N, at the hand).
    pub max_hand_force_n: f64,
    /// Whether the force on the hand came within [`SATURATED`] of the master's limit
    /// (`control.force_feedback.force_max`; the motors' torque limits then scale the rendered
    /// torques down, a little below it): the hand felt less than the force scale asked.
    pub hand_saturated: bool,
    /// The tissue's force over the half second after the fall, as its standard deviation (N): the
    /// needle's stick and slip (its cutting force acts only while it advances).
    pub chatter_n: Option<f64>,
    /// The largest force of the tissue on the needle (N).
    pub max_tissue_force_n: f64,
    /// Safety events that paused or stopped the slave.
    pub safety_stops: usize,
    /// The forces and the depth over the insertion, every [`TRACE_STEP`].
    pub trace: Vec<TracePoint>,
}

/// Every cycle of the insertion.
struct InsertRecorder {
    window: (f64, f64),
    force_scale: f64,
    block: TissueDescription,
    /// `(t, tissue, hand over the force scale, depth, hand at the hand)` of each engaged cycle.
    samples: Vec<(f64, f64, f64, Option<f64>, f64)>,
}

impl Recorder for InsertRecorder {
    fn record(
        &mut self,
        ws: &Workstation,
        s: &WorkstationState,
        _: &[crate::workstation::TimedEvent],
    ) -> Result<(), RecordError> {
        let t = s.cycle as f64 * ws.dt - motion_start(ws);
        // The plunge's window reaches back before the first drop that counts.
        if t < self.window.0 - PLUNGE_WINDOW || t >= self.window.1 || !s.slave.machine.teleop_engaged {
            return Ok(());
        }
        let norm = |v: &[f64]| nalgebra::Vector3::new(v[0], v[1], v[2]).norm();
        let hand = norm(&s.master.servo_cf[..3]);
        let depth = crate::palpation::true_tip(ws, s).map(|p| self.block.depth(&p));
        self.samples.push((t, norm(&s.slave.measured_cf[..3]), hand / self.force_scale, depth, hand));
        Ok(())
    }
}

/// The largest fall of `series` (`(t, force)` in time order) that begins at a `t` in `[from,
/// to)`: the force there less its least value within [`DROP_WINDOW`] after (the window may run
/// past `to`). `None` when no sample begins in the span or the force never falls.
pub fn largest_drop(series: &[(f64, f64)], from: f64, to: f64) -> Option<Drop> {
    let mut best: Option<Drop> = None;
    for (i, &(t, f)) in series.iter().enumerate() {
        if t < from || t >= to {
            continue;
        }
        let after = series[i + 1..].iter().take_while(|p| p.0 <= t + DROP_WINDOW).map(|p| p.1).fold(f, f64::min);
        let drop = f - after;
        if drop > 0.0 && best.is_none_or(|b| drop > b.drop_n) {
            best = Some(Drop { at_s: t, peak_n: f, after_n: after, drop_n: drop, fraction: drop / f });
        }
    }
    best
}

/// The fall of `series` (`(t, force)` in time order) from its largest force at a `t` in `[from,
/// to)`: the capsule's puncture, whose force no later force of the shaft's friction and cutting
/// reaches. The fall is measured over [`DROP_WINDOW`], within the span (a force still rising at
/// the span's end has not fallen). `None` when no sample lies in the span or the force never
/// falls.
pub fn drop_from_peak(series: &[(f64, f64)], from: f64, to: f64) -> Option<Drop> {
    let (i, &(t, f)) = series
        .iter()
        .enumerate()
        .filter(|(_, p)| p.0 >= from && p.0 < to)
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1).then(b.0.cmp(&a.0)))?;
    let after =
        series[i + 1..].iter().take_while(|p| p.0 <= t + DROP_WINDOW && p.0 < to).map(|p| p.1).fold(f, f64::min);
    (f > after).then(|| Drop { at_s: t, peak_n: f, after_n: after, drop_n: f - after, fraction: (f - after) / f })
}

/// One insertion of `scenario` (which must hold a needle into its tissue) under `architecture`
/// at a round trip of `delay_ms`.
pub fn insert(
    robot: &Robot,
    scenario: &Scenario,
    architecture: Architecture,
    delay_ms: f64,
) -> Result<NeedleRow, String> {
    let session = crate::delay_sweep::round_trip_session(architecture, delay_ms)?;
    if !architecture.renders() {
        return Err(format!(
            "the needle experiment needs force feedback: architecture `{}` renders nothing to feel",
            architecture.name()
        ));
    }
    let placed = scenario.tissue().filter(|t| t.contact == Contact::Needle).ok_or_else(|| {
        format!("scenario `{}` drives no needle: its `[tissue]` needs `contact = \"needle\"`", scenario.name)
    })?;
    let start = |name| {
        scenario
            .phase_start(name)
            .map_err(|e| format!("{e}: the puncture is sought from `{}` to `{}`", INSERT_PHASES.0, INSERT_PHASES.1))
    };
    let window = (start(INSERT_PHASES.0)?, start(INSERT_PHASES.1)?);
    let ws = Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
    let block = crate::campaign::scenario_tissue(&ws, &placed);
    let ff = ws.control.force_feedback;
    let mut rec = InsertRecorder { window, force_scale: ff.force_scale, block, samples: vec![] };
    let out = simulate(robot, scenario, &RunOptions::default(), &session, &mut rec, |_, _| {})?;
    let depth_at = |t: f64| -> Result<Option<f64>, String> {
        let Some(s) = rec.samples.iter().find(|s| s.0 >= t) else { return Ok(None) };
        s.3.map(Some).ok_or_else(|| {
            format!("scenario `{}`: the needle's true point at {:.3} s could not be solved", scenario.name, s.0)
        })
    };
    let tissue: Vec<(f64, f64)> = rec.samples.iter().map(|s| (s.0, s.1)).collect();
    let hand: Vec<(f64, f64)> = rec.samples.iter().map(|s| (s.0, s.2)).collect();
    let puncture = drop_from_peak(&tissue, window.0, window.1).filter(|d| d.fraction >= FORCE_JND);
    let span = |p: &Drop| (p.at_s - 0.02, p.at_s + 0.5 * delay_ms * 1e-3 + FELT_WITHIN);
    let felt_drop = puncture.and_then(|p| largest_drop(&hand, span(&p).0, span(&p).1));
    // When the hand's force had fallen by a JND of its value at the puncture.
    let felt_after = puncture.and_then(|p| {
        let at = hand.iter().find(|s| s.0 >= p.at_s)?.1;
        let end = span(&p).1 + DROP_WINDOW;
        hand.iter().find(|s| s.0 >= p.at_s && s.0 <= end && s.1 <= (1.0 - FORCE_JND) * at).map(|s| (s.0 - p.at_s) * 1e3)
    });
    let plunge = match puncture {
        Some(p) => match (depth_at(p.at_s - PLUNGE_WINDOW)?, depth_at(p.at_s)?, depth_at(p.at_s + PLUNGE_WINDOW)?) {
            (Some(a), Some(b), Some(c)) => Some(((c - b) - (b - a)) * 1e3),
            _ => None,
        },
        None => None,
    };
    let max_hand = rec.samples.iter().map(|s| s.4).fold(0.0, f64::max);
    let mut trace = vec![];
    let mut next = f64::NEG_INFINITY;
    for s in &rec.samples {
        if s.0 >= next {
            trace.push(TracePoint { t_s: s.0, tissue_n: s.1, hand_n: s.2, depth_mm: s.3.map(|d| d * 1e3) });
            next = s.0 + TRACE_STEP - 1e-9;
        }
    }
    Ok(NeedleRow {
        architecture: architecture.name(),
        delay_ms,
        puncture_depth_mm: puncture.map(|p| depth_at(p.at_s)).transpose()?.flatten().map(|d| d * 1e3),
        felt: felt_after.is_some() && felt_drop.is_some_and(|d| d.drop_n * ff.force_scale >= LEAST_FELT_DROP),
        transmitted: puncture.zip(felt_drop).map(|(p, h)| h.drop_n / p.drop_n),
        felt_after_ms: felt_after,
        puncture,
        hand: felt_drop,
        plunge_mm: plunge,
        max_hand_force_n: max_hand,
        hand_saturated: max_hand >= ff.force_max * (1.0 - SATURATED),
        chatter_n: puncture.and_then(|p| {
            let after: Vec<f64> = tissue
                .iter()
                .filter(|s| s.0 > p.at_s + DROP_WINDOW && s.0 <= p.at_s + DROP_WINDOW + 0.5)
                .map(|s| s.1)
                .collect();
            let n = after.len() as f64;
            let mean = after.iter().sum::<f64>() / n;
            (after.len() > 10).then(|| (after.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / n).sqrt())
        }),
        max_tissue_force_n: tissue.iter().map(|s| s.1).fold(0.0, f64::max),
        safety_stops: out.summary.safety_stops(),
        trace,
    })
}

/// Runs the experiment: every architecture of `architectures` at every round trip of
/// `round_trips_ms` on `sc` (the built-in [`SCENARIO`] or one like it), in parallel on rayon's
/// current pool; `progress(done, total)` after each run. The rows are in the order architecture,
/// delay.
pub fn needle(
    robot: &Robot,
    sc: &Scenario,
    architectures: &[Architecture],
    round_trips_ms: &[f64],
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Vec<NeedleRow>, String> {
    crate::each_architecture_and_round_trip(architectures, round_trips_ms, progress, |a, d| insert(robot, sc, a, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_largest_drop_is_the_puncture_and_not_the_noise() {
        // A force rising to 2.3 N at 1 s and falling to 1.1 N, with a 0.05 N ripple (its peaks
        // under 2.35 N).
        let series: Vec<(f64, f64)> = (0..2000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                let ripple = 0.05 * (t * 40.0).sin();
                (t, if t <= 1.0 { 2.3 * t } else { 1.1 + 0.1 * (t - 1.0) } + ripple)
            })
            .collect();
        let d = largest_drop(&series, 0.0, 2.0).unwrap();
        assert!((d.at_s - 1.0).abs() <= 2e-3, "{d:?}");
        assert!((d.drop_n - 1.2).abs() < 0.1 && (d.fraction - 0.52).abs() < 0.05, "{d:?}");
        // Outside the span nothing is found; a force that only rises has no drop.
        assert!(largest_drop(&series, 1.5, 2.0).is_some_and(|d| d.drop_n < 0.11));
        let rising: Vec<(f64, f64)> = (0..100).map(|i| (i as f64 * 1e-3, i as f64)).collect();
        assert!(largest_drop(&rising, 0.0, 1.0).is_none());
        // From the peak: the puncture, not a later fall of the shaft's stick and slip, even a
        // larger one; a force still rising at the span's end has not fallen.
        let mut chatter = series.clone();
        chatter.extend((0..400).map(|i| (2.0 + i as f64 * 1e-3, if i % 100 < 50 { 2.2 } else { 0.2 })));
        let d = drop_from_peak(&chatter, 0.0, 2.4).unwrap();
        assert!((d.at_s - 1.0).abs() <= 2e-3 && largest_drop(&chatter, 0.0, 2.4).unwrap().at_s >= 1.999, "{d:?}");
        assert!(drop_from_peak(&series, 0.0, 0.9).is_none());
    }
}
