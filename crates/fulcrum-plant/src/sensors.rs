//! Sensors of the slave (Sec. IV-B, V): incremental encoders on the motors, and the analog
//! position sensors of the hydraulic joints, with a nonlinear characteristic, noise, drift and
//! an ADC; and the compensation of the nonlinearity as a calibration that a controller applies.
//!
//! Noise is drawn from a seeded PCG stream carried in the sensor's state: the same seed gives
//! the same readings, bit for bit.

use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// An incremental (quadrature) encoder on a motor shaft.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderDescription {
    /// Counts per motor revolution (after quadrature decoding).
    pub counts_per_rev: u32,
}

impl EncoderDescription {
    /// The reading of a motor at `motor_angle` (rad): the count, truncated towards minus infinity.
    #[inline]
    pub fn count(&self, motor_angle: f64) -> i64 {
        (motor_angle * self.counts_per_rev as f64 / std::f64::consts::TAU).floor() as i64
    }

    /// The joint position a controller computes from a count, through the transmission `ratio`.
    #[inline]
    pub fn joint_position(&self, count: i64, ratio: f64) -> f64 {
        count as f64 * std::f64::consts::TAU / self.counts_per_rev as f64 * ratio
    }
}

/// An analog position sensor: `v = v0 + gain (x + c2 x^2 + c3 x^3) + drift + noise`, read by an ADC.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AnalogSensorDescription {
    /// Output at `x = 0` (V).
    pub offset: f64,
    /// Slope at `x = 0` (V per rad or per m).
    pub gain: f64,
    /// Quadratic coefficient of the characteristic (per rad or per m).
    pub c2: f64,
    /// Cubic coefficient of the characteristic (per rad^2 or per m^2).
    pub c3: f64,
    /// Standard deviation of the white noise on the output (V).
    pub noise_std: f64,
    /// Random-walk drift of the output (V per sqrt(s)).
    pub drift_per_sqrt_s: f64,
    /// ADC resolution (bits) over its input range.
    pub adc_bits: u32,
    /// ADC input range `[min, max]` (V).
    pub adc_range: [f64; 2],
}

/// The changing part of an analog sensor: its noise stream and accumulated drift.
#[derive(Clone, Debug, PartialEq)]
pub struct AnalogSensorState {
    rng: Pcg64,
    /// Accumulated drift (V).
    pub drift: f64,
}

impl AnalogSensorDescription {
    /// A sensor state whose noise is the stream `seed`.
    pub fn state(&self, seed: u64) -> AnalogSensorState {
        AnalogSensorState { rng: Pcg64::seed_from_u64(seed), drift: 0.0 }
    }

    /// The noise-free characteristic `v(x)` (V).
    #[inline]
    pub fn characteristic(&self, x: f64) -> f64 {
        self.offset + self.gain * (x + self.c2 * x * x + self.c3 * x * x * x)
    }

    /// One reading at true position `x`, `dt` after the previous one: characteristic, drift,
    /// noise, then the ADC (clipped to its range, quantised).
    pub fn read(&self, s: &mut AnalogSensorState, x: f64, dt: f64) -> f64 {
        s.drift += self.drift_per_sqrt_s * dt.sqrt() * standard_normal(&mut s.rng);
        let v = self.characteristic(x) + s.drift + self.noise_std * standard_normal(&mut s.rng);
        self.adc(v)
    }

    /// The ADC: clip to the range and quantise to `adc_bits`.
    #[inline]
    pub fn adc(&self, v: f64) -> f64 {
        let [lo, hi] = self.adc_range;
        let q = (hi - lo) / ((1u64 << self.adc_bits) - 1) as f64;
        lo + ((v.clamp(lo, hi) - lo) / q).round() * q
    }
}

/// A standard normal deviate (Box-Muller).
#[inline]
pub fn standard_normal(rng: &mut Pcg64) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Degree of the calibration polynomial (the inverse of a cubic characteristic is not a cubic).
pub const CALIBRATION_DEGREE: usize = 5;

/// The compensation of a sensor's nonlinearity (Sec. IV-B): `x = sum a_k u^k`, `u` the reading
/// centred and scaled to the sweep, fitted by least squares to a calibration sweep of
/// (reading, true position) pairs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Calibration {
    /// Coefficients `a_0 .. a_5`.
    pub coefficients: [f64; CALIBRATION_DEGREE + 1],
    /// Centre of the readings (V).
    pub centre: f64,
    /// Half-span of the readings (V).
    pub scale: f64,
}

impl Calibration {
    /// Fits the inverse polynomial to `(reading, position)` pairs; `None` if they do not
    /// determine it.
    pub fn fit(pairs: &[(f64, f64)]) -> Option<Self> {
        const N: usize = CALIBRATION_DEGREE + 1;
        let (lo, hi) = pairs.iter().fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p.0), h.max(p.0)));
        let centre = 0.5 * (lo + hi);
        let scale = (0.5 * (hi - lo)).max(f64::MIN_POSITIVE);
        let mut ata = SMatrix::<f64, N, N>::zeros();
        let mut atb = SVector::<f64, N>::zeros();
        for &(v, x) in pairs {
            let u = (v - centre) / scale;
            let row = SVector::<f64, N>::from_fn(|k, _| u.powi(k as i32));
            ata += row * row.transpose();
            atb += row * x;
        }
        let a = ata.cholesky()?.solve(&atb);
        Some(Self { coefficients: std::array::from_fn(|k| a[k]), centre, scale })
    }

    /// Calibrates a sensor the way it is done on the bench: `n` positions across `range`, each read
    /// `averages` times and averaged.
    pub fn by_sweep(
        sensor: &AnalogSensorDescription,
        range: [f64; 2],
        n: usize,
        averages: usize,
        seed: u64,
    ) -> Option<Self> {
        let mut s = sensor.state(seed);
        let pairs: Vec<(f64, f64)> = (0..n)
            .map(|k| {
                let x = range[0] + (range[1] - range[0]) * k as f64 / (n - 1).max(1) as f64;
                let v = (0..averages).map(|_| sensor.read(&mut s, x, 0.0)).sum::<f64>() / averages as f64;
                (v, x)
            })
            .collect();
        Self::fit(&pairs)
    }

    /// The compensated position for a reading `v`.
    #[inline]
    pub fn position(&self, v: f64) -> f64 {
        let u = (v - self.centre) / self.scale;
        self.coefficients.iter().rev().fold(0.0, |acc, a| acc * u + a)
    }
}

/// The sensors of the slave, `[plant.sensors]` (validated with the rest of `[plant]`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsDescription {
    /// Encoder of each linear joint's motor.
    pub linear_encoder: EncoderDescription,
    /// Encoder of the tool-roll motor.
    pub tool_roll_encoder: EncoderDescription,
    /// Encoder of the wrist-yaw motor.
    pub wrist_yaw_encoder: EncoderDescription,
    /// Analog sensor of the wrist roll (rad): "Space restrictions prevented the use of a digital
    /// encoder for the roll axis, so an analog position sensor was employed" (Sec. V).
    pub roll_sensor: AnalogSensorDescription,
    /// Analog sensor of the gripper's jaw travel (m).
    pub gripper_sensor: AnalogSensorDescription,
}
