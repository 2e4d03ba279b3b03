//! The hydraulic lines of the millirobot, Sec. IV-A: the speed of pressure waves in a fluid-filled
//! elastic tube, the transit time of each tube section, and the lines and bladders that drive the
//! wrist roll and the gripper, by the transmission-line method or the reference ladder.
//!
//! Eq. (43) (the paper's \[24\], D. N. Roy, *Applied Fluid Mechanics*, 1988), neglecting viscous
//! effects: `c = sqrt((K / rho) / (1 + K d / (E t)))`.

use crate::description::{HydraulicDescription, LineModel, TubeSectionDescription};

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
/// **Line**, by `plant.hydraulic.line_model` (`docs/plant.md`):
/// - `tlm`, the transmission-line method (Krus, Weddfelt and Palmberg, *J. Dyn. Sys. Meas.
///   Control* 116, 1994): each tube section is a few lossless elements, each a pair of delay lines
///   of whole steps carrying the wave variables `p + Zc q` and `p - Zc q`, with the characteristic
///   impedance `Zc` and the transit of eq. (43) (`Zc` set so that each section's compliance
///   `A L / (rho c^2)` is exact once its transit is rounded to whole steps). The laminar friction,
///   steady and frequency-dependent ([`crate::line_theory`]: Zielke's weighting function as a sum
///   of exponentials), is lumped at the elements' ends, as Johnston does for the transmission-line
///   method (*J. Dyn. Sys. Meas. Control* 128, 2006). Each step reads and writes one value per
///   delay line and updates a few friction states: a cost that does not grow with the line's
///   length or with a finer step.
/// - `segmented`, the reference: each section cut into segments of transit at least twice the
///   step, segment inertance `rho dx / A`, laminar (Poiseuille) resistance `128 mu dx / (pi d^4)`,
///   and wall-and-fluid compliance `A dx / (rho c^2)` with `c` from eq. (43); a Kelvin-Voigt wall
///   adds a loss `p = (V + tau_w dV/dt) / C` at each node.
///
/// The source end is the manifold's commanded pressure behind its diaphragm, through the
/// manifold's flow resistance.
///
/// **Bladders.** Driven at `p0 + delta` and `p0 - delta`, the pair's common mode carries no
/// torque, so only the differential mode is simulated, on one line: the bladder's fluid volume is
/// `V = C_b delta + A r theta` (the joint's motion displaces fluid), and the joint feels
/// `2 delta A r`. The tube-bladder RC lag of the paper is the line's resistance charging the
/// bladder's compliance (and the volume the joint sweeps).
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
    /// The line's model.
    line: Line,
}

#[derive(Clone, Debug)]
enum Line {
    Tlm(Tlm),
    Segmented(Ladder),
}

/// The reference ladder of lumped segments.
#[derive(Clone, Debug)]
struct Ladder {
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
    segments: usize,
    /// Segments per tube section.
    per_section: Vec<usize>,
}

/// One lossless transmission-line element: two delay lines of `delay` steps.
#[derive(Clone, Copy, Debug)]
struct Element {
    /// Transit in steps.
    delay: usize,
    /// Characteristic impedance (Pa s / m^3).
    z: f64,
    /// Where its two delay lines start in the state's wave buffer: the rightward line (towards the
    /// bladder) at `offset`, the leftward at `offset + delay`.
    offset: usize,
}

/// The friction lumped at one node of the element chain (the source end, each junction, the
/// bladder end): `dp(t) = h + r q(t)`, `h` from its states.
#[derive(Clone, Copy, Debug)]
struct FrictionNode {
    /// The whole instantaneous impedance the node's flow sees (Pa s / m^3): the friction's (the
    /// steady resistance and the unsteady terms' share), the source's resistance at the source
    /// end, and the characteristic impedances of the elements on either side.
    total: f64,
    /// `1 / total`.
    inverse: f64,
    /// The unsteady terms' instantaneous share `sum kappa m_i b_i`, applied to the last flow.
    s: f64,
    /// How many exponential terms the node has: the nodes' terms follow one another in the
    /// model's `terms` and the state's `friction`, in the nodes' order.
    terms: usize,
}

/// One exponential term of the unsteady friction: `y <- a y + b (q - q_old)`, `dp += g y`.
#[derive(Clone, Copy, Debug)]
struct Term {
    a: f64,
    b: f64,
    /// `kappa m a`: the term's pressure per state, one step on.
    g: f64,
}

/// The transmission-line model of a line.
#[derive(Clone, Debug)]
struct Tlm {
    elements: Vec<Element>,
    /// One more than the elements: node k is before element k; the last is the bladder's.
    nodes: Vec<FrictionNode>,
    terms: Vec<Term>,
    /// The length of the state's wave buffer.
    waves: usize,
    /// Elements per tube section.
    per_section: Vec<usize>,
}

/// The state of a bladder joint.
#[derive(Clone, Debug, PartialEq)]
pub struct BladderJointState {
    /// The line's state.
    line: LineState,
    /// Joint position (rad or m).
    pub position: f64,
    /// Joint velocity.
    pub velocity: f64,
    /// A leak at the bladders (m^3/(s Pa)): 0 for a sound line; a fault to inject.
    pub leak: f64,
}

#[derive(Clone, Debug, PartialEq)]
enum LineState {
    Tlm {
        /// Every element's two delay lines, in the elements' order.
        waves: Vec<f64>,
        /// Each element's read-and-write position in its delay lines.
        cursor: Vec<usize>,
        /// The friction's exponential states.
        friction: Vec<f64>,
        /// Each node's flow of the last step (m^3/s, towards the bladder).
        flow: Vec<f64>,
        /// The bladder's fluid volume relative to rest (m^3).
        volume: f64,
        /// The differential-mode pressure at the bladder (Pa).
        pressure: f64,
    },
    Segmented {
        /// Flow into each segment (m^3/s); index 0 unused.
        flow: Vec<f64>,
        /// Fluid volume stored at each node relative to rest (m^3); index 0 unused.
        volume: Vec<f64>,
        /// Differential-mode pressure `delta` at each node (Pa); node 0 is the source.
        pressure: Vec<f64>,
    },
}

impl BladderJointState {
    /// The differential-mode pressure `delta` at the bladders (Pa).
    pub fn bladder_pressure(&self) -> f64 {
        match &self.line {
            LineState::Tlm { pressure, .. } => *pressure,
            LineState::Segmented { pressure, .. } => pressure[pressure.len() - 1],
        }
    }

    /// Differential pressure across the bladder pair, `p1 - p2 = 2 delta` at the bladders (Pa).
    pub fn bladder_differential(&self) -> f64 {
        2.0 * self.bladder_pressure()
    }

    /// Every number the line's state holds (waves, friction states, flows, volumes, pressures),
    /// for checks on the state as a whole.
    pub fn line_values(&self) -> Vec<f64> {
        match &self.line {
            LineState::Tlm { waves, friction, flow, volume, pressure, .. } => {
                waves.iter().chain(friction).chain(flow).chain([volume, pressure]).copied().collect()
            }
            LineState::Segmented { flow, volume, pressure } => {
                flow.iter().chain(volume).chain(pressure).copied().collect()
            }
        }
    }

    /// The energy stored in the line's travelling waves, `sum w^2 dt / (4 Zc)` over every delay
    /// line (J), for the transmission-line model; `None` for the segmented one.
    pub fn wave_energy(&self, m: &BladderJointModel) -> Option<f64> {
        let (Line::Tlm(t), LineState::Tlm { waves, .. }) = (&m.line, &self.line) else { return None };
        let e = t.elements.iter().map(|e| {
            let sum: f64 = waves[e.offset..e.offset + 2 * e.delay].iter().map(|w| w * w).sum();
            sum * m.dt / (4.0 * e.z)
        });
        Some(e.sum())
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

/// The largest steady resistance of one transmission-line element, as a fraction of its
/// characteristic impedance: friction lumped at the ends of longer elements misplaces the loss
/// along the line (`docs/plant.md` gives the measured agreement with the exact theory).
const TLM_ELEMENT_LOSS: f64 = 0.05;

/// See [`Tlm::settle`]: the friction states are flows (m^3/s), and a flow under 1e-40 m^3/s moves
/// nothing.
const SUBNORMAL_GUARD: f64 = 1e-40;

impl BladderJointModel {
    /// Builds the line and joint with the line model the description names, refusing a step that
    /// would be unstable.
    pub fn new(
        name: &str,
        h: &HydraulicDescription,
        d: crate::description::BladderJointDescription,
        dt: f64,
    ) -> Result<Self, LineStepTooLarge> {
        Self::with_line_model(name, h, h.line_model, d, dt)
    }

    /// Builds the line and joint with the given line model.
    pub fn with_line_model(
        name: &str,
        h: &HydraulicDescription,
        model: LineModel,
        d: crate::description::BladderJointDescription,
        dt: f64,
    ) -> Result<Self, LineStepTooLarge> {
        check_joint(name, &d, dt)?;
        let line = match model {
            LineModel::Segmented => Line::Segmented(Ladder::new(name, h, &d, dt)?),
            LineModel::Tlm => Line::Tlm(Tlm::new(name, h, &d, dt, true)?),
        };
        Ok(Self { d, dt, line })
    }

    /// The transmission-line model with only the steady (Poiseuille) friction of the reference
    /// ladder: the method's own difference from the ladder, apart from the frequency-dependent
    /// friction it adds (`docs/plant.md`).
    pub fn tlm_with_steady_friction(
        name: &str,
        h: &HydraulicDescription,
        d: crate::description::BladderJointDescription,
        dt: f64,
    ) -> Result<Self, LineStepTooLarge> {
        check_joint(name, &d, dt)?;
        Ok(Self { d, dt, line: Line::Tlm(Tlm::new(name, h, &d, dt, false)?) })
    }

    /// The line model in use.
    pub fn line_model(&self) -> LineModel {
        match self.line {
            Line::Tlm(_) => LineModel::Tlm,
            Line::Segmented(_) => LineModel::Segmented,
        }
    }

    /// Transmission-line elements per tube section (`tlm`) or segments per section (`segmented`).
    pub fn elements_per_section(&self) -> Vec<usize> {
        match &self.line {
            Line::Tlm(t) => t.per_section.clone(),
            Line::Segmented(l) => l.per_section.clone(),
        }
    }

    /// A state at rest at position `x`, with no pressure.
    pub fn rest(&self, x: f64) -> BladderJointState {
        let ar = self.d.bladder_area * self.d.arm;
        let line = match &self.line {
            Line::Tlm(t) => LineState::Tlm {
                waves: vec![0.0; t.waves],
                cursor: vec![0; t.elements.len()],
                friction: vec![0.0; t.terms.len()],
                flow: vec![0.0; t.nodes.len()],
                volume: ar * x,
                pressure: 0.0,
            },
            Line::Segmented(l) => {
                let n = l.segments + 1;
                let mut volume = vec![0.0; n];
                // The bladder's fluid volume that holds the joint at x with no pressure.
                volume[n - 1] = ar * x;
                LineState::Segmented { flow: vec![0.0; n], volume, pressure: vec![0.0; n] }
            }
        };
        BladderJointState { line, position: x, velocity: 0.0, leak: 0.0 }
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
    /// torque or force `f_ext`: the line to the bladder's new pressure against the joint's old
    /// position, then the joint (semi-implicit Euler).
    #[inline]
    pub fn step(&self, s: &mut BladderJointState, dp_cmd: f64, f_ext: f64) {
        let source = 0.5 * dp_cmd.clamp(-self.d.supply_pressure, self.d.supply_pressure);
        let swept = self.d.bladder_area * self.d.arm * s.position;
        let p = match (&self.line, &mut s.line) {
            (Line::Tlm(t), LineState::Tlm { waves, cursor, friction, flow, volume, pressure }) => {
                let p = t.step(&self.d, self.dt, waves, cursor, friction, flow, volume, source, swept, s.leak);
                *pressure = p;
                p
            }
            (Line::Segmented(l), LineState::Segmented { flow, volume, pressure }) => {
                l.step(self.dt, flow, volume, pressure, source, swept, s.leak)
            }
            _ => unreachable!("a state is made by its own model's rest()"),
        };
        let d = &self.d;
        let f = self.bladder_force(p) - d.stiffness * s.position - d.viscous_friction * s.velocity
            + self.end_stop(s.position, s.velocity)
            + f_ext;
        s.velocity += self.dt * f / d.inertia;
        s.position += self.dt * s.velocity;
    }
}

/// The joint on its end stops and on the fluid in the bladder must be slow enough for the step.
fn check_joint(name: &str, d: &crate::description::BladderJointDescription, dt: f64) -> Result<(), LineStepTooLarge> {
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
    Ok(())
}

/// A section's geometry: area, wave speed, compliance and steady resistance per metre.
struct SectionLine {
    area: f64,
    c: f64,
    transit: f64,
    radius: f64,
}

fn section_line(h: &HydraulicDescription, s: &TubeSectionDescription) -> SectionLine {
    let c = wave_speed(h.bulk_modulus, h.density, s.d_over_t, s.youngs_modulus);
    let radius = s.inner_diameter / 2.0;
    SectionLine { area: std::f64::consts::PI * radius * radius, c, transit: s.length / c, radius }
}

impl Ladder {
    fn new(
        name: &str,
        h: &HydraulicDescription,
        d: &crate::description::BladderJointDescription,
        dt: f64,
    ) -> Result<Self, LineStepTooLarge> {
        let mut dt_over_l = vec![0.0];
        let mut resist = vec![0.0];
        let mut seg_c = vec![0.0];
        let mut seg_tau = vec![0.0];
        let mut per_section = vec![];
        for (i, s) in h.sections.iter().enumerate() {
            let SectionLine { area, c, transit, .. } = section_line(h, s);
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
            let l_seg = h.density * dx / area;
            let r_seg = 128.0 * h.viscosity * dx / (std::f64::consts::PI * s.inner_diameter.powi(4));
            let c_seg = area * dx / (h.density * c * c);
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
        Ok(Self { drive, resist, wall_loss, inv_c, tau_w, segments, per_section })
    }

    /// One pass over the line: segment k's flow is updated from the old pressures at its ends, and
    /// node k - 1's pressure as soon as both its flows are new (semi-implicit Euler). Returns the
    /// bladder's pressure.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn step(&self, dt: f64, q: &mut [f64], v: &mut [f64], p: &mut [f64], source: f64, swept: f64, leak: f64) -> f64 {
        let n = self.segments;
        let (q, v, p) = (&mut q[..=n], &mut v[..=n], &mut p[..=n]);
        let (a, r, ic, tw) = (&self.drive[..=n], &self.resist[..=n], &self.inv_c[..=n], &self.tau_w[..=n]);
        p[0] = source;
        q[1] = q[1] * r[1] + a[1] * (p[0] - p[1]);
        for k in 2..=n {
            q[k] = q[k] * r[k] + a[k] * (p[k - 1] - p[k]);
            let j = k - 1;
            let dv = q[j] - q[k];
            v[j] += dt * dv;
            p[j] = if self.wall_loss { (v[j] + tw[j] * dv) * ic[j] } else { v[j] * ic[j] };
        }
        v[n] += dt * (q[n] - leak * p[n]);
        p[n] = (v[n] - swept) * ic[n];
        p[n]
    }
}

impl Tlm {
    fn new(
        name: &str,
        h: &HydraulicDescription,
        d: &crate::description::BladderJointDescription,
        dt: f64,
        unsteady: bool,
    ) -> Result<Self, LineStepTooLarge> {
        let (fit, _) = crate::line_theory::friction_fit();
        let weights: Vec<f64> = fit.iter().map(|m| if unsteady { *m } else { 0.0 }).collect();
        let nu = h.viscosity / h.density;
        // Each element: its section and its length, for the friction at its ends.
        let mut elements = vec![];
        let mut spans: Vec<(usize, f64)> = vec![];
        let mut per_section = vec![];
        let mut offset = 0;
        for (i, s) in h.sections.iter().enumerate() {
            let SectionLine { area, c, transit, .. } = section_line(h, s);
            if s.wall_retardation_time != 0.0 {
                return Err(LineStepTooLarge {
                    joint: name.into(),
                    what: format!(
                        "the wall loss of tube section `{}`, which the transmission-line model does not simulate",
                        s.name
                    ),
                    detail: format!(
                        "tau_w = {} s; set it to 0 or choose line_model = \"segmented\"",
                        s.wall_retardation_time
                    ),
                    key: format!("plant.hydraulic.sections[{i}].wall_retardation_time"),
                    dt,
                });
            }
            let steps = (transit / dt).round() as usize;
            if steps == 0 {
                return Err(LineStepTooLarge {
                    joint: name.into(),
                    what: format!("the wave transit of tube section `{}`", s.name),
                    detail: format!("{transit:.3e} s, under half a step"),
                    key: format!("plant.hydraulic.sections[{i}].length"),
                    dt,
                });
            }
            let z0 = h.density * c / area;
            let resistance = 128.0 * h.viscosity * s.length / (std::f64::consts::PI * s.inner_diameter.powi(4));
            let count = ((resistance / (TLM_ELEMENT_LOSS * z0)).ceil() as usize).clamp(1, steps);
            // The section's compliance kept exact with its transit in whole steps.
            let compliance = area * s.length / (h.density * c * c);
            let z = steps as f64 * dt / compliance;
            for j in 0..count {
                let delay = steps / count + usize::from(j < steps % count);
                elements.push(Element { delay, z, offset });
                spans.push((i, s.length * delay as f64 / steps as f64));
                offset += 2 * delay;
            }
            per_section.push(count);
        }
        // Node k joins element k - 1's far half and element k's near half.
        let mut nodes = vec![];
        let mut terms = vec![];
        for k in 0..=elements.len() {
            let mut halves: Vec<(usize, f64)> = vec![];
            for e in [k.checked_sub(1), (k < elements.len()).then_some(k)].into_iter().flatten() {
                let (sec, len) = spans[e];
                match halves.iter_mut().find(|(s, _)| *s == sec) {
                    Some(part) => part.1 += 0.5 * len,
                    None => halves.push((sec, 0.5 * len)),
                }
            }
            let first = terms.len();
            let (mut r, mut s_sum) = (0.0, 0.0);
            for (sec, len) in halves {
                let geo = section_line(h, &h.sections[sec]);
                let a = geo.area;
                r += 8.0 * h.viscosity * len / (a * geo.radius * geo.radius);
                let kappa = 4.0 * h.viscosity * len / (a * geo.radius * geo.radius);
                for (n_i, m_i) in crate::line_theory::FRICTION_POLES.iter().zip(&weights) {
                    let lambda_dt = n_i * nu / (geo.radius * geo.radius) * dt;
                    let a_i = (-lambda_dt).exp();
                    let b_i = if lambda_dt > 1e-12 { (1.0 - a_i) / lambda_dt } else { 1.0 };
                    // A term that forgets within a step is only its instantaneous share.
                    if a_i > 1e-9 && *m_i != 0.0 {
                        terms.push(Term { a: a_i, b: b_i, g: kappa * m_i * a_i });
                    }
                    s_sum += kappa * m_i * b_i;
                }
            }
            r += s_sum;
            // The impedance the node's flow sees: the friction, the source's resistance, and the
            // elements on either side.
            let mut total = r;
            if k == 0 {
                total += d.source_resistance;
            }
            if k > 0 {
                total += elements[k - 1].z;
            }
            if k < elements.len() {
                total += elements[k].z;
            }
            nodes.push(FrictionNode { total, inverse: 1.0 / total, s: s_sum, terms: terms.len() - first });
        }
        Ok(Self { elements, nodes, terms, waves: offset, per_section })
    }

    /// One node's friction: its terms and states, taken off the front of the model's and the
    /// state's (the nodes' terms are contiguous, in the nodes' order), so that each node's slices
    /// are cut once a step rather than indexed by range for the history and again for the settling.
    #[inline]
    fn node_friction<'t, 'y>(
        &self,
        k: usize,
        terms: &mut &'t [Term],
        states: &mut &'y mut [f64],
    ) -> (&'t [Term], &'y mut [f64]) {
        let n = self.nodes[k].terms;
        let (t, rest) = terms.split_at(n);
        *terms = rest;
        let (y, rest) = std::mem::take(states).split_at_mut(n);
        *states = rest;
        (t, y)
    }

    /// The friction's history term at node `k`, from its terms and states and its last flow.
    #[inline]
    fn history(&self, k: usize, terms: &[Term], states: &[f64], flow: &[f64]) -> f64 {
        let h: f64 = terms.iter().zip(states).map(|(t, y)| t.g * y).sum();
        h - self.nodes[k].s * flow[k]
    }

    /// The friction's states at node `k` after the node's new flow `q`.
    #[inline]
    fn settle(k: usize, terms: &[Term], states: &mut [f64], flow: &mut [f64], q: f64) {
        let dq = q - flow[k];
        for (t, y) in terms.iter().zip(states) {
            // A state that decays towards zero would become subnormal, and each operation on it
            // a hundred times slower; adding and taking away `SUBNORMAL_GUARD` leaves any state
            // above 1e-24 m^3/s exactly as it was, moves a smaller one by at most 1e-56 m^3/s, and
            // rounds what would be subnormal to zero.
            *y = (t.a * *y + t.b * dq + SUBNORMAL_GUARD) - SUBNORMAL_GUARD;
        }
        flow[k] = q;
    }

    /// One step: every wave arriving at a node this step left its other end a transit ago, so the
    /// nodes are solved one by one, each from its arriving waves and its friction's history, and
    /// each sends its new waves into its delay lines. Returns the bladder's pressure.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        d: &crate::description::BladderJointDescription,
        dt: f64,
        waves: &mut [f64],
        cursor: &mut [usize],
        friction: &mut [f64],
        flow: &mut [f64],
        volume: &mut f64,
        source: f64,
        swept: f64,
        leak: f64,
    ) -> f64 {
        let last = self.elements.len() - 1;
        let (mut terms, mut states) = (&self.terms[..], friction);
        // Each element's two delay lines, cut off the front of the buffer in the elements' order:
        // node k reads element k's leftward wave and its rightward one at the element's cursor
        // and writes the new rightward wave there; node k + 1 writes the new leftward wave into
        // the slot node k read it from.
        let mut rest: &mut [f64] = waves;
        let mut pending: Option<&mut f64> = None;
        let (mut arriving, mut z_prev) = (0.0, 0.0);
        for (k, (e, c)) in self.elements.iter().zip(cursor.iter()).enumerate() {
            let (line, tail) = std::mem::take(&mut rest).split_at_mut(2 * e.delay);
            rest = tail;
            let (right, left) = line.split_at_mut(e.delay);
            let (right, left) = (&mut right[*c], &mut left[*c]);
            let back = *left;
            let (t, y) = self.node_friction(k, &mut terms, &mut states);
            // The source end: p_source - (R_s + friction) q = c + Zc q; a junction: the wave
            // arriving from the element before in place of the source.
            let drive = if k == 0 { source } else { arriving };
            let q = (drive - self.history(k, t, y, flow) - back) * self.nodes[k].inverse;
            Self::settle(k, t, y, flow, q);
            if let Some(slot) = pending {
                *slot = arriving - 2.0 * z_prev * q;
            }
            // The wave arriving at this element's far end, read before this step's wave replaces it.
            arriving = *right;
            *right = back + 2.0 * e.z * q;
            pending = Some(left);
            z_prev = e.z;
        }
        // The bladder end: the bladder's volume and the line's last flow solved together.
        let k = last + 1;
        let zt = self.nodes[k].total;
        let (t, y) = self.node_friction(k, &mut terms, &mut states);
        let drive = arriving - self.history(k, t, y, flow);
        let p = (*volume - swept + dt * drive / zt) / (d.bladder_compliance + dt / zt + dt * leak);
        let q = (drive - p) / zt;
        *volume += dt * (q - leak * p);
        Self::settle(k, t, y, flow, q);
        if let Some(slot) = pending {
            *slot = arriving - 2.0 * z_prev * q;
        }
        for (c, e) in cursor.iter_mut().zip(&self.elements) {
            *c += 1;
            if *c == e.delay {
                *c = 0;
            }
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed, lossless line (no viscosity, a closed source valve, a rigid bladder): its waves
    /// scatter at the junction of the thick and thin tubes (impedances a hundred times apart) and
    /// reflect at both ends, and the energy they carry, `sum w^2 dt / (4 Zc)`, stays the same.
    #[test]
    fn a_closed_lossless_line_keeps_its_energy_to_rounding() {
        let robot = fulcrum_kinematics::RobotDescription::berkeley_ucsf_1999();
        let plant = crate::Plant::new(&robot).unwrap();
        let mut h = plant.description.hydraulic.clone();
        h.viscosity = 0.0;
        let mut d = plant.description.roll;
        d.source_resistance = f64::INFINITY;
        d.bladder_compliance = 0.0;
        let dt = plant.description.dt;
        let tlm = Tlm::new("roll", &h, &d, dt, true).unwrap();
        assert!(tlm.elements.len() >= 2 && tlm.elements.first().unwrap().z < 0.1 * tlm.elements.last().unwrap().z);
        // Random waves in every delay line.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut waves: Vec<f64> = (0..tlm.waves)
            .map(|_| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                (seed >> 11) as f64 / (1u64 << 53) as f64 * 2e4 - 1e4
            })
            .collect();
        let energy = |w: &[f64]| -> f64 {
            tlm.elements
                .iter()
                .map(|e| w[e.offset..e.offset + 2 * e.delay].iter().map(|x| x * x).sum::<f64>() * dt / (4.0 * e.z))
                .sum()
        };
        let e0 = energy(&waves);
        let mut cursor = vec![0; tlm.elements.len()];
        let mut friction = vec![0.0; tlm.terms.len()];
        let mut flow = vec![0.0; tlm.nodes.len()];
        let mut volume = 0.0;
        for _ in 0..20_000 {
            tlm.step(&d, dt, &mut waves, &mut cursor, &mut friction, &mut flow, &mut volume, 0.0, 0.0, 0.0);
        }
        let e1 = energy(&waves);
        assert!(e0 > 0.0 && ((e1 - e0) / e0).abs() < 1e-12, "energy {e0} J, then {e1} J");
    }
}
