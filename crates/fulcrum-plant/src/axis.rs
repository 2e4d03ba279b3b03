//! One electromechanically actuated joint: a DC servo motor (armature resistance and inductance,
//! torque and back-EMF constants, rotor inertia, viscous and Coulomb friction, current and voltage
//! limits), a transmission (lead screw, reduction or direct drive, with efficiency), a rigid or
//! compliant coupling with backlash, and the load with its friction and end stops.
//!
//! Inputs: amplifier voltage command `u` (V), external force or torque on the joint `f_ext`
//! (N or N m, positive along the joint). State: [`AxisState`]. Output: the state.
//!
//! Integration, per fixed step `dt`: the armature current exactly (first order with the speed held
//! over the step), then the mechanics by semi-implicit Euler; Coulomb friction is applied as an
//! impulse that can stop a body but never reverse it (sticking is exact for a held load).

use crate::description::AxisDescription;

/// The immutable model of one axis.
#[derive(Clone, Copy, Debug)]
pub struct AxisModel {
    /// The description it was built from.
    pub d: AxisDescription,
    /// Joint limits `[min, max]`, where the end stops are.
    pub limits: [f64; 2],
    /// `exp(-dt R / L)`, precomputed.
    decay: f64,
    /// Integration step (s).
    pub dt: f64,
}

/// The state of one axis.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AxisState {
    /// Armature current (A).
    pub current: f64,
    /// Motor angle (rad); the motor-side joint coordinate is `ratio * motor_angle`.
    pub motor_angle: f64,
    /// Motor speed (rad/s).
    pub motor_speed: f64,
    /// Joint position (m or rad).
    pub position: f64,
    /// Joint velocity (m/s or rad/s).
    pub velocity: f64,
    /// Force or torque in the coupling, at the joint (N or N m).
    pub coupling_force: f64,
    /// Slip of a compliant coupling (a tendon slipping on its capstan), at the joint: the load's
    /// rest position moves by this from `ratio * motor_angle`. 0 for a sound transmission; a fault
    /// to inject.
    pub slip: f64,
}

/// Why an axis cannot be integrated with the given step.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "{axis}: step dt = {dt} s is too coarse for {what} (omega dt = {omega_dt:.3}, must be below {max}); use dt <= {suggested:.3e} s or soften `{key}`"
)]
pub struct StepTooLarge {
    /// Which axis.
    pub axis: String,
    /// Which mode is too fast.
    pub what: &'static str,
    /// The parameter to change.
    pub key: String,
    /// The step.
    pub dt: f64,
    /// The mode's `omega dt` (or `c dt / m` for damping).
    pub omega_dt: f64,
    /// The bound.
    pub max: f64,
    /// A step that would do.
    pub suggested: f64,
}

/// Largest `omega dt` accepted for an oscillatory mode (semi-implicit Euler is stable to 2).
pub const MAX_OMEGA_DT: f64 = 0.5;

impl AxisModel {
    /// Builds the model, refusing a step that would be unstable for these parameters. `section`
    /// is the description's section (`linear_joint`), `joint` the joint it drives (`l0`).
    pub fn new(
        section: &str,
        joint: &str,
        d: AxisDescription,
        limits: [f64; 2],
        dt: f64,
    ) -> Result<Self, StepTooLarge> {
        let m = Self { d, limits, decay: (-dt * d.motor.resistance / d.motor.inductance).exp(), dt };
        m.check_step(section, joint)?;
        Ok(m)
    }

    /// Motor inertia seen at the joint (kg or kg m^2).
    pub fn reflected_motor_inertia(&self) -> f64 {
        let n = self.d.transmission.ratio;
        self.d.motor.rotor_inertia / (n * n)
    }

    fn check_step(&self, name: &str, joint: &str) -> Result<(), StepTooLarge> {
        let (t, l) = (&self.d.transmission, &self.d.load);
        let jm = self.reflected_motor_inertia();
        let rigid = t.stiffness == 0.0;
        let stop_mass = if rigid { jm + l.inertia } else { l.inertia };
        let mut modes: Vec<(&'static str, String, f64)> = vec![];
        if !rigid {
            // Two masses on the coupling spring.
            let w = (t.stiffness * (1.0 / l.inertia + 1.0 / jm)).sqrt();
            modes.push(("the compliant coupling", format!("plant.{name}.transmission.stiffness"), w));
            modes.push((
                "the coupling damping",
                format!("plant.{name}.transmission.damping"),
                t.damping * (1.0 / l.inertia + 1.0 / jm),
            ));
        }
        modes.push((
            "the end stops",
            format!("plant.{name}.load.end_stop_stiffness"),
            (l.end_stop_stiffness / stop_mass).sqrt(),
        ));
        modes.push((
            "the end-stop damping",
            format!("plant.{name}.load.end_stop_damping"),
            l.end_stop_damping / stop_mass,
        ));
        for (what, key, w) in modes {
            if w * self.dt > MAX_OMEGA_DT {
                return Err(StepTooLarge {
                    axis: format!("{joint} ({name})"),
                    what,
                    key,
                    dt: self.dt,
                    omega_dt: w * self.dt,
                    max: MAX_OMEGA_DT,
                    suggested: MAX_OMEGA_DT / w,
                });
            }
        }
        Ok(())
    }

    /// A state at rest at joint position `x`, with the coupling unloaded.
    pub fn rest(&self, x: f64) -> AxisState {
        AxisState { position: x, motor_angle: x / self.d.transmission.ratio, ..Default::default() }
    }

    /// The coupling force for a deflection `delta = ratio * motor_angle - position` and relative
    /// velocity `rate`: zero inside the backlash gap `|delta| <= backlash / 2`, a spring-damper on the
    /// deflection past it.
    #[inline]
    pub fn coupling_force(&self, delta: f64, rate: f64) -> f64 {
        let t = &self.d.transmission;
        let half = 0.5 * t.backlash;
        if delta > half {
            t.stiffness * (delta - half) + t.damping * rate
        } else if delta < -half {
            t.stiffness * (delta + half) + t.damping * rate
        } else {
            0.0
        }
    }

    /// The end-stop force at joint position `x`, velocity `v`.
    #[inline]
    pub fn end_stop_force(&self, x: f64, v: f64) -> f64 {
        end_stop(x, v, self.limits, self.d.load.end_stop_stiffness, self.d.load.end_stop_damping)
    }

    /// One fixed step with voltage command `u` (V) and external joint force `f_ext`.
    #[inline]
    pub fn step(&self, s: &mut AxisState, u: f64, f_ext: f64) {
        let (m, t, l) = (&self.d.motor, &self.d.transmission, &self.d.load);
        let dt = self.dt;
        let n = t.ratio;
        // Electrical: L di/dt = u - R i - Ke w, exact over the step with w held; amplifier limits.
        let u = u.clamp(-m.voltage_limit, m.voltage_limit);
        let i_ss = (u - m.back_emf_constant * s.motor_speed) / m.resistance;
        s.current = (i_ss + (s.current - i_ss) * self.decay).clamp(-m.current_limit, m.current_limit);
        let tau = m.torque_constant * s.current;

        if t.stiffness == 0.0 {
            // Rigid: one body at the joint; the motor's torque acts through the ratio and efficiency.
            let inertia = self.reflected_motor_inertia() + l.inertia;
            // Losses of a rigid transmission reduce the motor's torque at the joint.
            let drive = tau / n * t.efficiency;
            let f = drive - (m.viscous_friction / (n * n) + l.viscous_friction) * s.velocity
                + f_ext
                + self.end_stop_force(s.position, s.velocity);
            let coulomb = m.coulomb_friction / n + l.coulomb_friction;
            s.velocity = coulomb_step(s.velocity, f, coulomb, inertia, dt);
            s.position += dt * s.velocity;
            s.motor_speed = s.velocity / n;
            s.motor_angle = s.position / n;
            s.coupling_force = drive;
            return;
        }

        // Compliant: motor and load are two bodies joined by the coupling (with backlash).
        let delta = n * s.motor_angle - s.slip - s.position;
        let rate = n * s.motor_speed - s.velocity;
        let fc = self.coupling_force(delta, rate);
        // Losses: the motor must supply fc / eta when it drives the load (its torque and the
        // coupling force agree), and gets fc * eta back when the load drives it. Deciding by the
        // forces rather than the velocity keeps a stalled joint from chattering between the two.
        let reaction = if tau * fc >= 0.0 { n * fc / t.efficiency } else { n * fc * t.efficiency };
        let tm = tau - m.viscous_friction * s.motor_speed - reaction;
        s.motor_speed = coulomb_step(s.motor_speed, tm, m.coulomb_friction, m.rotor_inertia, dt);
        s.motor_angle += dt * s.motor_speed;
        let fl = fc - l.viscous_friction * s.velocity + f_ext + self.end_stop_force(s.position, s.velocity);
        s.velocity = coulomb_step(s.velocity, fl, l.coulomb_friction, l.inertia, dt);
        s.position += dt * s.velocity;
        s.coupling_force = fc;
    }
}

/// The force of an end stop at position `x`, velocity `v`, for a range `[lo, hi]`: a unilateral
/// spring-damper past either limit that pushes back into the range and never pulls.
#[inline]
pub fn end_stop(x: f64, v: f64, [lo, hi]: [f64; 2], stiffness: f64, damping: f64) -> f64 {
    if x > hi {
        (-(stiffness * (x - hi) + damping * v)).min(0.0)
    } else if x < lo {
        (stiffness * (lo - x) - damping * v).max(0.0)
    } else {
        0.0
    }
}

/// Semi-implicit velocity update of a body of inertia `m` under force `f` and Coulomb friction of
/// magnitude `fc`: the friction impulse `fc dt` opposes the motion and can bring the body to rest,
/// but never reverses it; at rest, it holds the body while `|f| <= fc`.
#[inline]
pub fn coulomb_step(v: f64, f: f64, fc: f64, m: f64, dt: f64) -> f64 {
    let v1 = v + dt * f / m;
    let dv = dt * fc / m;
    if v1 > dv {
        v1 - dv
    } else if v1 < -dv {
        v1 + dv
    } else if v1.is_nan() {
        // A NaN force or speed is not friction holding the body: it stays NaN, so that the sensors
        // and the safety monitor see it instead of a body at rest.
        f64::NAN
    } else {
        0.0
    }
}
