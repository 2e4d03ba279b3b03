//! The transmission-line model of the hydraulic lines against the exact laminar theory of a
//! viscous liquid line in an elastic tube, and against the reference ladder of segments.

use fulcrum_kinematics::RobotDescription;
use fulcrum_plant::description::{BladderJointDescription, HydraulicDescription, LineModel};
use fulcrum_plant::hydraulic::BladderJointModel;
use fulcrum_plant::line_theory::{self, bessel_j0_j1, friction_ratio, unsteady_friction};
use fulcrum_plant::{Plant, analysis, experiments};
use nalgebra::Complex;
use std::f64::consts::{PI, TAU};

fn plant() -> Plant {
    Plant::new(&RobotDescription::berkeley_ucsf_1999()).unwrap()
}

fn model(p: &Plant, name: &str, line: LineModel) -> BladderJointModel {
    let d = if name == "roll" { p.description.roll } else { p.description.gripper };
    BladderJointModel::with_line_model(name, &p.description.hydraulic, line, d, p.description.dt).unwrap()
}

/// The joint's open-loop response at `freqs`, about mid-range, small enough to stay off the stops.
fn simulated(m: &BladderJointModel, freqs: &[f64]) -> Vec<analysis::FrequencyPoint> {
    let mid = 0.5 * (m.d.range[0] + m.d.range[1]);
    let offset = m.d.stiffness * mid / (m.d.bladder_area * m.d.arm);
    let x = analysis::Excitation { dt: m.dt, offset, amplitude: 0.02 * m.d.supply_pressure, settle: 6, measure: 4 };
    analysis::frequency_response(
        freqs,
        &x,
        || m.rest(mid),
        |s, u| {
            m.step(s, u, 0.0);
            s.position
        },
    )
}

#[test]
fn the_bessel_functions_agree_with_their_integrals_and_the_kelvin_functions() {
    // J0(z) = (1/pi) int_0^pi cos(z sin t) dt, J1(z) = (1/pi) int_0^pi cos(t - z sin t) dt: periodic
    // integrands, so the trapezoid rule converges fast; on the diagonal where the line's argument
    // lies, and off it.
    let n = 4000;
    for (modulus, angle) in [(1.0, 0.75 * PI), (5.0, 0.75 * PI), (12.0, 0.75 * PI), (24.0, 0.75 * PI), (7.0, 0.3)] {
        let z = Complex::from_polar(modulus, angle);
        let (mut i0, mut i1) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
        for k in 0..n {
            let t = PI * (k as f64 + 0.5) / n as f64;
            i0 += (z * t.sin()).cos();
            i1 += (t - z * t.sin()).cos();
        }
        let (i0, i1) = (i0 / n as f64, i1 / n as f64);
        let (j0, j1) = bessel_j0_j1(z);
        assert!((j0 - i0).norm() <= 1e-10 * i0.norm().max(1.0), "J0({z}) = {j0}, integral {i0}");
        assert!((j1 - i1).norm() <= 1e-10 * i1.norm().max(1.0), "J1({z}) = {j1}, integral {i1}");
    }
    // ber(1) + i bei(1) = J0(e^{3 pi i / 4}) (Abramowitz and Stegun, Table 9.12).
    let (j0, _) = bessel_j0_j1(Complex::from_polar(1.0, 0.75 * PI));
    assert!((j0.re - 0.984_381_78).abs() < 1e-8 && (j0.im - 0.249_566_04).abs() < 1e-8, "{j0}");
}

#[test]
fn the_friction_ratio_is_continuous_where_the_series_hands_over_to_the_asymptotic_expansion() {
    // |x| = 25 is s^ = 625.
    for arg in [0.5 * PI, 0.25 * PI] {
        let below = friction_ratio(Complex::from_polar(625.0 * (1.0 - 1e-9), arg));
        let above = friction_ratio(Complex::from_polar(625.0 * (1.0 + 1e-9), arg));
        assert!((below - above).norm() < 1e-6 * below.norm(), "{below} vs {above}");
    }
}

#[test]
fn the_friction_has_the_laminar_limits_and_the_fit_follows_it() {
    // Low frequency: 1/(1 - B) -> 8/s^ + 4/3, so U -> s^/12 (Zielke's 4/3 inertance); high
    // frequency: U grows as sqrt(s^) (the wall's boundary layer).
    let s = Complex::new(0.0, 1e-3);
    let u = unsteady_friction(s);
    assert!((u - s / 12.0).norm() < 1e-3 * (s / 12.0).norm(), "{u}");
    let (a, b) = (unsteady_friction(Complex::new(0.0, 1e4)), unsteady_friction(Complex::new(0.0, 4e4)));
    assert!((b.norm() / a.norm() - 2.0).abs() < 0.05, "{} {}", a.norm(), b.norm());
    let (_, fit_error) = line_theory::friction_fit();
    assert!(*fit_error < 0.02, "{fit_error}");
    for w in [0.1, 3.0, 100.0, 3e3, 7e4] {
        let s = Complex::new(0.0, w);
        let whole = (s / 4.0 / (1.0 - friction_ratio(s))).norm();
        let err = (line_theory::fitted_unsteady_friction(s) - unsteady_friction(s)).norm() / whole;
        assert!(err < 0.02, "at w^ = {w}: {err}");
    }
}

#[test]
fn the_transmission_line_model_follows_the_exact_theory_to_10_hz_and_the_ladder_does_not() {
    let p = plant();
    let h = &p.description.hydraulic;
    let freqs = analysis::log_space(0.5, 20.0, 24);
    for name in ["roll", "gripper"] {
        let tlm = model(&p, name, LineModel::Tlm);
        let exact = line_theory::bladder_joint_points(h, &tlm.d, &freqs);
        let sim = simulated(&tlm, &freqs);
        let (db, rad) = analysis::largest_difference(&sim, &exact, 10.0);
        assert!(db < 1.0 && rad < 0.2, "{name}: TLM {db:.3} dB, {rad:.3} rad from the theory");
        let (bw, bw_exact) = (analysis::bandwidth(&sim).unwrap(), analysis::bandwidth(&exact).unwrap());
        assert!((bw / bw_exact - 1.0).abs() < 0.05, "{name}: bandwidth {bw:.3} Hz, theory {bw_exact:.3} Hz");
        // The reference ladder's steady friction misses the loss that rises with frequency.
        let (db_ladder, rad_ladder) =
            analysis::largest_difference(&simulated(&model(&p, name, LineModel::Segmented), &freqs), &exact, 10.0);
        assert!(db_ladder > 1.0 && db_ladder > 3.0 * db, "{name}: ladder {db_ladder:.3} dB against TLM {db:.3} dB");
        assert!(rad_ladder > rad, "{name}: ladder {rad_ladder:.3} rad against TLM {rad:.3} rad");
    }
}

/// The exact theory's step response, `y(t) = (2/pi) int_0^W Re H(i w) sin(w t) / w dw` (a causal
/// response from the real part of its transfer function), at `t = (k + 1) dt`.
fn theory_step(h: &HydraulicDescription, d: &BladderJointDescription, dt: f64, n: usize) -> Vec<f64> {
    let (df, top) = (0.01, 400.0);
    let m = (top / df) as usize;
    let re: Vec<f64> =
        (0..=m).map(|k| line_theory::bladder_joint_response(h, d, (k as f64 * df).max(1e-9)).re).collect();
    (0..n)
        .map(|j| {
            let t = (j + 1) as f64 * dt;
            let sum: f64 = re
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    let w = TAU * df * k as f64;
                    let kernel = if k == 0 { t } else { (w * t).sin() / w };
                    let weight = if k == 0 || k == m { 0.5 } else { 1.0 };
                    weight * r * kernel
                })
                .sum();
            sum * TAU * df * 2.0 / PI
        })
        .collect()
}

#[test]
fn the_roll_s_step_delay_is_the_exact_theory_s_and_the_method_alone_is_the_ladder_s() {
    let mut p = plant();
    let (h, d, dt) = (p.description.hydraulic.clone(), p.description.roll, p.description.dt);
    // The tangent dead time of the joint's step: against the exact theory.
    let every = 2;
    let exact = theory_step(&h, &d, dt * every as f64, 2500);
    let exact_ms = analysis::tangent_dead_time(&exact, dt * every as f64).unwrap() * 1e3;
    let tlm = model(&p, "roll", LineModel::Tlm);
    let mut s = tlm.rest(0.0);
    let y: Vec<f64> = (0..5000 * every)
        .filter_map(|k| {
            tlm.step(&mut s, 1e4, 0.0);
            (k % every == every - 1).then_some(s.position)
        })
        .collect();
    let tlm_ms = analysis::tangent_dead_time(&y, dt * every as f64).unwrap() * 1e3;
    assert!((tlm_ms / exact_ms - 1.0).abs() < 0.01, "TLM {tlm_ms:.3} ms, theory {exact_ms:.3} ms");
    // With only the ladder's steady friction, the transmission-line method gives the ladder's
    // hydraulic-delay experiment within 2 %.
    p.roll = BladderJointModel::tlm_with_steady_friction("roll", &h, d, dt).unwrap();
    let steady = experiments::hydraulic_delay(&p);
    p.roll = BladderJointModel::with_line_model("roll", &h, LineModel::Segmented, d, dt).unwrap();
    let ladder = experiments::hydraulic_delay(&p);
    for (what, a, b) in [
        ("measured", steady.measured_ms, ladder.measured_ms),
        ("bladder", steady.bladder_ms, ladder.bladder_ms),
        ("wave front", steady.wave_front_ms, ladder.wave_front_ms),
        ("lag", steady.lag_ms, ladder.lag_ms),
    ] {
        assert!((a / b - 1.0).abs() < 0.02, "{what}: TLM {a:.3} ms, ladder {b:.3} ms");
    }
}

#[test]
fn the_transmission_line_step_costs_the_same_for_any_line_length() {
    // The cost is the number of elements and friction terms, which the line's loss sets, not its
    // length over the step: a line ten times longer with a tenth of the friction has as many.
    let p = plant();
    let mut h = p.description.hydraulic.clone();
    let short = BladderJointModel::new("roll", &h, p.description.roll, p.description.dt).unwrap();
    for s in &mut h.sections {
        s.length *= 10.0;
    }
    h.viscosity /= 10.0;
    let long = BladderJointModel::new("roll", &h, p.description.roll, p.description.dt).unwrap();
    assert_eq!(short.elements_per_section(), long.elements_per_section());
    let ladder =
        BladderJointModel::with_line_model("roll", &h, LineModel::Segmented, p.description.roll, p.description.dt)
            .unwrap();
    assert!(ladder.elements_per_section()[0] > 1000, "{:?}", ladder.elements_per_section());
}

#[test]
fn a_line_held_at_rest_keeps_no_subnormal_state() {
    // Held at a constant pressure, the friction's states decay geometrically; left alone they
    // would sink into subnormal numbers (each operation on one a hundred times slower). The
    // bladder's pressure settles exactly, and the state stays normal or zero.
    let p = plant();
    let m = model(&p, "gripper", LineModel::Tlm);
    let mut s = m.rest(0.0);
    for _ in 0..200_000 {
        m.step(&mut s, 1e5, 0.0);
    }
    let settled = s.bladder_pressure();
    for _ in 0..10 {
        m.step(&mut s, 1e5, 0.0);
    }
    assert_eq!(s.bladder_pressure(), settled);
    assert!(s.line_values().iter().all(|v| *v == 0.0 || v.is_normal()), "a subnormal state");
}
