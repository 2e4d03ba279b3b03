//! The transparency experiment (Sec. VI-A: fidelity): with the closed jaws pressed into the
//! tissue, the hand moves the handle sinusoidally along the press, and the impedance the hand
//! feels (the force on it against the handle's motion) is set against the tissue's own (its
//! force against the tip's indentation), per architecture, per cited tissue set and frequency;
//! and whether a 10 % and a 20 % stiffer tissue shows at the hand. `docs/teleoperation.md` gives
//! the measures and the results.

use fulcrum_control::force_feedback::Architecture;
use fulcrum_kinematics::Robot;
use fulcrum_kinematics::se3::Se3;
use fulcrum_plant::tissue::{ContactModel, TissueDescription};
use serde::Serialize;

use crate::palpation::true_tip;
use crate::record::{RecordError, Recorder};
use crate::run::{RunOptions, SessionOptions, motion_start, run_safe};
use crate::scenario::{Motion, Scenario};
use crate::{Workstation, WorkstationState};

/// The frequencies (Hz) of the band, 0.1-10 Hz.
pub const FREQUENCIES_HZ: [f64; 7] = [0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0];

/// The band over which transparency is judged (Hz): the 0.1-5 Hz.
pub const JUDGED_UP_TO_HZ: f64 = 5.0;

/// The judged band's tolerance on the transmitted impedance's magnitude: within 10 %.
pub const TOLERANCE: f64 = 0.10;

/// The handle's motion along the press (m, amplitude): 0.5 mm, 0.25 mm at the tool.
pub const AMPLITUDE: f64 = 0.5e-3;

/// Periods of the motion: half a period of ramp up, half a period to settle, then
/// [`PERIODS_MEASURED`] measured.
pub const PERIODS_MEASURED: usize = 2;

/// The stiffness changes tried at the hand.
pub const STIFFNESS_CHANGES: [f64; 2] = [0.10, 0.20];

/// The frequency the stiffness changes are felt at (Hz): a slow, deliberate press.
pub const STIFFNESS_HZ: f64 = 1.0;

/// The least change of the felt stiffness a hand tells apart: 15 %, the lower end of the
/// just-noticeable differences for stiffness the issue gives (15-23 %; 23 % in Jones and Hunter,
/// "A perceptual analysis of stiffness", Experimental Brain Research 79, 1990).
pub const STIFFNESS_JND: f64 = 0.15;

/// The scenario whose approach and press the experiment begins with, and the phase at which the
/// press is held and the sinusoid begins.
pub const PRESS: (&str, &str) = ("palpation", "sweep");

/// One architecture, tissue and frequency.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransparencyRow {
    /// The architecture's name.
    pub architecture: &'static str,
    /// The cited tissue set.
    pub material: &'static str,
    /// The frequency (Hz).
    pub frequency_hz: f64,
    /// The tissue's impedance at the tip, `|F_tissue / indentation|` (N/m).
    pub environment_n_per_m: f64,
    /// The impedance the hand feels, `|F_hand / handle motion|` (N/m): for an ideal teleoperator
    /// of motion scale `a` and force scale `b`, `a b` times the tissue's (1 on the robot files).
    pub transmitted_n_per_m: f64,
    /// The transmitted over the tissue's, over `a b`: 1 for an ideal teleoperator.
    pub ratio: f64,
    /// `ratio` in dB.
    pub ratio_db: f64,
    /// The phase of the transmitted impedance less the tissue's (rad).
    pub phase_rad: f64,
    /// The tool's mean indentation over the measured periods (mm).
    pub mean_depth_mm: f64,
    /// The amplitude of the handle's motion along the press (mm; the hand means 0.5, and yields
    /// to the force it feels).
    pub handle_mm: f64,
    /// The amplitude of the tip's indentation (mm; an ideal teleoperator's is the motion scale
    /// times `handle_mm`).
    pub indentation_mm: f64,
    /// Safety events that paused or stopped the slave (a row with one is not a measurement).
    pub safety_stops: usize,
}

/// Whether a stiffer tissue shows at the hand.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StiffnessRow {
    /// The architecture's name.
    pub architecture: &'static str,
    /// The tissue's stiffness raised by this fraction.
    pub change: f64,
    /// How much the tissue's impedance at the tip rose (fraction).
    pub environment_change: f64,
    /// How much the impedance the hand feels rose (fraction).
    pub hand_change: f64,
    /// `hand_change` at least [`STIFFNESS_JND`].
    pub shows: bool,
}

/// Per architecture, over the judged band on the robot file's tissue.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArchitectureVerdict {
    /// The architecture's name.
    pub architecture: &'static str,
    /// The largest `|ratio - 1|` up to [`JUDGED_UP_TO_HZ`].
    pub worst_ratio_error: f64,
    /// `worst_ratio_error` within [`TOLERANCE`].
    pub transparent: bool,
}

/// The experiment's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Transparency {
    /// The robot file's tissue set, on which transparency and the stiffness changes are judged.
    pub judged_material: &'static str,
    /// Every architecture, tissue set and frequency.
    pub rows: Vec<TransparencyRow>,
    /// Each architecture over the judged band.
    pub verdicts: Vec<ArchitectureVerdict>,
    /// The stiffness changes at [`STIFFNESS_HZ`].
    pub stiffness: Vec<StiffnessRow>,
}

/// The scenario: the approach and press of `sc` (the built-in [`PRESS`] scenario), held, then
/// the handle moved [`AMPLITUDE`] along the press at `f` (Hz), ramped in over half a period. With
/// it, when the measured periods begin (s from the motion's start) and the press's direction in
/// the master's base frame.
pub fn press_and_vibrate(
    ws: &Workstation,
    sc: &Scenario,
    f: f64,
) -> Result<(Scenario, f64, nalgebra::Vector3<f64>), String> {
    if !(f.is_finite() && f > 0.0 && f <= 100.0) {
        return Err(format!("frequency {f} Hz: must be in (0, 100]"));
    }
    let hold = sc.phase_start(PRESS.1)?;
    let rate = 1.0 / ws.dt;
    let period = 1.0 / f;
    let total = hold + (1.0 + PERIODS_MEASURED as f64) * period;
    let n = (total * rate).ceil() as usize + 1;
    // The press's direction in the master's base frame: forward along the stylus at home.
    let press = {
        let end = sc.sample(&ws.handle_home, hold).pose.p - ws.handle_home.p;
        end.try_normalize(1e-9).ok_or("the palpation's press does not move the handle")?
    };
    let poses: Vec<Se3> = (0..n)
        .map(|k| {
            let t = k as f64 / rate;
            let mut pose = sc.sample(&ws.handle_home, t.min(hold)).pose;
            if t > hold {
                let u = (t - hold) / period;
                let ramp = if u < 0.5 { 0.5 - 0.5 * (std::f64::consts::TAU * u).cos() } else { 1.0 };
                pose.p += press * (AMPLITUDE * ramp * (std::f64::consts::TAU * u).sin());
            }
            pose
        })
        .collect();
    let mapping = crate::jigsaws::ReplayMapping {
        hand: crate::jigsaws::Hand::Right,
        centre: Default::default(),
        offset: Default::default(),
        scale: 1.0,
        r_align: nalgebra::Matrix3::identity(),
        r_tool: nalgebra::Matrix3::identity(),
    };
    let scenario = Scenario {
        name: format!("{}-press-{f}-hz", sc.name),
        description: format!("the palpation's press, then the handle moved {} mm along it at {f} Hz", AMPLITUDE * 1e3),
        motion: Motion::Replay { grips: vec![1.0; poses.len()], poses, rate_hz: rate, mapping },
    };
    Ok((scenario, hold + period, press))
}

/// What the measured periods give.
struct Signals {
    from: f64,
    to: f64,
    normal: nalgebra::Vector3<f64>,
    press: nalgebra::Vector3<f64>,
    tissue: TissueDescription,
    t: Vec<f64>,
    handle: Vec<f64>,
    hand_force: Vec<f64>,
    depth: Vec<f64>,
    tissue_force: Vec<f64>,
    /// The first measured cycle whose true tip could not be solved.
    unsolved: Option<u64>,
}

impl Recorder for Signals {
    fn record(
        &mut self,
        ws: &Workstation,
        s: &WorkstationState,
        _: &[crate::workstation::TimedEvent],
    ) -> Result<(), RecordError> {
        let t = s.cycle as f64 * ws.dt - motion_start(ws);
        if t < self.from || t >= self.to {
            return Ok(());
        }
        let f = &s.master.servo_cf;
        let c = &s.slave.measured_cf;
        self.t.push(t);
        self.handle.push(s.master.master_cp.p.dot(&self.press));
        // The master pushes the hand back against the press.
        self.hand_force.push(-(f[0] * self.press.x + f[1] * self.press.y + f[2] * self.press.z));
        match true_tip(ws, s) {
            Some(tip) => self.depth.push(self.tissue.depth(&tip)),
            None => {
                self.unsolved.get_or_insert(s.cycle);
                self.depth.push(f64::NAN);
            }
        }
        // The tissue pushes the tool out along its surface's normal.
        self.tissue_force.push(c[0] * self.normal.x + c[1] * self.normal.y + c[2] * self.normal.z);
        Ok(())
    }
}

/// The Fourier coefficient of `x` at `f` over whole periods, `(re, im)`.
fn phasor(t: &[f64], x: &[f64], f: f64) -> (f64, f64) {
    let w = std::f64::consts::TAU * f;
    let n = x.len().max(1) as f64;
    let mean = x.iter().sum::<f64>() / n;
    let (mut re, mut im) = (0.0, 0.0);
    for (t, x) in t.iter().zip(x) {
        re += (x - mean) * (w * t).cos();
        im -= (x - mean) * (w * t).sin();
    }
    (2.0 * re / n, 2.0 * im / n)
}

/// `a / b` of two phasors: magnitude and phase.
fn ratio(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let m = (a.0.hypot(a.1)) / b.0.hypot(b.1);
    (m, a.1.atan2(a.0) - b.1.atan2(b.0))
}

/// What one run measures.
#[derive(Clone, Copy, Debug)]
struct Measured {
    environment: f64,
    transmitted: f64,
    phase: f64,
    mean_depth: f64,
    handle: f64,
    indentation: f64,
    stops: usize,
}

/// One run: `architecture` pressing as `press` does on its tissue block with the law `contact`,
/// the handle moved at `f`.
fn one(
    robot: &Robot,
    press: &Scenario,
    architecture: Architecture,
    contact: fulcrum_plant::tissue::Contact,
    f: f64,
) -> Result<Measured, String> {
    let mut sw = crate::safety::SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    SessionOptions { architecture: Some(architecture), ..Default::default() }.apply(&mut sw.ws);
    let placed = press.tissue().ok_or_else(|| format!("scenario `{}` places no tissue", press.name))?;
    // The press's tissue, placed as every front end places it, with the law under test.
    sw.place(Some(placed));
    let tissue = sw.tissue.as_mut().ok_or("the press placed no tissue")?;
    tissue.contact = contact;
    let tissue = *tissue;
    let (sc, from, press) = press_and_vibrate(&sw.ws, press, f)?;
    let to = from + PERIODS_MEASURED as f64 / f;
    let mut rec = Signals {
        from,
        to,
        normal: nalgebra::Vector3::from(tissue.surface_normal).normalize(),
        press,
        tissue,
        t: vec![],
        handle: vec![],
        hand_force: vec![],
        depth: vec![],
        tissue_force: vec![],
        unsolved: None,
    };
    let out = run_safe(&sw, &sc, &RunOptions::default(), None, &mut rec, |_, _| {}).map_err(|e| e.to_string())?;
    if let Some(cycle) = rec.unsolved {
        return Err(format!("{}: the true tip at cycle {cycle} could not be solved", sc.name));
    }
    let stops = out.summary.safety_stops();
    let hand = phasor(&rec.t, &rec.hand_force, f);
    let handle = phasor(&rec.t, &rec.handle, f);
    let force = phasor(&rec.t, &rec.tissue_force, f);
    let depth = phasor(&rec.t, &rec.depth, f);
    let (zh, ph) = ratio(hand, handle);
    let (ze, pe) = ratio(force, depth);
    let mean_depth = rec.depth.iter().sum::<f64>() / rec.depth.len().max(1) as f64;
    let amplitude = |p: (f64, f64)| p.0.hypot(p.1);
    Ok(Measured {
        environment: ze,
        transmitted: zh,
        phase: ph - pe,
        mean_depth,
        handle: amplitude(handle),
        indentation: amplitude(depth),
        stops,
    })
}

/// The largest `|ratio - 1|` of `rows`; infinite, so never within any tolerance, when there is no
/// row, or a row's run was stopped by the safety system or its ratio could not be computed
/// (`f64::max` would pass over a NaN).
fn band_error<'a>(rows: impl Iterator<Item = &'a TransparencyRow>) -> f64 {
    let mut worst: Option<f64> = None;
    for r in rows {
        let e = (r.ratio - 1.0).abs();
        let e = if r.safety_stops > 0 || !e.is_finite() { f64::INFINITY } else { e };
        worst = Some(worst.map_or(e, |w| w.max(e)));
    }
    worst.unwrap_or(f64::INFINITY)
}

/// The robot file's contact law with its stiffness (and, with it, its damping) scaled by `s`.
fn scaled(c: fulcrum_plant::tissue::Contact, s: f64) -> fulcrum_plant::tissue::Contact {
    let law = match c.law {
        ContactModel::KelvinVoigt { stiffness, damping } => {
            ContactModel::KelvinVoigt { stiffness: stiffness * s, damping: damping * s }
        }
        ContactModel::HuntCrossley { stiffness, exponent, damping } => {
            ContactModel::HuntCrossley { stiffness: stiffness * s, exponent, damping: damping * s }
        }
    };
    fulcrum_plant::tissue::Contact { law, material: c.material }
}

/// Runs the experiment: every architecture of `architectures` on every cited tissue set at
/// every frequency of `frequencies_hz`, and the stiffness changes on the robot file's set, in
/// parallel on rayon's current pool; `progress(done, total)` after each run.
pub fn transparency(
    robot: &Robot,
    architectures: &[Architecture],
    frequencies_hz: &[f64],
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Transparency, String> {
    if let Some(a) = architectures.iter().find(|a| !a.renders()) {
        return Err(format!("transparency needs force feedback: architecture `{}` renders nothing", a.name()));
    }
    let ws = Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
    let press = Scenario::built_in(PRESS.0).expect("palpation is built in");
    let base = ws.plant.description.environment.tissue.contact;
    let judged = base
        .material
        .ok_or("transparency compares cited tissue sets: give `plant.environment.tissue.contact` a `material`")?;
    let control = &ws.control;
    let scale = control.teleop.position_scale * control.force_feedback.force_scale;
    let materials: Vec<fulcrum_plant::tissue::Contact> = fulcrum_plant::literature::MATERIALS
        .iter()
        .map(|m| {
            let mc = fulcrum_plant::tissue::MaterialContact { material: m, ..judged };
            fulcrum_plant::tissue::Contact { law: mc.law(base.law.kind()), material: Some(mc) }
        })
        .collect();
    let mut jobs: Vec<(Architecture, fulcrum_plant::tissue::Contact, f64, Option<f64>)> = vec![];
    for a in architectures {
        for c in &materials {
            for f in frequencies_hz {
                jobs.push((*a, *c, *f, None));
            }
        }
        for change in std::iter::once(0.0).chain(STIFFNESS_CHANGES) {
            jobs.push((*a, scaled(base, 1.0 + change), STIFFNESS_HZ, Some(change)));
        }
    }
    let results =
        crate::in_parallel(jobs, progress, |(a, c, f, change)| Ok((a, c, f, change, one(robot, &press, a, c, f)?)))?;
    let mut rows = vec![];
    let mut stiffness = vec![];
    for a in architectures {
        let mine = || results.iter().filter(|r| r.0 == *a);
        for (_, c, f, _, m) in mine().filter(|r| r.3.is_none()) {
            let ratio = m.transmitted / m.environment / scale;
            rows.push(TransparencyRow {
                architecture: a.name(),
                material: c.material.map_or("", |m| m.material.name),
                frequency_hz: *f,
                environment_n_per_m: m.environment,
                transmitted_n_per_m: m.transmitted,
                ratio,
                ratio_db: 20.0 * ratio.log10(),
                phase_rad: (m.phase + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
                mean_depth_mm: m.mean_depth * 1e3,
                handle_mm: m.handle * 1e3,
                indentation_mm: m.indentation * 1e3,
                safety_stops: m.stops,
            });
        }
        let at = |change: f64| mine().find(|r| r.3 == Some(change)).map(|r| r.4);
        let base = at(0.0).ok_or("the unchanged tissue's run")?;
        for change in STIFFNESS_CHANGES {
            let r = at(change).ok_or("a changed tissue's run")?;
            let hand_change = r.transmitted / base.transmitted - 1.0;
            stiffness.push(StiffnessRow {
                architecture: a.name(),
                change,
                environment_change: r.environment / base.environment - 1.0,
                hand_change,
                // A run the safety system stopped, or a change that could not be measured, shows nothing.
                shows: base.stops == 0 && r.stops == 0 && hand_change >= STIFFNESS_JND,
            });
        }
    }
    let verdicts = architectures
        .iter()
        .map(|a| {
            let worst = band_error(
                rows.iter()
                    .filter(|r| r.architecture == a.name() && r.material == judged.material.name)
                    .filter(|r| r.frequency_hz <= JUDGED_UP_TO_HZ),
            );
            ArchitectureVerdict { architecture: a.name(), worst_ratio_error: worst, transparent: worst <= TOLERANCE }
        })
        .collect();
    Ok(Transparency { judged_material: judged.material.name, rows, verdicts, stiffness })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_band_is_judged_on_every_measurement_and_not_without_one() {
        let row = |ratio: f64, safety_stops: usize| TransparencyRow {
            architecture: "pf",
            material: "liver",
            frequency_hz: 1.0,
            environment_n_per_m: 1.0,
            transmitted_n_per_m: ratio,
            ratio,
            ratio_db: 0.0,
            phase_rad: 0.0,
            mean_depth_mm: 0.5,
            handle_mm: 0.5,
            indentation_mm: 0.25,
            safety_stops,
        };
        assert!((band_error([row(0.95, 0), row(1.08, 0)].iter()) - 0.08).abs() < 1e-12);
        assert_eq!(band_error([row(0.95, 0), row(f64::NAN, 0)].iter()), f64::INFINITY, "a NaN is not passed over");
        assert_eq!(band_error([row(1.0, 1)].iter()), f64::INFINITY, "a stopped run is no measurement");
        assert_eq!(band_error(std::iter::empty()), f64::INFINITY, "nothing measured, nothing judged");
    }

    #[test]
    fn the_phasor_of_a_sinusoid_is_its_amplitude_and_phase() {
        let f = 2.0;
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * 1e-3).collect();
        let x: Vec<f64> = t.iter().map(|t| 0.3 + 1.5 * (std::f64::consts::TAU * f * t + 0.4).sin()).collect();
        let y: Vec<f64> = t.iter().map(|t| 3.0 * (std::f64::consts::TAU * f * t + 0.1).sin()).collect();
        let (m, p) = ratio(phasor(&t, &y, f), phasor(&t, &x, f));
        assert!((m - 2.0).abs() < 1e-9 && (p - (0.1 - 0.4)).abs() < 1e-9, "{m} {p}");
    }
}
