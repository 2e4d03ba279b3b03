//! The hydraulic lines of the millirobot, Sec. IV-A: the speed of pressure waves in a fluid-filled
//! elastic tube and the transit time of each tube section.
//!
//! Eq. (43) (the paper's \[24\], D. N. Roy, *Applied Fluid Mechanics*, 1988), neglecting viscous
//! effects: `c = sqrt((K / rho) / (1 + K d / (E t)))`.

use crate::description::{HydraulicDescription, TubeSectionDescription};

/// Eq. (43): pressure-wave speed (m/s) for bulk modulus `k` (Pa), density `rho` (kg/m^3), diameter
/// over wall thickness `d_over_t` and wall Young's modulus `e` (Pa).
pub fn wave_speed(k: f64, rho: f64, d_over_t: f64, e: f64) -> f64 {
    ((k / rho) / (1.0 + k * d_over_t / e)).sqrt()
}

/// The wave speed and transit time of one section.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SectionTransit {
    /// Section name.
    pub name: String,
    /// Wave speed by eq. (43) (m/s).
    pub wave_speed_m_s: f64,
    /// Length (m).
    pub length_m: f64,
    /// Transit time `length / c` (s).
    pub delay_s: f64,
}

/// The transit of every section of the line, in order, and their sum (s).
pub fn line_transit(h: &HydraulicDescription) -> (Vec<SectionTransit>, f64) {
    let sections: Vec<SectionTransit> = h.sections.iter().map(|s| section_transit(h, s)).collect();
    let total = sections.iter().map(|s| s.delay_s).sum();
    (sections, total)
}

fn section_transit(h: &HydraulicDescription, s: &TubeSectionDescription) -> SectionTransit {
    let c = wave_speed(h.bulk_modulus, h.density, s.d_over_t, s.youngs_modulus);
    SectionTransit { name: s.name.clone(), wave_speed_m_s: c, length_m: s.length, delay_s: s.length / c }
}

/// A joint moved by an antagonistic pair of bladders through a hydraulic line (Sec. II-B, IV-A):
/// the millirobot's wrist roll and its gripper.
///
/// **Line.** Each tube section is a lossy transmission line, cut into segments of transit time at
/// least twice the step: segment inertance `rho dx / A`, laminar (Poiseuille) resistance
/// `128 mu dx / (pi d^4)`, and wall-and-fluid compliance `A dx / (rho c^2)` with `c` from eq. (43),
/// so the pressure waves travel at the speed eq. (43) gives; a Kelvin-Voigt wall adds a loss
/// `p = (V + tau_w dV/dt) / C` at each node. The source end is the manifold's commanded pressure
/// behind its diaphragm, through the manifold's flow resistance.
///
/// **Bladders.** Driven at `p0 + delta` and `p0 - delta`, the pair's common mode carries no
/// torque, so only the differential mode is simulated, on one line: the last node is the bladder,
/// whose fluid volume is `V = (C_node + C_b) delta + A r theta` (the joint's motion displaces fluid),
/// and the joint feels `2 delta A r`. The tube-bladder RC lag of the paper is the line's
/// resistance charging the bladder's compliance (and the volume the joint sweeps).
///
/// **Joint.** `J theta'' = 2 delta A r - k theta - b theta' + end stops + external`.
///
/// Inputs: commanded differential pressure `p1 - p2` (Pa, clamped to the supply), external torque
/// or force. State: [`BladderJointState`].
#[derive(Clone, Debug)]
pub struct BladderJointModel {
    /// The joint's description.
    pub d: crate::description::BladderJointDescription,
    /// Integration step (s).
    pub dt: f64,
    /// Per segment k (1-based, index 0 unused): `(dt / L_k) / (1 + dt R_k / L_k)`.
    drive: Vec<f64>,
    /// Per segment: `1 / (1 + dt R_k / L_k)` (resistance taken implicitly).
    resist: Vec<f64>,
    /// Whether any section has wall loss.
    wall_loss: bool,
    /// Per node (index 0 is the source): `1 / C_k`; the last node includes the bladder.
    inv_c: Vec<f64>,
    /// Per node: wall retardation time.
    tau_w: Vec<f64>,
    /// Number of segments.
    pub segments: usize,
    /// Characteristic impedance `rho c / A` of the first section (Pa s/m^3).
    pub first_section_impedance: f64,
    /// Segments per tube section, in order.
    pub segments_per_section: Vec<usize>,
}

/// The state of a bladder joint.
#[derive(Clone, Debug, PartialEq)]
pub struct BladderJointState {
    /// Flow into each segment (m^3/s); index 0 unused.
    pub flow: Vec<f64>,
    /// Fluid volume stored at each node relative to rest (m^3); index 0 unused.
    pub volume: Vec<f64>,
    /// Differential-mode pressure `delta` at each node (Pa); node 0 is the source.
    pub pressure: Vec<f64>,
    /// Joint position (rad or m).
    pub position: f64,
    /// Joint velocity.
    pub velocity: f64,
    /// A leak at the bladders (m^3/(s Pa)): 0 for a sound line; a fault to inject.
    pub leak: f64,
}

impl BladderJointState {
    /// Differential pressure across the bladder pair, `p1 - p2 = 2 delta` at the bladders (Pa).
    pub fn bladder_differential(&self) -> f64 {
        2.0 * self.pressure[self.pressure.len() - 1]
    }
}

/// Why a line cannot be integrated with the given step.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{joint}: step dt = {dt} s is too coarse for {what} ({detail}); change `{key}` or the step")]
pub struct LineStepTooLarge {
    /// Which joint.
    pub joint: String,
    /// What is too fast.
    pub what: String,
    /// Numbers.
    pub detail: String,
    /// The parameter to change.
    pub key: String,
    /// The step.
    pub dt: f64,
}

impl BladderJointModel {
    /// Builds the line and joint, refusing a step that would be unstable.
    pub fn new(
        name: &str,
        h: &HydraulicDescription,
        d: crate::description::BladderJointDescription,
        dt: f64,
    ) -> Result<Self, LineStepTooLarge> {
        let mut dt_over_l = vec![0.0];
        let mut resist = vec![0.0];
        let mut seg_c = vec![0.0];
        let mut seg_tau = vec![0.0];
        let mut per_section = vec![];
        let mut z0 = 0.0;
        for (i, s) in h.sections.iter().enumerate() {
            let c = wave_speed(h.bulk_modulus, h.density, s.d_over_t, s.youngs_modulus);
            let transit = s.length / c;
            let n = ((transit / (2.0 * dt)).floor() as usize).max(1);
            let dx = s.length / n as f64;
            if dx / c < dt {
                return Err(LineStepTooLarge {
                    joint: name.into(),
                    what: format!("the wave transit of tube section `{}`", s.name),
                    detail: format!("{:.3e} s per segment", dx / c),
                    key: format!("plant.hydraulic.sections[{i}].length"),
                    dt,
                });
            }
            let area = std::f64::consts::PI * s.inner_diameter * s.inner_diameter / 4.0;
            let l_seg = h.density * dx / area;
            let r_seg = 128.0 * h.viscosity * dx / (std::f64::consts::PI * s.inner_diameter.powi(4));
            let c_seg = area * dx / (h.density * c * c);
            if i == 0 {
                z0 = h.density * c / area;
            }
            // An explicit Kelvin-Voigt term is stable while tau_w dt stays well below L C.
            if s.wall_retardation_time * dt > 0.25 * l_seg * c_seg {
                return Err(LineStepTooLarge {
                    joint: name.into(),
                    what: format!("the wall loss of tube section `{}`", s.name),
                    detail: format!(
                        "tau_w dt = {:.3e} s^2 > L C / 4 = {:.3e} s^2",
                        s.wall_retardation_time * dt,
                        0.25 * l_seg * c_seg
                    ),
                    key: format!("plant.hydraulic.sections[{i}].wall_retardation_time"),
                    dt,
                });
            }
            for j in 0..n {
                // The manifold's source resistance sits in front of the first segment.
                let r = if i == 0 && j == 0 { r_seg + d.source_resistance } else { r_seg };
                dt_over_l.push(dt / l_seg);
                resist.push(1.0 / (1.0 + dt * r / l_seg));
                seg_c.push(c_seg);
                seg_tau.push(s.wall_retardation_time);
            }
            per_section.push(n);
        }
        let segments = dt_over_l.len() - 1;
        // The joint on its end stops and on the fluid in the bladder must be slow enough too.
        let ar = d.bladder_area * d.arm;
        let fluid_spring = 2.0 * ar * ar / d.bladder_compliance;
        for (what, key, w) in [
            (
                "the joint on its end stops",
                "end_stop_stiffness",
                ((d.end_stop_stiffness + d.stiffness + fluid_spring) / d.inertia).sqrt(),
            ),
            ("the end-stop damping", "end_stop_damping", (d.end_stop_damping + d.viscous_friction) / d.inertia),
        ] {
            if w * dt > crate::axis::MAX_OMEGA_DT {
                return Err(LineStepTooLarge {
                    joint: name.into(),
                    what: what.to_string(),
                    detail: format!("omega dt = {:.3}, must be below {}", w * dt, crate::axis::MAX_OMEGA_DT),
                    key: format!("plant.{name}.{key}"),
                    dt,
                });
            }
        }
        // Node k sits between segments k and k + 1 and holds half of each.
        let mut inv_c = vec![0.0; segments + 1];
        let mut tau_w = vec![0.0; segments + 1];
        for k in 1..=segments {
            let next = if k < segments { seg_c[k + 1] } else { 0.0 };
            let mut c = 0.5 * (seg_c[k] + next);
            if k == segments {
                c += d.bladder_compliance;
            } else {
                tau_w[k] = 0.5 * (seg_tau[k] + seg_tau[k + 1]);
            }
            inv_c[k] = 1.0 / c;
        }
        let drive = dt_over_l.iter().zip(&resist).map(|(a, r)| a * r).collect();
        let wall_loss = tau_w.iter().any(|t| *t != 0.0);
        Ok(Self {
            d,
            dt,
            drive,
            resist,
            wall_loss,
            inv_c,
            tau_w,
            segments,
            first_section_impedance: z0,
            segments_per_section: per_section,
        })
    }

    /// A state at rest at position `x`, with no pressure.
    pub fn rest(&self, x: f64) -> BladderJointState {
        let n = self.segments + 1;
        let ar = self.d.bladder_area * self.d.arm;
        let mut volume = vec![0.0; n];
        // The bladder's fluid volume that holds the joint at x with no pressure.
        volume[n - 1] = ar * x;
        BladderJointState { flow: vec![0.0; n], volume, pressure: vec![0.0; n], position: x, velocity: 0.0, leak: 0.0 }
    }

    /// Force or torque of the bladder pair on the joint for a bladder pressure `delta` (Pa).
    #[inline]
    pub fn bladder_force(&self, delta: f64) -> f64 {
        2.0 * delta * self.d.bladder_area * self.d.arm
    }

    /// The end-stop force at `x`, `v`.
    #[inline]
    fn end_stop(&self, x: f64, v: f64) -> f64 {
        crate::axis::end_stop(x, v, self.d.range, self.d.end_stop_stiffness, self.d.end_stop_damping)
    }

    /// One fixed step with commanded differential pressure `dp_cmd = p1 - p2` (Pa) and external
    /// torque or force `f_ext`.
    ///
    /// One pass over the line: segment k's flow is updated from the old pressures at its ends, and
    /// node k - 1's pressure as soon as both its flows are new (semi-implicit Euler).
    #[inline]
    pub fn step(&self, s: &mut BladderJointState, dp_cmd: f64, f_ext: f64) {
        let dt = self.dt;
        let n = self.segments;
        let sup = self.d.supply_pressure;
        let (q, v, p) = (&mut s.flow[..=n], &mut s.volume[..=n], &mut s.pressure[..=n]);
        let (a, r, ic, tw) = (&self.drive[..=n], &self.resist[..=n], &self.inv_c[..=n], &self.tau_w[..=n]);
        p[0] = 0.5 * dp_cmd.clamp(-sup, sup);
        q[1] = q[1] * r[1] + a[1] * (p[0] - p[1]);
        for k in 2..=n {
            q[k] = q[k] * r[k] + a[k] * (p[k - 1] - p[k]);
            let j = k - 1;
            let dv = q[j] - q[k];
            v[j] += dt * dv;
            p[j] = if self.wall_loss { (v[j] + tw[j] * dv) * ic[j] } else { v[j] * ic[j] };
        }
        let ar = self.d.bladder_area * self.d.arm;
        v[n] += dt * (q[n] - s.leak * p[n]);
        p[n] = (v[n] - ar * s.position) * ic[n];
        let d = &self.d;
        let f = self.bladder_force(p[n]) - d.stiffness * s.position - d.viscous_friction * s.velocity
            + self.end_stop(s.position, s.velocity)
            + f_ext;
        s.velocity += dt * f / d.inertia;
        s.position += dt * s.velocity;
    }
}
