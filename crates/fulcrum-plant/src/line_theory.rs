//! The exact laminar theory of a viscous liquid line in an elastic tube, and the exponential fit of
//! its frequency-dependent friction that the transmission-line model integrates.
//!
//! **Line.** Per unit length a tube of radius `r` and area `A` has the series impedance
//! `Z(s) = rho s / (A (1 - B(s)))` and the shunt admittance `Y(s) = s A / (rho c^2 (1 + s tau_w))`,
//! with `c` the wave speed of eq. (43), `tau_w` the Kelvin-Voigt wall's retardation time and
//! `B(s) = 2 J1(x) / (x J0(x))`, `x = i sqrt(s r^2 / nu)` (D'Souza and Oldenburger, *J. Basic Eng.*
//! 86, 1964; Stecki and Davis, *Fluid transmission lines - distributed parameter models*, Proc.
//! IMechE 200A, 1986). A section of length `L` is the two-port
//! `[P1; Q1] = [cosh G, Zc sinh G; sinh G / Zc, cosh G] [P2; Q2]` with `G = L sqrt(Z Y)` and
//! `Zc = sqrt(Z / Y)`. At low frequency `Z` tends to the Poiseuille resistance `8 mu / (A r^2)`, at
//! high frequency to the inertance `rho s / A` plus a resistance that grows as `sqrt(omega)`.
//!
//! **Friction in the time domain.** `Z(s) = rho s / A + (4 mu / (A r^2)) (2 + U(s^))` with the
//! dimensionless `s^ = s r^2 / nu` and `U(s^) = (s^ / 4) (1 / (1 - B) - 1) - 2`: the steady
//! resistance and Zielke's unsteady friction (*J. Basic Eng.* 90, 1968), whose weighting function
//! Trikha (*J. Fluids Eng.* 97, 1975) approximated by a sum of exponentials. [`friction_fit`] fits
//! `U(s^) ~ sum m_i s^ / (s^ + n_i)` (each term one exponential of the weighting function, one
//! first-order state in the simulation) by least squares over the whole band a 10-100 kHz step can
//! carry, with its own coefficients rather than a published set.

use nalgebra::{Complex, DMatrix, DVector};

use crate::description::{BladderJointDescription, HydraulicDescription};

type C64 = Complex<f64>;

/// Below this modulus the Bessel functions are summed by their power series; above it, by
/// Hankel's asymptotic expansion.
const SERIES_LIMIT: f64 = 25.0;

/// `J0(z)` and `J1(z)` by their power series (accurate to about 1e-12 relative for `|z| <= 25` on
/// the diagonal `arg z = 3 pi / 4`, where the terms grow to about 1500 times the sum).
pub fn bessel_j0_j1(z: C64) -> (C64, C64) {
    let q = -z * z / 4.0;
    let (mut t0, mut j0) = (C64::new(1.0, 0.0), C64::new(1.0, 0.0));
    let (mut t1, mut j1) = (z / 2.0, z / 2.0);
    for k in 1..200 {
        let kf = k as f64;
        t0 *= q / (kf * kf);
        t1 *= q / (kf * (kf + 1.0));
        j0 += t0;
        j1 += t1;
        if t0.norm() < 1e-17 * j0.norm() && t1.norm() < 1e-17 * j1.norm() {
            break;
        }
    }
    (j0, j1)
}

/// `B = 2 J1(x) / (x J0(x))` for `x = i sqrt(s^)`, the dimensionless frequency `s^ = s r^2 / nu`.
pub fn friction_ratio(s_hat: C64) -> C64 {
    let x = C64::i() * s_hat.sqrt();
    if x.norm() <= SERIES_LIMIT {
        let (j0, j1) = bessel_j0_j1(x);
        2.0 * j1 / (x * j0)
    } else {
        // Im x > 0: J_n(x) ~ H2_n(x) / 2, so J1 / J0 ~ i S1 / S0 with Hankel's series
        // S_n = 1 - i a1(n) / x - a2(n) / x^2 + i a3(n) / x^3 (Abramowitz and Stegun 9.2.7-9.2.10).
        let a = |n: f64| {
            let mu = 4.0 * n * n;
            let a1 = (mu - 1.0) / 8.0;
            let a2 = a1 * (mu - 9.0) / 16.0;
            let a3 = a2 * (mu - 25.0) / 24.0;
            1.0 - C64::i() * a1 / x - a2 / (x * x) + C64::i() * a3 / (x * x * x)
        };
        2.0 * C64::i() * a(1.0) / (a(0.0) * x)
    }
}

/// Zielke's unsteady friction in the frequency domain, `U(s^) = (s^/4) (1/(1 - B) - 1) - 2`
/// (dimensionless: multiply by `4 mu / (A r^2)` for Pa s / m^4).
pub fn unsteady_friction(s_hat: C64) -> C64 {
    s_hat / 4.0 * (1.0 / (1.0 - friction_ratio(s_hat)) - 1.0) - 2.0
}

/// The dimensionless poles `n_i` of the friction fit: one a decade from 10 to 1e6, past the
/// Nyquist frequency of a 10 kHz step in a 3 mm water line (`s^` about 7e4). Below `s^ = 10` the
/// terms together give Zielke's low-frequency limit, `U ~ s^ / 12` (the 4/3 inertance of laminar
/// flow).
pub const FRICTION_POLES: &[f64] = &[1e1, 1e2, 1e3, 1e4, 1e5, 1e6];

/// The fitted weights `m_i` of [`FRICTION_POLES`], and the fit's largest error relative to the
/// whole series impedance `|(s^/4) / (1 - B)|` over `s^ = i w^`, `w^` in `[1e-2, 1e6]`.
pub fn friction_fit() -> &'static (Vec<f64>, f64) {
    static FIT: std::sync::OnceLock<(Vec<f64>, f64)> = std::sync::OnceLock::new();
    FIT.get_or_init(|| {
        let n = FRICTION_POLES.len();
        let points: Vec<f64> = (0..=320).map(|k| 10f64.powf(-2.0 + 8.0 * k as f64 / 320.0)).collect();
        let rows = 2 * points.len();
        let mut a = DMatrix::<f64>::zeros(rows, n);
        let mut b = DVector::<f64>::zeros(rows);
        let mut weights = Vec::with_capacity(points.len());
        for (k, &w) in points.iter().enumerate() {
            let s = C64::new(0.0, w);
            let target = unsteady_friction(s);
            // Weighted by the whole impedance, so each frequency's error is relative to what the
            // line feels there.
            let scale = 1.0 / (s / 4.0 / (1.0 - friction_ratio(s))).norm();
            weights.push(scale);
            for (i, &p) in FRICTION_POLES.iter().enumerate() {
                let term = s / (s + p) * scale;
                a[(2 * k, i)] = term.re;
                a[(2 * k + 1, i)] = term.im;
            }
            b[2 * k] = target.re * scale;
            b[2 * k + 1] = target.im * scale;
        }
        let m = a.clone().svd(true, true).solve(&b, 1e-14).expect("the SVD was computed with U and V");
        let residual = &a * &m - &b;
        let worst = (0..points.len())
            .map(|k| (residual[2 * k].powi(2) + residual[2 * k + 1].powi(2)).sqrt())
            .fold(0.0, f64::max);
        (m.as_slice().to_vec(), worst)
    })
}

/// The fitted `U(s^)`.
pub fn fitted_unsteady_friction(s_hat: C64) -> C64 {
    let (m, _) = friction_fit();
    FRICTION_POLES.iter().zip(m).map(|(p, m)| *m * s_hat / (s_hat + *p)).sum()
}

/// The exact open-loop response of a bladder joint at `hz`: joint position per commanded
/// differential pressure `p1 - p2` (rad/Pa or m/Pa), through the manifold's source resistance,
/// every tube section's exact two-port and the bladders loaded by the joint (the same quantities
/// as [`crate::hydraulic::BladderJointModel`], without its end stops).
pub fn bladder_joint_response(h: &HydraulicDescription, d: &BladderJointDescription, hz: f64) -> C64 {
    let s = C64::new(0.0, std::f64::consts::TAU * hz);
    let nu = h.viscosity / h.density;
    // The chain matrix from the source end to the bladders.
    let mut m = [[C64::new(1.0, 0.0), C64::new(0.0, 0.0)], [C64::new(0.0, 0.0), C64::new(1.0, 0.0)]];
    for sec in &h.sections {
        let c = crate::hydraulic::wave_speed(h.bulk_modulus, h.density, sec.d_over_t, sec.youngs_modulus);
        let r = sec.inner_diameter / 2.0;
        let area = std::f64::consts::PI * r * r;
        let z = h.density * s / (area * (1.0 - friction_ratio(s * r * r / nu)));
        let y = s * area / (h.density * c * c * (1.0 + s * sec.wall_retardation_time));
        let g = sec.length * (z * y).sqrt();
        let zc = (z / y).sqrt();
        let t = [[g.cosh(), zc * g.sinh()], [g.sinh() / zc, g.cosh()]];
        m = [
            [m[0][0] * t[0][0] + m[0][1] * t[1][0], m[0][0] * t[0][1] + m[0][1] * t[1][1]],
            [m[1][0] * t[0][0] + m[1][1] * t[1][0], m[1][0] * t[0][1] + m[1][1] * t[1][1]],
        ];
    }
    let ar = d.bladder_area * d.arm;
    let joint = 2.0 * ar / (d.inertia * s * s + d.viscous_friction * s + d.stiffness);
    let load = s * d.bladder_compliance + s * ar * joint;
    let denominator = (m[0][0] + m[0][1] * load) + d.source_resistance * (m[1][0] + m[1][1] * load);
    // The source drives the differential mode at half the commanded difference.
    0.5 * joint / denominator
}

/// [`bladder_joint_response`] at `freqs` as frequency-response points (gain in rad/Pa or m/Pa,
/// phase unwrapped across the sweep as [`crate::analysis::frequency_response`] unwraps it).
pub fn bladder_joint_points(
    h: &HydraulicDescription,
    d: &BladderJointDescription,
    freqs: &[f64],
) -> Vec<crate::analysis::FrequencyPoint> {
    let mut out: Vec<crate::analysis::FrequencyPoint> = Vec::with_capacity(freqs.len());
    for &hz in freqs {
        let r = bladder_joint_response(h, d, hz);
        let phase = out.last().map_or(r.arg(), |prev| crate::analysis::unwrap_phase(prev.phase, r.arg()));
        out.push(crate::analysis::FrequencyPoint { hz, gain: r.norm(), phase });
    }
    out
}
