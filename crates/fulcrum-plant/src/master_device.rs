//! The master device of Sec. II-B (an Impulse Engine 3000 with a two-DOF stylus gimbal: the six
//! joints of eq. (40), four with motors) and the surgeon's hand that holds it.
//!
//! Inputs: motor torques (N m or N, one per joint, ignored on unactuated joints, clamped to the
//! motor limits) and the hand's intended pose and twist. State: [`MasterState`]. Outputs: the
//! joints, the handle pose (eq. (42)), and the force the hand feels.
//!
//! Dynamics: `M(q) q'' = tau_motor + J_s^T w_hand + tau_gravity - b q' - friction + end stops`,
//! with `M = diag(joint inertias) + m_hand J_p^T J_p` (the hand's mass at the handle, `J_p` the
//! handle point's Jacobian), integrated by semi-implicit Euler. Gravity acts on the handle; the
//! surgeon carries the weight of their own hand.

use fulcrum_kinematics::MasterModel;
use fulcrum_kinematics::se3::{Se3, log3};
use nalgebra::{Matrix3x6, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// The master's dynamics.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MasterDeviceDescription {
    /// Inertia of each joint, the links it moves (kg m^2; kg for the prismatic `theta_m2`).
    pub inertia: [f64; 6],
    /// Viscous friction of each joint.
    pub viscous_friction: [f64; 6],
    /// Coulomb friction of each joint.
    pub coulomb_friction: [f64; 6],
    /// Largest motor torque (force for `theta_m2`) of each actuated joint.
    pub motor_limit: [f64; 6],
    /// Mass of the handle and stylus, at the handle point (kg).
    pub handle_mass: f64,
    /// Gravity in the master's base frame (m/s^2).
    pub gravity: [f64; 3],
    /// End-stop stiffness at the joint limits.
    pub end_stop_stiffness: [f64; 6],
    /// End-stop damping.
    pub end_stop_damping: [f64; 6],
}

/// The surgeon's hand holding the handle: an impedance that follows an intended motion.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HandDescription {
    /// Mass of the hand moving with the handle (kg).
    pub mass: f64,
    /// Translational stiffness (N/m).
    pub stiffness: f64,
    /// Translational damping (N s/m).
    pub damping: f64,
    /// Rotational stiffness (N m/rad).
    pub rotational_stiffness: f64,
    /// Rotational damping (N m s/rad).
    pub rotational_damping: f64,
}

/// The master and hand model.
#[derive(Clone, Debug)]
pub struct MasterDevice {
    /// Kinematics.
    pub kin: MasterModel,
    /// Dynamics.
    pub d: MasterDeviceDescription,
    /// The hand.
    pub hand: HandDescription,
    /// Step (s).
    pub dt: f64,
}

/// The master's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MasterState {
    /// Joints.
    pub q: [f64; 6],
    /// Joint rates.
    pub qd: [f64; 6],
    /// Wrench the hand applies to the handle, `(force, moment about the handle)` in the base
    /// frame, at the last step; the hand feels its opposite.
    pub hand_wrench: Vector6<f64>,
    /// The inverse of the mass matrix with the hand on it, factored at most
    /// [`MASS_REFRESH_S`] ago (`None`: not yet, or the state was set from outside).
    pub mass: Option<MassFactor>,
}

/// How long the master's mass matrix is kept before it is factored again (s): one servo period of
/// the default robot, ten plant steps. The matrix depends on the configuration only through the
/// hand's mass at the handle point (`m_hand J_p^T J_p`); over 1 ms at the hand's fastest motion
/// (about 0.5 m/s, a few milliradians of joint motion) it changes by well under 1 % of that term.
/// `docs/plant.md` gives the error this makes (a test bounds it).
pub const MASS_REFRESH_S: f64 = 1e-3;

/// The master's mass matrix, factored: its inverse and its diagonal, the configuration it was
/// computed at, and how long ago (s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassFactor {
    /// `M(q)^-1`.
    pub inverse: Matrix6<f64>,
    /// `M(q)`'s diagonal (the Coulomb impulse's scale).
    pub diagonal: [f64; 6],
    /// The joints `q` it was computed at: a refresh at the same joints (to the bit) would compute
    /// it again to the bit, and keeps it instead.
    pub at: [f64; 6],
    /// Time since it was computed (s).
    pub age: f64,
}

/// The same numbers to the bit (so `0.0` and `-0.0` differ, and a NaN is never the same).
fn same_bits(a: &[f64; 6], b: &[f64; 6]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits() && !x.is_nan())
}

/// What the hand intends: a handle pose and its twist (linear velocity of the handle point,
/// angular velocity), in the master's base frame.
#[derive(Clone, Copy, Debug)]
pub struct HandIntent {
    /// Intended handle pose.
    pub pose: Se3,
    /// Intended linear velocity of the handle point.
    pub velocity: Vector3<f64>,
    /// Intended angular velocity.
    pub angular_velocity: Vector3<f64>,
}

impl MasterDevice {
    /// The handle pose at `q`, the spatial Jacobian and the handle point's (`v_p = J_p qd`); the
    /// handle's angular Jacobian (`w = J_w qd`) is the spatial Jacobian's last three rows.
    #[inline(always)]
    fn hand_jacobians(&self, q: &[f64; 6]) -> (Se3, Matrix6<f64>, Matrix3x6<f64>) {
        let (g, js) = self.kin.fk_jacobian_space(q);
        let jp = fulcrum_kinematics::se3::point_jacobian(&js, &g.p);
        (g, js, jp)
    }

    /// The fastest mode of the device with the hand on it, for the load-time stability check:
    /// over the zero configuration and every corner of the joint limits, the largest `omega dt` of
    /// `M^-1 K` and the largest `c dt / m` of `M^-1 C`, with `M` the joints' inertia plus the
    /// hand's mass through the handle point's Jacobian, `K` the end stops plus the hand's
    /// stiffness through the Jacobians (`k J_p^T J_p + k_r J_w^T J_w`) and `C` the same for the
    /// joints' friction, the end stops' and the hand's damping. Returns the term that alone comes
    /// closest to the bound (its robot-file key), what it is, and the value of the whole.
    pub fn stiffest_mode(&self) -> (&'static str, &'static str, f64) {
        let mut worst: (&'static str, &'static str, f64) = ("plant.master.inertia", "the device", 0.0);
        let limits = self.kin.limits;
        let configs = std::iter::once([0.0; 6]).chain(
            (0..64u32).map(|c| std::array::from_fn(|i| if c >> i & 1 == 1 { limits[i][1] } else { limits[i][0] })),
        );
        let h = &self.hand;
        for q in configs {
            let (_, js, jp) = self.hand_jacobians(&q);
            let jw: Matrix3x6<f64> = js.fixed_rows::<3>(3).into_owned();
            let (pp, ww) = (jp.transpose() * jp, jw.transpose() * jw);
            let mass = Matrix6::from_diagonal(&Vector6::from_column_slice(&self.d.inertia)) + pp * h.mass;
            let Some(chol) = mass.cholesky() else { return ("plant.master.inertia", "the mass matrix", f64::INFINITY) };
            let l_inv = chol.l().try_inverse().unwrap_or_else(Matrix6::zeros);
            // Largest eigenvalue of M^-1 X: of L^-1 X L^-T, symmetric.
            let rate = |x: &Matrix6<f64>| {
                let a = l_inv * x * l_inv.transpose();
                let a = (a + a.transpose()) * 0.5;
                a.symmetric_eigenvalues().max().max(0.0)
            };
            let diag = |v: &[f64; 6]| Matrix6::from_diagonal(&Vector6::from_column_slice(v));
            let stiff = [
                ("plant.master.end_stop_stiffness", "the end stops", diag(&self.d.end_stop_stiffness)),
                ("plant.hand.stiffness", "the hand's stiffness", pp * h.stiffness),
                ("plant.hand.rotational_stiffness", "the hand's rotational stiffness", ww * h.rotational_stiffness),
            ];
            let damp = [
                ("plant.master.end_stop_damping", "the end-stop damping", diag(&self.d.end_stop_damping)),
                ("plant.master.viscous_friction", "the joints' friction", diag(&self.d.viscous_friction)),
                ("plant.hand.damping", "the hand's damping", pp * h.damping),
                ("plant.hand.rotational_damping", "the hand's rotational damping", ww * h.rotational_damping),
            ];
            for (terms, omega) in [(&stiff[..], true), (&damp[..], false)] {
                let total: Matrix6<f64> = terms.iter().map(|t| t.2).sum();
                let value = |x: &Matrix6<f64>| if omega { rate(x).sqrt() * self.dt } else { rate(x) * self.dt };
                let w = value(&total);
                if !(w <= worst.2) {
                    let dominant = terms
                        .iter()
                        .map(|t| (t.0, t.1, value(&t.2)))
                        .fold((terms[0].0, terms[0].1, f64::NEG_INFINITY), |a, b| if b.2 > a.2 { b } else { a });
                    worst = (dominant.0, dominant.1, w);
                }
            }
        }
        worst
    }

    /// The mass matrix with the hand on it, at the configuration `q` whose handle-point Jacobian
    /// is `jp`, factored; `None` where it is not positive definite (a non-finite configuration).
    fn factor(&self, q: &[f64; 6], jp: &Matrix3x6<f64>) -> Option<MassFactor> {
        let mass = Matrix6::from_diagonal(&Vector6::from_column_slice(&self.d.inertia))
            + (jp.transpose() * jp) * self.hand.mass;
        let inverse = mass.cholesky()?.inverse();
        Some(MassFactor { inverse, diagonal: std::array::from_fn(|i| mass[(i, i)]), at: *q, age: 0.0 })
    }

    /// The factor this step may use without computing it: the one kept when it is not due, or
    /// when it was computed at these very joints (then kept as new, age 0); `None` when it must be
    /// computed again.
    #[inline]
    fn kept_factor<'s>(&self, s: &'s mut MasterState) -> Option<&'s mut MassFactor> {
        let q = &s.q;
        match s.mass.as_mut() {
            Some(m) if m.age < MASS_REFRESH_S - 0.5 * self.dt => Some(m),
            Some(m) if same_bits(&m.at, q) => {
                m.age = 0.0;
                Some(m)
            }
            _ => None,
        }
    }

    /// `n` steps under the same motor torques and hand, as `n` calls of [`MasterDevice::step`]
    /// give them, to the bit. A step that leaves the joints and their rates as they were (every
    /// joint held by its Coulomb friction: a device at rest under a hand at rest) is a fixed point
    /// of the next under the same inputs, which gives the same state, the same hand wrench and
    /// only an older mass factor; such steps are not computed again, only the factor aged (and
    /// kept where its refresh falls, being at the same joints). The workstation steps its master
    /// this way, a servo cycle's substeps at a time: at rest the device costs one step a cycle.
    pub fn steps(&self, s: &mut MasterState, motor: &[f64; 6], intent: &HandIntent, n: usize) {
        let mut k = 0;
        while k < n {
            let (q, qd) = (s.q, s.qd);
            self.step(s, motor, intent);
            k += 1;
            if same_bits(&q, &s.q) && same_bits(&qd, &s.qd) {
                while k < n {
                    let Some(m) = self.kept_factor(s) else { break };
                    m.age += self.dt;
                    k += 1;
                }
            }
        }
    }

    /// One step. The mass matrix is factored again once it is [`MASS_REFRESH_S`] old; everything
    /// else (the pose, the Jacobian, the hand's wrench) is computed at this step's configuration.
    pub fn step(&self, s: &mut MasterState, motor: &[f64; 6], intent: &HandIntent) {
        let (g, js, jp) = self.hand_jacobians(&s.q);
        let qd = Vector6::from_column_slice(&s.qd);
        let twist = js * qd;
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let v_p = Vector3::new(twist[0], twist[1], twist[2]) + w.cross(&g.p);
        // The hand: a spring-damper between the intended and the actual handle.
        let h = &self.hand;
        let f = h.stiffness * (intent.pose.p - g.p) + h.damping * (intent.velocity - v_p);
        let rot_err = log3(&(intent.pose.r * g.r.transpose()));
        let m = h.rotational_stiffness * rot_err + h.rotational_damping * (intent.angular_velocity - w);
        s.hand_wrench = Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        // Gravity on the handle; the surgeon holds up the weight of their own hand, so only the
        // device's weight loads the hand's spring (master gravity compensation is the controller's).
        let fg = Vector3::from(self.d.gravity) * self.d.handle_mass;
        let ft = f + fg;
        // Spatial wrench: force and moment about the base origin.
        let ms = m + g.p.cross(&ft);
        let wrench = Vector6::new(ft.x, ft.y, ft.z, ms.x, ms.y, ms.z);
        let tau_ext = js.transpose() * wrench;
        let mut tau = Vector6::zeros();
        for i in 0..6 {
            let [lo, hi] = self.kin.limits[i];
            let drive =
                if self.kin.actuated[i] { motor[i].clamp(-self.d.motor_limit[i], self.d.motor_limit[i]) } else { 0.0 };
            let stop = crate::axis::end_stop(
                s.q[i],
                s.qd[i],
                [lo, hi],
                self.d.end_stop_stiffness[i],
                self.d.end_stop_damping[i],
            );
            tau[i] = drive + tau_ext[i] - self.d.viscous_friction[i] * s.qd[i] + stop;
        }
        // The handle point's Jacobian carries the hand's mass. The mass matrix is positive
        // definite for any finite configuration (positive joint inertias); a non-finite state
        // makes the device's speeds NaN, for its sensors to show, rather than freezing it in place.
        if self.kept_factor(s).is_none() {
            s.mass = self.factor(&s.q, &jp);
        }
        // Borrowed where it is kept: the factor is 43 numbers, not to be copied twice a step.
        let Some(mass) = s.mass.as_mut() else {
            s.qd = [f64::NAN; 6];
            return;
        };
        mass.age += self.dt;
        let qdd = mass.inverse * tau;
        for i in 0..6 {
            // Coulomb friction as an impulse that cannot reverse the joint.
            let m_ii = mass.diagonal[i];
            s.qd[i] = crate::axis::coulomb_step(s.qd[i], qdd[i] * m_ii, self.d.coulomb_friction[i], m_ii, self.dt);
            s.q[i] += self.dt * s.qd[i];
        }
    }

    /// The kinetic energy of the device's joints and the hand on its handle (J): `qd^T M qd / 2`
    /// with the mass matrix of [`MasterDevice::step`].
    pub fn kinetic_energy(&self, s: &MasterState) -> f64 {
        let (_, _, jp) = self.hand_jacobians(&s.q);
        let qd = Vector6::from_column_slice(&s.qd);
        let joints: f64 = (0..6).map(|i| self.d.inertia[i] * qd[i] * qd[i]).sum();
        0.5 * (joints + self.hand.mass * (jp * qd).norm_squared())
    }

    /// The handle pose.
    pub fn handle(&self, s: &MasterState) -> Se3 {
        self.kin.fk(&s.q)
    }
}
