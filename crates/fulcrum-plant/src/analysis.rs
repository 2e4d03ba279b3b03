//! Measurements on simulated responses, as one makes them on the bench: step responses, a
//! first-order-plus-dead-time identification from a step, and frequency responses by sine
//! excitation.

/// A first-order-plus-dead-time fit `K e^{-sT} / (1 + s tau)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Fopdt {
    /// Dead time `T` (s).
    pub delay_s: f64,
    /// Time constant `tau` (s).
    pub time_constant_s: f64,
    /// Gain: final value over step size.
    pub gain: f64,
}

/// The first time `y` crosses `level` going up, by linear interpolation between samples `dt` apart.
pub fn crossing_time(y: &[f64], level: f64, dt: f64) -> Option<f64> {
    y.windows(2)
        .enumerate()
        .find(|(_, w)| w[0] < level && w[1] >= level)
        .map(|(k, w)| (k as f64 + (level - w[0]) / (w[1] - w[0])) * dt)
}

/// Sundaresan and Krishnaswamy's two-point method (1978): from the times `t1`, `t2` at which a
/// step response reaches 35.3 % and 85.3 % of its final value, `tau = 0.67 (t2 - t1)` and
/// `T = 1.3 t1 - 0.29 t2`. `y` starts at the step (t = 0) from rest at 0; its last sample is taken
/// as the final value.
pub fn two_point_fopdt(y: &[f64], dt: f64, step: f64) -> Option<Fopdt> {
    let fin = *y.last()?;
    if fin == 0.0 {
        return None;
    }
    let sign = fin.signum();
    let yn: Vec<f64> = y.iter().map(|v| v * sign / fin.abs()).collect();
    let t1 = crossing_time(&yn, 0.353, dt)?;
    let t2 = crossing_time(&yn, 0.853, dt)?;
    Some(Fopdt { delay_s: 1.3 * t1 - 0.29 * t2, time_constant_s: 0.67 * (t2 - t1), gain: fin / step })
}

/// One point of a frequency response.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FrequencyPoint {
    /// Frequency (Hz).
    pub hz: f64,
    /// Gain, output amplitude over input amplitude.
    pub gain: f64,
    /// Phase (rad), unwrapped across the sweep.
    pub phase: f64,
}

/// A sine excitation for [`frequency_response`].
#[derive(Clone, Copy, Debug)]
pub struct Excitation {
    /// Step of the simulation (s).
    pub dt: f64,
    /// Mean input.
    pub offset: f64,
    /// Input amplitude.
    pub amplitude: f64,
    /// Whole periods to let transients die before measuring.
    pub settle: usize,
    /// Whole periods to measure over.
    pub measure: usize,
}

/// The frequency response of a simulated system at each of `freqs` (Hz): for each, the system is
/// driven by `amplitude sin(2 pi f t)` about `offset` for `settle` whole periods, then the output's
/// first harmonic is measured by correlation over `measure` whole periods. `make` builds a system
/// at rest and `step` advances it by `dt` with an input and returns the output.
pub fn frequency_response<S>(
    freqs: &[f64],
    x: &Excitation,
    mut make: impl FnMut() -> S,
    mut step: impl FnMut(&mut S, f64) -> f64,
) -> Vec<FrequencyPoint> {
    let Excitation { dt, offset, amplitude, settle, measure } = *x;
    let mut out: Vec<FrequencyPoint> = Vec::with_capacity(freqs.len());
    for &f in freqs {
        let mut sys = make();
        let w = std::f64::consts::TAU * f;
        let per = 1.0 / f;
        let n_settle = (settle as f64 * per / dt).round() as usize;
        let n_measure = (measure as f64 * per / dt).round() as usize;
        // Settle around the offset first, so that the mean is removed from the measurement.
        for k in 0..n_settle {
            step(&mut sys, offset + amplitude * (w * k as f64 * dt).sin());
        }
        let (mut sc, mut cc, mut mean) = (0.0, 0.0, 0.0);
        let mut ys = Vec::with_capacity(n_measure);
        for k in n_settle..n_settle + n_measure {
            let t = k as f64 * dt;
            let y = step(&mut sys, offset + amplitude * (w * t).sin());
            ys.push((t, y));
            mean += y;
        }
        mean /= n_measure as f64;
        for (t, y) in ys {
            // The input sample that produced this output was applied at t (step semantics).
            sc += (y - mean) * (w * t).sin();
            cc += (y - mean) * (w * t).cos();
        }
        let a = 2.0 * sc / n_measure as f64;
        let b = 2.0 * cc / n_measure as f64;
        let gain = (a * a + b * b).sqrt() / amplitude;
        let mut phase = b.atan2(a);
        if let Some(prev) = out.last() {
            phase = unwrap_phase(prev.phase, phase);
        } else if phase > 0.5 {
            phase -= std::f64::consts::TAU;
        }
        out.push(FrequencyPoint { hz: f, gain, phase });
    }
    out
}

/// `phase` moved by whole turns to within half a turn of `previous` (rad): a sweep's phase
/// unwrapped point by point.
pub fn unwrap_phase(previous: f64, mut phase: f64) -> f64 {
    while phase > previous + std::f64::consts::PI {
        phase -= std::f64::consts::TAU;
    }
    while phase < previous - std::f64::consts::PI {
        phase += std::f64::consts::TAU;
    }
    phase
}

/// The largest gain (dB) and phase (rad) differences of response `a` from response `b`, point by
/// point, over the points up to `up_to_hz`.
pub fn largest_difference(a: &[FrequencyPoint], b: &[FrequencyPoint], up_to_hz: f64) -> (f64, f64) {
    a.iter().zip(b).filter(|(p, _)| p.hz <= up_to_hz + 1e-9).fold((0.0, 0.0), |(db, ph), (p, q)| {
        (f64::max(db, (20.0 * (p.gain / q.gain).log10()).abs()), f64::max(ph, (p.phase - q.phase).abs()))
    })
}

/// The -3 dB bandwidth (Hz): the first frequency at which the gain falls below `1/sqrt(2)` of the
/// gain at the lowest frequency, interpolated in log frequency.
pub fn bandwidth(resp: &[FrequencyPoint]) -> Option<f64> {
    let g0 = resp.first()?.gain;
    let level = g0 / std::f64::consts::SQRT_2;
    resp.windows(2).find(|w| w[0].gain >= level && w[1].gain < level).map(|w| {
        let (l0, l1) = (w[0].hz.ln(), w[1].hz.ln());
        let t = (w[0].gain - level) / (w[0].gain - w[1].gain);
        (l0 + t * (l1 - l0)).exp()
    })
}

/// Logarithmically spaced frequencies from `lo` to `hi` (Hz), `n` of them.
pub fn log_space(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n).map(|k| (lo.ln() + (hi.ln() - lo.ln()) * k as f64 / (n - 1).max(1) as f64).exp()).collect()
}

/// Fits `K e^{-sT} / (1 + s tau)` to a measured frequency response over the points up to `f_max`
/// (Hz), as a delay is read off open-loop frequency-response data: `tau` by least squares on the
/// magnitude (`(K/|H|)^2 - 1 = (omega tau)^2`, with `K` the lowest-frequency gain), then `T` by
/// least squares on the phase left after the lag (`-(phase + atan(omega tau)) = omega T`).
pub fn fit_fopdt_frequency(resp: &[FrequencyPoint], f_max: f64) -> Option<Fopdt> {
    let k = resp.first()?.gain;
    let pts: Vec<&FrequencyPoint> = resp.iter().filter(|p| p.hz <= f_max).collect();
    if pts.len() < 2 {
        return None;
    }
    let w = |p: &FrequencyPoint| std::f64::consts::TAU * p.hz;
    let (num, den) = pts.iter().fold((0.0, 0.0), |(n, d), p| {
        let w2 = w(p) * w(p);
        (n + w2 * ((k / p.gain).powi(2) - 1.0), d + w2 * w2)
    });
    let tau = (num / den).max(0.0).sqrt();
    let (num, den) =
        pts.iter().fold((0.0, 0.0), |(n, d), p| (n + w(p) * (-(p.phase + (w(p) * tau).atan())), d + w(p) * w(p)));
    Some(Fopdt { delay_s: num / den, time_constant_s: tau, gain: k })
}

/// The apparent dead time of a step response by the process-reaction-curve (tangent) method of
/// Ziegler and Nichols (1942): the tangent at the point of steepest rise meets the initial value
/// at the dead time. `y` starts at the step (t = 0) from rest at 0; samples are `dt` apart.
pub fn tangent_dead_time(y: &[f64], dt: f64) -> Option<f64> {
    let fin = *y.last()?;
    if fin == 0.0 || y.len() < 3 {
        return None;
    }
    let s = fin.signum();
    // Steepest rise, by central differences.
    let (k, slope) = (1..y.len() - 1)
        .map(|k| (k, s * (y[k + 1] - y[k - 1]) / (2.0 * dt)))
        .fold((0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
    if slope <= 0.0 {
        return None;
    }
    Some(k as f64 * dt - s * y[k] / slope)
}
