//! The palpation experiment (Sec. VI-A: "a lump under the surface"): the closed jaws swept over
//! the tissue block with the vessel hidden under it, under every force-feedback architecture,
//! without delay and at a 150 ms round trip. The force the hand feels is mapped against where
//! the tool truly was when the feedback it was rendered from left the slave (what an endoscope's
//! image sent with that feedback would show), the tissue's own force against where the tool truly
//! is, and the inclusion is found where the felt map peaks. `docs/teleoperation.md` gives the
//! measures and the results.

use fulcrum_control::force_feedback::Architecture;
use fulcrum_kinematics::Robot;
use nalgebra::Vector3;
use serde::Serialize;

use crate::record::{RecordError, Recorder};
use crate::run::{RunOptions, motion_start, simulate};
use crate::scenario::Scenario;
use crate::{Workstation, WorkstationState};

/// The round trips of the experiment (ms): none, and the 150 ms of the target.
pub const ROUND_TRIPS_MS: [f64; 2] = [0.0, 150.0];

/// The scenario every run sweeps with.
pub const SCENARIO: &str = "palpation";

/// The phases of [`SCENARIO`] that sweep over the tissue: from the first's start to the second's
/// start (the lift).
pub const SWEEP_PHASES: (&str, &str) = ("sweep", "lift");

/// Width of a bin of the force map (m).
pub const BIN: f64 = 0.5e-3;

/// Bins of the moving average the map's peak is sought on (an odd number: 1.5 mm).
pub const SMOOTHING: usize = 3;

/// How much of each end of a map is left out of the search (m): where the sweep turns, and where
/// it began after the press, the tool dwells and the force has not settled; the vessel lies well
/// inside.
pub const EDGE: f64 = 2e-3;

/// The fewest samples a bin needs to count (cycles: 10 ms of the sweep).
pub const MIN_SAMPLES: usize = 10;

/// The least rise of the force over the map's median for a lump to be felt: 10 %, the upper end
/// of the human just-noticeable difference of force (5-10 %, Pang, Tan and Durlach, "Manual
/// discrimination of force using active finger motion", Perception and Psychophysics 49(6),
/// 1991; about 7 %, Jones, "Matching forces: constant errors and differential thresholds",
/// Perception 18(5), 1989).
pub const FORCE_JND: f64 = 0.10;

/// How far from the inclusion a find may be to count (m): the 5 mm.
pub const FOUND_WITHIN: f64 = 5e-3;

/// One bin of a force map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MapBin {
    /// The bin's centre, along the sweep from the tip's home position (mm).
    pub at_mm: f64,
    /// The mean force the hand felt there, over the force scale (N at the tool), or `None` where
    /// too few samples fell.
    pub hand_n: Option<f64>,
    /// The mean force of the tissue on the tool there (N), or `None`.
    pub tissue_n: Option<f64>,
}

/// Where a map says the lump is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Find {
    /// Where the smoothed map peaks, along the sweep (mm).
    pub at_mm: f64,
    /// That less the inclusion's true position (mm).
    pub error_mm: f64,
    /// The smoothed map's peak (N).
    pub peak_n: f64,
    /// Its median (N): the tissue without the lump.
    pub baseline_n: f64,
    /// The peak's rise over the median, as a fraction of the median.
    pub contrast: f64,
    /// Whether the rise is at least [`FORCE_JND`]: a hand could tell the lump from the tissue.
    pub felt: bool,
}

/// One run of the experiment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PalpationRow {
    /// The architecture's name.
    pub architecture: &'static str,
    /// Round-trip delay (ms), split evenly between the two directions.
    pub delay_ms: f64,
    /// The inclusion's centre along the sweep, from the tip's home position (mm).
    pub inclusion_mm: f64,
    /// The inclusion's centre off the line of the sweep, in the surface's plane (mm).
    pub inclusion_off_line_mm: f64,
    /// How deep under the surface the inclusion's top is (mm).
    pub inclusion_top_mm: f64,
    /// How deep the tip pressed into the tissue over the sweep, on average (mm).
    pub mean_depth_mm: f64,
    /// How far along the sweep the robot's own kinematics of its encoders put the tip beyond
    /// where it truly was, on average (mm): a map against the robot's belief is shifted by it
    /// (the tendon-driven yaw bending under the tissue's force, which no encoder sees).
    pub believed_offset_mm: f64,
    /// The map the hand felt: its force over the force scale against where the tool truly was
    /// when the feedback that force was rendered from left the slave (what an endoscope's image
    /// sent with it would show). `None` when fewer than [`SMOOTHING`] bins are left once the
    /// map's ends ([`EDGE`]) are left out.
    pub hand: Option<Find>,
    /// The map of the tissue's force against where the tool truly was.
    pub tissue: Option<Find>,
    /// The lump felt at the hand, within [`FOUND_WITHIN`] of the inclusion's centre (along the
    /// sweep and off its line).
    pub found: bool,
    /// The maps, bin by bin.
    pub map: Vec<MapBin>,
    /// Safety events that paused or stopped the slave.
    pub safety_stops: usize,
}

/// What one cycle of the sweep gives a map.
#[derive(Clone, Copy, Debug)]
struct Sample {
    /// The cycle.
    cycle: u64,
    /// The slave's cycle whose feedback the hand's force was rendered from.
    felt_from: u64,
    /// The force on the hand over the force scale (N).
    hand_n: f64,
    /// The tissue's force on the tool (N).
    tissue_n: f64,
    /// The tool's tip by the robot's own kinematics of its encoders (F, m).
    believed: Vector3<f64>,
}

/// Takes the sweep's cycles from a run, and the true tip of every cycle from the motion's start
/// (so that the cycle of any feedback felt in the sweep is among them) to the sweep's end.
struct SweepRecorder {
    window: (f64, f64),
    force_scale: f64,
    samples: Vec<Sample>,
    /// The first cycle of `truth`.
    first: Option<u64>,
    /// The true tip (F, m) of every cycle from `first` on; `None` where it cannot be solved.
    truth: Vec<Option<Vector3<f64>>>,
}

impl Recorder for SweepRecorder {
    fn record(
        &mut self,
        ws: &Workstation,
        s: &WorkstationState,
        _: &[crate::workstation::TimedEvent],
    ) -> Result<(), RecordError> {
        let t = s.cycle as f64 * ws.dt;
        let t0 = motion_start(ws);
        if t < t0 || t >= t0 + self.window.1 {
            return Ok(());
        }
        self.first.get_or_insert(s.cycle);
        self.truth.push(true_tip(ws, s));
        if t < t0 + self.window.0 || !s.slave.machine.teleop_engaged {
            return Ok(());
        }
        let Some(fb) = &s.master.feedback else { return Ok(()) };
        let norm = |v: &[f64]| Vector3::new(v[0], v[1], v[2]).norm();
        self.samples.push(Sample {
            cycle: s.cycle,
            felt_from: ((fb.time - s.link_epoch) / ws.dt).round().max(0.0) as u64,
            hand_n: norm(&s.master.servo_cf[..3]) / self.force_scale,
            tissue_n: norm(&s.slave.measured_cf[..3]),
            believed: ws.robot.slave.tip(&fb.measured_cp),
        });
        Ok(())
    }
}

/// The tool's true tip (F, m), as the safety stage's contact computes it
/// ([`crate::safety::ContactFrame::at`], without the Jacobians); `None` where the true joints'
/// forward kinematics fail. Only the simulation knows it.
pub fn true_tip(ws: &Workstation, s: &WorkstationState) -> Option<Vector3<f64>> {
    let a = Workstation::actual(s);
    let q = [a[0], a[1], a[2], a[3], a[4], a[5]];
    crate::safety::ContactFrame::at(&ws.robot.slave, &ws.newton, &q, &s.slave.theta_f, false).map(|f| f.tip)
}

/// The centre of `values`' largest entry after a moving average of [`SMOOTHING`] bins, against
/// the median: `None` with fewer than [`SMOOTHING`] bins. `values` are `(at, value)` in order of
/// `at`, adjacent bins [`BIN`] apart.
pub fn find_peak(values: &[(f64, f64)], truth: f64) -> Option<Find> {
    if values.len() < SMOOTHING {
        return None;
    }
    let h = SMOOTHING / 2;
    let smooth: Vec<(f64, f64)> = (h..values.len() - h)
        .map(|i| (values[i].0, values[i - h..=i + h].iter().map(|v| v.1).sum::<f64>() / SMOOTHING as f64))
        .collect();
    let (at, peak) = smooth.iter().copied().fold((f64::NAN, f64::NEG_INFINITY), |b, v| if v.1 > b.1 { v } else { b });
    let mut sorted: Vec<f64> = smooth.iter().map(|v| v.1).collect();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    let baseline = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
    let contrast = if baseline > 0.0 { (peak - baseline) / baseline } else { f64::INFINITY };
    Some(Find {
        at_mm: at * 1e3,
        error_mm: (at - truth) * 1e3,
        peak_n: peak,
        baseline_n: baseline,
        contrast,
        felt: peak > 0.0 && contrast >= FORCE_JND,
    })
}

/// One palpation of `scenario` (which must place a tissue) under `architecture` at a round trip
/// of `delay_ms`.
pub fn palpate(
    robot: &Robot,
    scenario: &Scenario,
    architecture: Architecture,
    delay_ms: f64,
) -> Result<PalpationRow, String> {
    let session = crate::delay_sweep::round_trip_session(architecture, delay_ms)?;
    if !architecture.renders() {
        return Err(format!(
            "palpation needs force feedback: architecture `{}` renders nothing to feel",
            architecture.name()
        ));
    }
    let tissue =
        scenario.tissue().ok_or_else(|| format!("scenario `{}` places no tissue to palpate", scenario.name))?;
    let start = |name| {
        scenario
            .phase_start(name)
            .map_err(|e| format!("{e}: palpation sweeps from `{}` to `{}`", SWEEP_PHASES.0, SWEEP_PHASES.1))
    };
    let window = (start(SWEEP_PHASES.0)?, start(SWEEP_PHASES.1)?);
    let ws = Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
    let block = crate::campaign::scenario_tissue(&ws, &tissue);
    let inclusion = Vector3::from(block.inclusion_centre);
    let force_scale = ws.control.force_feedback.force_scale;
    let mut rec = SweepRecorder { window, force_scale, samples: vec![], first: None, truth: vec![] };
    let out = simulate(robot, scenario, &RunOptions::default(), &session, &mut rec, |_, _| {})?;
    let safety_stops = out.summary.safety_stops();
    // A sample whose true tip is not known is not dropped from the maps: the run is refused.
    let truth_at = |cycle: u64| {
        let i = cycle.checked_sub(rec.first?)? as usize;
        rec.truth.get(i).copied().flatten()
    };
    // Each sample's tool: where it truly was, for the tissue's map; where it was when the
    // feedback the hand felt left the slave, for the hand's (what an endoscope's image sent
    // with that feedback would show); where the robot's encoders put it then.
    let points: Vec<(Vector3<f64>, Vector3<f64>, &Sample)> = rec
        .samples
        .iter()
        .map(|s| match (truth_at(s.cycle), truth_at(s.felt_from)) {
            (Some(at), Some(seen)) => Ok((at, seen, s)),
            _ => Err(format!(
                "scenario `{}`: the true tip at cycle {} (or at {}, whose feedback it felt) could not be solved",
                scenario.name, s.cycle, s.felt_from
            )),
        })
        .collect::<Result<_, _>>()?;
    let Some(first) = points.first() else {
        return Err(format!("scenario `{}`: no engaged cycle in its sweep", scenario.name));
    };
    // The line of the sweep: from where it began to the farthest point it reached, in the
    // surface's plane; positions along it from the tip's home, where the scenario places the
    // vessel from.
    let normal = Vector3::from(block.surface_normal).normalize();
    let flat = |v: Vector3<f64>| v - normal * v.dot(&normal);
    let origin = ws.robot.slave.tip(&ws.home_pose);
    let farthest = points.iter().map(|p| flat(p.0 - first.0)).max_by(|a, b| a.norm().total_cmp(&b.norm()));
    let dir = farthest.and_then(|v| v.try_normalize(1e-6)).ok_or("the sweep did not move the tool")?;
    let along = |p: &Vector3<f64>| (p - origin).dot(&dir);
    let truth = along(&inclusion);
    let off_line = (flat(inclusion - origin) - dir * truth).norm();
    let depths: Vec<f64> = points.iter().map(|p| block.depth(&p.0)).collect();
    let mean_depth = depths.iter().sum::<f64>() / depths.len() as f64;
    let top = block.depth(&inclusion) - block.inclusion_radius;
    let believed_offset = points.iter().map(|p| along(&p.2.believed) - along(&p.1)).sum::<f64>() / points.len() as f64;
    let index = |p: &Vector3<f64>| (along(p) / BIN).floor() as i64;
    let lo = points.iter().flat_map(|p| [index(&p.0), index(&p.1)]).min().unwrap_or(0);
    let hi = points.iter().flat_map(|p| [index(&p.0), index(&p.1)]).max().unwrap_or(0);
    let n = (hi - lo + 1) as usize;
    let mut sums = vec![[0.0f64, 0.0]; n];
    let mut counts = vec![[0usize, 0]; n];
    for (at, seen, s) in &points {
        for (k, (p, f)) in [(seen, s.hand_n), (at, s.tissue_n)].into_iter().enumerate() {
            let i = (index(p) - lo) as usize;
            sums[i][k] += f;
            counts[i][k] += 1;
        }
    }
    let mean = |i: usize, k: usize| (counts[i][k] >= MIN_SAMPLES).then(|| sums[i][k] / counts[i][k] as f64);
    let map: Vec<MapBin> = (0..n)
        .map(|i| MapBin { at_mm: ((lo + i as i64) as f64 + 0.5) * BIN * 1e3, hand_n: mean(i, 0), tissue_n: mean(i, 1) })
        .collect();
    // Each map's longest run of adjacent bins with enough samples.
    let run_of = |pick: fn(&MapBin) -> Option<f64>| {
        let mut best: Vec<(f64, f64)> = vec![];
        let mut cur: Vec<(f64, f64)> = vec![];
        for b in &map {
            match pick(b) {
                Some(v) => cur.push((b.at_mm * 1e-3, v)),
                None => {
                    if cur.len() > best.len() {
                        best = std::mem::take(&mut cur);
                    }
                    cur.clear();
                }
            }
        }
        if cur.len() > best.len() {
            best = cur;
        }
        let edge = (EDGE / BIN).round() as usize;
        if best.len() > 2 * edge { best[edge..best.len() - edge].to_vec() } else { vec![] }
    };
    let hand = find_peak(&run_of(|b| b.hand_n), truth);
    let tissue = find_peak(&run_of(|b| b.tissue_n), truth);
    Ok(PalpationRow {
        architecture: architecture.name(),
        delay_ms,
        inclusion_mm: truth * 1e3,
        inclusion_off_line_mm: off_line * 1e3,
        inclusion_top_mm: top * 1e3,
        mean_depth_mm: mean_depth * 1e3,
        believed_offset_mm: believed_offset * 1e3,
        // Within the distance of the vessel's centre, off the sweep's line as well as along it.
        found: hand.is_some_and(|h| h.felt && h.error_mm.hypot(off_line * 1e3) <= FOUND_WITHIN * 1e3),
        hand,
        tissue,
        map,
        safety_stops,
    })
}

/// Runs the experiment: every architecture of `architectures` at every round trip of
/// `round_trips_ms` on `sc` (the built-in [`SCENARIO`] or one like it), in parallel on rayon's
/// current pool; `progress(done, total)` after each run. The rows are in the order architecture,
/// delay.
pub fn palpation(
    robot: &Robot,
    sc: &Scenario,
    architectures: &[Architecture],
    round_trips_ms: &[f64],
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Vec<PalpationRow>, String> {
    crate::each_architecture_and_round_trip(architectures, round_trips_ms, progress, |a, d| palpate(robot, sc, a, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bins(f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
        (0..32).map(|i| (i as f64 * BIN, f(i as f64 * BIN))).collect()
    }

    #[test]
    fn a_peak_is_found_where_it_is_and_felt_only_above_the_noticeable_difference() {
        // A lump of 30 % over a 0.5 N baseline at 8 mm.
        let lump = |a: f64| move |x: f64| 0.5 * (1.0 + a * (-((x - 8e-3) / 1e-3).powi(2)).exp());
        let f = find_peak(&bins(lump(0.3)), 8e-3).unwrap();
        assert!(f.error_mm.abs() <= 0.5, "{f:?}");
        assert!(f.felt && (f.baseline_n - 0.5).abs() < 1e-3 && f.contrast > 0.2, "{f:?}");
        // 5 %: below what a hand tells apart.
        let f = find_peak(&bins(lump(0.05)), 8e-3).unwrap();
        assert!(!f.felt && f.contrast < FORCE_JND, "{f:?}");
        // Nothing felt at all.
        let f = find_peak(&bins(|_| 0.0), 8e-3).unwrap();
        assert!(!f.felt, "{f:?}");
        assert!(find_peak(&bins(|_| 1.0)[..2], 0.0).is_none());
    }
}
