//! The delay sweep of force feedback (Sec. VI-A): every architecture, at round-trip delays from 0
//! to 700 ms, pressing on soft and on stiff tissue (the palpation scenario), each run judged
//! stable or not from its signals, with the energy that entered through the teleoperator's two
//! ports. `docs/teleoperation.md` gives the measures and the results.

use fulcrum_control::force_feedback::Architecture;
use fulcrum_kinematics::Robot;
use fulcrum_link::sim::{Impairment, SimLink};
use serde::Serialize;

use crate::record::NoRecord;
use crate::run::{RunOptions, SessionOptions, simulate};
use crate::scenario::Scenario;

/// The round trips of the sweep (ms).
pub const ROUND_TRIPS_MS: [f64; 8] = [0.0, 10.0, 35.0, 70.0, 150.0, 300.0, 500.0, 700.0];

/// Every architecture that renders a force on the hand: what the palpation, needle and
/// transparency experiments compare.
pub const ARCHITECTURES: [Architecture; 6] = [
    Architecture::PositionError,
    Architecture::PositionPosition,
    Architecture::PositionForce,
    Architecture::Tdpa,
    Architecture::Wave,
    Architecture::FourChannel,
];

/// The architectures the delay sweep runs: those of [`ARCHITECTURES`] and the supervisory mode,
/// which renders nothing but is what Sec. VI-A proposes for long delays.
pub const SWEPT: [Architecture; ARCHITECTURES.len() + 1] = {
    let mut swept = [Architecture::Supervisory; ARCHITECTURES.len() + 1];
    let mut k = 0;
    while k < ARCHITECTURES.len() {
        swept[k] = ARCHITECTURES[k];
        k += 1;
    }
    swept
};

/// The tissues: a name and the cited set of `plant.environment.tissue.contact.material` (the
/// contact law and tip of the robot file otherwise). Soft: the robot file's liver in vivo
/// (Young's modulus 0.27 MPa); stiff: diseased liver in vivo (0.74 MPa), the stiffest cited set.
pub const TISSUES: [(&str, &str); 2] = [("soft", "human-liver-in-vivo"), ("stiff", "human-liver-diseased-in-vivo")];

/// The scenario every run presses with.
pub const SCENARIO: &str = "palpation";

/// One run of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DelayRow {
    /// The architecture's name.
    pub architecture: &'static str,
    /// Round-trip delay (ms), split evenly between the two directions.
    pub delay_ms: f64,
    /// `soft` or `stiff`.
    pub tissue: &'static str,
    /// The cited set.
    pub material: &'static str,
    /// Bounded and not growing, the contact kept: no safety stop or pause, the tissue force's
    /// oscillation in the second half of the contact no more than [`GROWTH`] times the first half's
    /// ([`oscillation_grows`]), and one contact, not a tool bouncing on the tissue (a limit
    /// cycle: bounded, but the contact lost and found again, [`contact_episodes`]). A run that
    /// cannot be judged (no contact, or too short a one; a signal that went NaN) is not stable.
    pub stable: bool,
    /// Spells of contact (the scenario presses once: 1), [`contact_episodes`].
    pub contacts: usize,
    /// RMS tracking error of the three legs, as eq. (44) measures it (mm).
    pub position_rms_mm: f64,
    /// RMS over the cycles in contact of the hand's force divided by the force scale less the
    /// tissue's force (N): the force the hand misses or is given in excess.
    pub force_rms_n: f64,
    /// The largest force of the tissue on the tool (N).
    pub max_contact_force_n: f64,
    /// The least energy that had entered through the two ports (J; negative: energy made).
    pub min_port_energy_j: f64,
    /// The largest kinetic energy the two devices held at once (J; the master's weighted as the
    /// hand's port): what a passive teleoperator could give back.
    pub max_kinetic_energy_j: f64,
    /// `min_port_energy_j` not below minus `max_kinetic_energy_j`: the teleoperator gave back no
    /// more energy than its devices could have stored.
    pub passive: bool,
    /// The least energy that had entered through the hand's port alone, all beyond the master's
    /// motors as one port (J; the passivity observer's, which `tdpa` keeps from going negative).
    pub min_master_port_energy_j: f64,
    /// The energy the passivity controller's damping took out (J; zero but under `tdpa`).
    pub passivity_dissipated_j: f64,
    /// The tissue force's oscillation, second half of the contact over first ([`oscillation_grows`]).
    pub oscillation_ratio: f64,
    /// Safety events that paused or stopped the slave.
    pub safety_stops: usize,
}

/// The least time out of contact that ends a spell of contact (s): shorter gaps are the tissue's
/// own release under a sliding tool, not a bounce.
pub const CONTACT_GAP_S: f64 = 0.02;

/// Spells of contact in a tissue force sampled every `dt` (s): runs of nonzero force, joined
/// across gaps shorter than [`CONTACT_GAP_S`].
pub fn contact_episodes(force: &[f64], dt: f64) -> usize {
    let gap = (CONTACT_GAP_S / dt).round() as usize;
    let mut episodes = 0;
    let mut since: Option<usize> = None;
    for &f in force {
        if f > 0.0 {
            if since.is_none_or(|n| n >= gap) {
                episodes += 1;
            }
            since = Some(0);
        } else if let Some(n) = &mut since {
            *n += 1;
        }
    }
    episodes
}

/// How much more a growing oscillation is in the second half than in the first: the fault-free
/// palpation's own transients (the press, the sweep's turn, the lift) give 0.7-1.9.
pub const GROWTH: f64 = 3.0;

/// The window of the moving average that the oscillation is measured about (cycles).
pub const OSCILLATION_WINDOW: usize = 100;

/// The oscillation of a signal about its moving average over [`OSCILLATION_WINDOW`] samples: its
/// RMS in the second half over the first, and whether it grows (more than [`GROWTH`] times, above a floor of
/// `floor` so that two quiet halves do not compare their noise). `None` when the signal is too
/// short to have two halves.
pub fn oscillation_grows(x: &[f64], floor: f64) -> Option<(bool, f64)> {
    let w = OSCILLATION_WINDOW;
    if x.len() < 4 * w {
        return None;
    }
    let mut residual = Vec::with_capacity(x.len() - w);
    let mut sum: f64 = x[..w].iter().sum();
    for i in w..x.len() {
        residual.push(x[i] - sum / w as f64);
        sum += x[i] - x[i - w];
    }
    let rms = |r: &[f64]| (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    let (a, b) = residual.split_at(residual.len() / 2);
    let (first, second) = (rms(a).max(floor), rms(b));
    if !second.is_finite() {
        return Some((true, f64::INFINITY));
    }
    let ratio = second / first;
    Some((ratio > GROWTH, ratio))
}

/// The session of a force-feedback run under `architecture` at a round trip of `round_trip_ms`,
/// split evenly between the two directions of the in-process link; refused outside [0, 2000] ms.
pub fn round_trip_session(architecture: Architecture, round_trip_ms: f64) -> Result<SessionOptions, String> {
    if !(round_trip_ms.is_finite() && (0.0..=2000.0).contains(&round_trip_ms)) {
        return Err(format!("round trip {round_trip_ms} ms: must be in [0, 2000]"));
    }
    let one_way = Impairment { delay: round_trip_ms * 0.5e-3, ..Default::default() };
    Ok(SessionOptions {
        architecture: Some(architecture),
        link: SimLink { command: one_way, feedback: one_way },
        ..Default::default()
    })
}

/// Runs the sweep: every architecture of `architectures` at every round trip of `round_trips_ms`
/// on both tissues, pressing with `sc` (the built-in [`SCENARIO`], or a script of its kind that
/// places a tissue), in parallel on rayon's current pool; `progress(done, total)` after each run.
/// The rows are in the order architecture, tissue, delay.
pub fn delay_sweep(
    robot: &Robot,
    sc: &Scenario,
    architectures: &[Architecture],
    round_trips_ms: &[f64],
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Vec<DelayRow>, String> {
    for d in round_trips_ms {
        round_trip_session(Architecture::PositionForce, *d)?;
    }
    if sc.tissue().is_none() {
        return Err(format!("scenario `{}` places no tissue to press on: the sweep needs one (`[tissue]`)", sc.name));
    }
    let mut jobs = vec![];
    for a in architectures {
        for t in TISSUES {
            for d in round_trips_ms {
                jobs.push((*a, t, *d));
            }
        }
    }
    let robots: Vec<(&str, Robot)> = TISSUES
        .iter()
        .map(|(name, material)| {
            let mut d = robot.description.clone();
            let v = crate::value_at_mut(&mut d, "plant.environment.tissue.contact.material", &["plant"])?;
            *v = toml::Value::String(material.to_string());
            Ok((*name, Robot::new(d)))
        })
        .collect::<Result<_, String>>()?;
    let dt = fulcrum_control::ControlDescription::from_table(robot.description.control.as_ref())
        .map_err(|e| e.to_string())?
        .servo_period();
    crate::in_parallel(jobs, progress, |(a, (tissue, material), d)| {
        let robot = &robots.iter().find(|(n, _)| *n == tissue).expect("each tissue's robot").1;
        let session = round_trip_session(a, d)?;
        let out = simulate(robot, sc, &RunOptions::default(), &session, &mut NoRecord, |_, _| {})?;
        let s = &out.summary;
        let ff = s.force_feedback.ok_or("a force-feedback run has its summary")?;
        let ports = out.trace.ports.as_ref().ok_or("a force-feedback run has its signals")?;
        let tissue_force: Vec<f64> = ports.forces.iter().map(|f| f[1]).collect();
        let contact: Vec<usize> = (0..tissue_force.len()).filter(|&i| tissue_force[i] > 0.0).collect();
        let in_contact: Vec<f64> = contact.iter().map(|&i| tissue_force[i]).collect();
        // A contact too short to judge is not judged stable.
        let (grows, ratio) = oscillation_grows(&in_contact, 1e-3).unwrap_or((true, f64::NAN));
        let contacts = contact_episodes(&tissue_force, dt);
        let missed: Vec<f64> =
            contact.iter().map(|&i| ports.forces[i][0] / ff.force_scale - ports.forces[i][1]).collect();
        let force_rms_n = (missed.iter().map(|v| v * v).sum::<f64>() / missed.len().max(1) as f64).sqrt();
        let legs: f64 = ["l0", "l1", "l2"].iter().map(|j| s.joints[j].rms_error.powi(2)).sum::<f64>() / 3.0;
        let safety_stops = s.safety_stops();
        let row = DelayRow {
            architecture: a.name(),
            delay_ms: d,
            tissue,
            material,
            stable: safety_stops == 0
                && !grows
                && contacts == 1
                && ff.max_contact_force_n.is_finite()
                && ff.min_port_energy_j.is_finite(),
            contacts,
            position_rms_mm: legs.sqrt(),
            force_rms_n,
            max_contact_force_n: ff.max_contact_force_n,
            min_port_energy_j: ff.min_port_energy_j,
            max_kinetic_energy_j: ff.max_kinetic_energy_j,
            passive: ff.passive,
            min_master_port_energy_j: ff.min_master_port_energy_j,
            passivity_dissipated_j: ff.passivity_dissipated_j,
            oscillation_ratio: ratio,
            safety_stops,
        };
        Ok(row)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(f: impl Fn(f64) -> f64) -> Vec<f64> {
        (0..6000).map(|i| f(i as f64 * 1e-3)).collect()
    }

    #[test]
    fn a_growing_oscillation_is_unstable_and_a_decaying_or_steady_one_is_not() {
        let w = std::f64::consts::TAU * 8.0;
        // A press's slow rise with an 8 Hz oscillation on it that grows, decays or stays.
        let (grows, r) =
            oscillation_grows(&signal(|t| 0.3 * t + 0.01 * (0.8 * t).exp() * (w * t).sin()), 1e-3).unwrap();
        assert!(grows && r > GROWTH, "{r}");
        let (grows, r) =
            oscillation_grows(&signal(|t| 0.3 * t + 0.05 * (-0.8 * t).exp() * (w * t).sin()), 1e-3).unwrap();
        assert!(!grows && r < 1.0, "{r}");
        let (grows, r) = oscillation_grows(&signal(|t| 0.3 + 0.02 * (w * t).sin()), 1e-3).unwrap();
        assert!(!grows && (r - 1.0).abs() < 0.1, "{r}");
        // A quiet signal: noise against the floor, not against itself.
        let (grows, _) = oscillation_grows(&signal(|t| 0.3 + 1e-6 * (w * t).sin() * t), 1e-3).unwrap();
        assert!(!grows);
        assert!(oscillation_grows(&[0.0; 10], 1e-3).is_none());
        let (grows, _) = oscillation_grows(&signal(|t| if t > 5.0 { f64::NAN } else { 0.3 }), 1e-3).unwrap();
        assert!(grows, "a signal that went non-finite is not bounded");
    }

    #[test]
    fn contact_spells_join_short_gaps_and_count_bounces() {
        let press = |gaps: &[(usize, usize)]| {
            let mut f = vec![0.0; 100];
            f.extend(vec![0.3; 2000]);
            for &(at, len) in gaps {
                f[100 + at..100 + at + len].fill(0.0);
            }
            f.extend(vec![0.0; 100]);
            f
        };
        assert_eq!(contact_episodes(&press(&[]), 1e-3), 1);
        assert_eq!(contact_episodes(&press(&[(500, 5)]), 1e-3), 1, "a 5 ms release is one contact");
        assert_eq!(contact_episodes(&press(&[(500, 100), (1000, 100)]), 1e-3), 3, "two bounces");
        assert_eq!(contact_episodes(&[0.0; 50], 1e-3), 0);
    }
}
