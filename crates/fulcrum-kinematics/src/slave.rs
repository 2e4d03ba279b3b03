//! The slave manipulator, Sec. III-A and III-B: a parallel gross-positioning stage outside the
//! body (three linear joints `l0, l1, l2` and the tool-arm roll `theta0`) and a serial two-DOF
//! millirobot wrist inside it (roll `theta1`, yaw `theta2`), through the fulcrum F.
//!
//! Joint naming. Lemma 1 prints `theta1 = theta_s5, theta2 = theta_s6`, eqs. (38)-(39) print the
//! opposite. The physics settles it: roll is the rotation about the grasper axis, the last twist
//! `xi_s6 = e6`, and is the hydraulic axis; yaw (flexion) is `xi_s5 = e5`, tendon driven. So here
//! **`theta1 = roll = theta_s6`** and **`theta2 = yaw = theta_s5`**, everywhere.
//!
//! Frames (all as in the paper): F at the fulcrum, z into the body; T the tool frame at the wrist
//! joint, z along the grasper (`g_s(0) = I`, eq. (2)); W on the tool base, z along the tool arm,
//! the tool axis through `P = (0, p_wy, 0)_W` (eq. (14)); M at the gimbal of the five-DOF arm,
//! `y // omega_p1`, `z // a_m` (Fig. 7).

use nalgebra::{Matrix3, Matrix4, Matrix6, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::description::SlaveDescription;
use crate::error::KinematicsError;
use crate::se3::{
    Se3, Twist, adjoint_apply, e, euler_xyz, exp6, mul_rot_yz_sc, rot_x, rot_x_sc, rot_xyz_sc, rot_y, rot_y_sc, rot_z,
    unwrap_near, wrap_pi,
};

/// The six actuated joints of the slave (m, m, m, rad, rad, rad).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlaveJoints {
    /// Linear joint of the five-DOF arm, `l0 = theta_p3` (m).
    pub l0: f64,
    /// Linear joint of the first six-DOF arm (m).
    pub l1: f64,
    /// Linear joint of the second six-DOF arm (m).
    pub l2: f64,
    /// Tool-arm rotation, `theta0 = theta_p6` (rad).
    pub theta0: f64,
    /// Wrist roll about the grasper axis, `theta1 = theta_s6` (rad).
    pub theta1: f64,
    /// Wrist yaw (flexion), `theta2 = theta_s5` (rad).
    pub theta2: f64,
}

/// Names of the actuated joints, in the order of [`SlaveJoints::to_array`].
pub const SLAVE_JOINT_NAMES: [&str; 6] = ["l0", "l1", "l2", "theta0", "theta1", "theta2"];

impl SlaveJoints {
    /// `[l0, l1, l2, theta0, theta1, theta2]`.
    pub fn to_array(&self) -> [f64; 6] {
        [self.l0, self.l1, self.l2, self.theta0, self.theta1, self.theta2]
    }

    /// From `[l0, l1, l2, theta0, theta1, theta2]`.
    pub fn from_array(a: [f64; 6]) -> Self {
        Self { l0: a[0], l1: a[1], l2: a[2], theta0: a[3], theta1: a[4], theta2: a[5] }
    }
}

/// Which solution of eq. (6) the serial part took.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Branch {
    /// `theta_s5 > 0`.
    Positive,
    /// `theta_s5 < 0`.
    Negative,
    /// `theta_s5 = 0`: `theta_s6` is free and was kept at the previous value.
    Singular,
}

/// The full inverse-kinematics solution: actuated joints and every intermediate joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveIk {
    /// The actuated joints.
    pub joints: SlaveJoints,
    /// The branch of eq. (6).
    pub branch: Branch,
    /// Serial-chain joints `theta_s1 .. theta_s6`, eq. (1).
    pub theta_s: [f64; 6],
    /// Five-DOF arm joints `theta_p1 .. theta_p5`, eq. (13) (`theta_p3 = l0`).
    pub theta_p: [f64; 5],
    /// Gross-stage coordinates `theta_f1 .. theta_f4`, eq. (27); warm start for the forward map.
    pub theta_f: [f64; 4],
}

/// The result of the forward kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveFk {
    /// Tool (wrist) frame in the fulcrum frame.
    pub g_ft: Se3,
    /// Gross-stage coordinates `theta_f1 .. theta_f4` that solve eqs. (30)-(33).
    pub theta_f: [f64; 4],
    /// Newton iterations used.
    pub iterations: usize,
    /// Largest absolute residual of eqs. (30)-(33) at the end (m).
    pub residual: f64,
}

/// Options of the gross-stage Newton solver.
#[derive(Clone, Copy, Debug)]
pub struct NewtonOptions {
    /// Converged when every residual of eqs. (30)-(33) is below this (m).
    pub tolerance: f64,
    /// Iteration cap.
    pub max_iterations: usize,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self { tolerance: 1e-12, max_iterations: 40 }
    }
}

/// `|sin theta_s5|` below which the wrist is treated as singular (Lemma 1).
pub const WRIST_SINGULAR_TOL: f64 = 1e-10;

/// The immutable slave model, built once from the description.
#[derive(Clone, Debug)]
pub struct SlaveModel {
    /// `g_mf`: F coordinates to M coordinates.
    pub g_mf: Se3,
    /// `g_fm = g_mf^-1`.
    pub g_fm: Se3,
    /// Spherical wrist S1 on the tool base, W coordinates.
    pub s1_w: Vector3<f64>,
    /// Spherical wrist S2 on the tool base, W coordinates.
    pub s2_w: Vector3<f64>,
    /// Motor gimbal of arm 1, M coordinates.
    pub p_o1_m: Vector3<f64>,
    /// Motor gimbal of arm 2, M coordinates.
    pub p_o2_m: Vector3<f64>,
    /// Motor gimbal of arm 1, F coordinates.
    pub p_o1_f: Vector3<f64>,
    /// Motor gimbal of arm 2, F coordinates.
    pub p_o2_f: Vector3<f64>,
    /// Origin of M (the five-DOF arm's base gimbal), F coordinates: `M_f` of eq. (30).
    pub m_f: Vector3<f64>,
    /// The y axis of M (`omega_p1`), F coordinates, for eq. (33).
    pub y_m_f: Vector3<f64>,
    /// Tool-arm length from P to the wrist (m).
    pub l: f64,
    /// `p_wy` of eq. (14) (m).
    pub p_wy: f64,
    /// Wrist joint to gripper tip (m).
    pub wrist_to_gripper: f64,
    /// Limits of `[l0, l1, l2, theta0, theta1, theta2]`.
    pub limits: [[f64; 2]; 6],
    /// Limits of the insertion `d` (m).
    pub insertion: [f64; 2],
    /// Largest travel of each universal joint of the five-DOF arm from its home angle (rad).
    pub u_joint_max: f64,
    /// Largest swing of each ball joint at S1 and S2 from its home direction (rad).
    pub ball_joint_max: f64,
    /// The passive joints at the home pose: the mechanical centre of their travel.
    pub home_passive: PassiveState,
}

/// The slave's bodies as segments in F ([`SlaveModel::bodies`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveBodies {
    /// The instrument's shaft: tool base `P`, then the wrist joint.
    pub shaft: [Vector3<f64>; 2],
    /// The jaws: the wrist joint, then the gripper tip.
    pub jaws: [Vector3<f64>; 2],
    /// The five-DOF arm: its gimbal `M`, then the tool base's `W` origin.
    pub arm: [Vector3<f64>; 2],
    /// The two six-DOF arms: motor gimbal, then ball joint (`S1`, `S2`).
    pub legs: [[Vector3<f64>; 2]; 2],
}

/// Passive-joint state of the parallel part, for the passive limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassiveState {
    /// `theta_p1 .. theta_p5` of the five-DOF arm.
    pub theta_p: [f64; 5],
    /// Unit directions of the two six-DOF arms from motor gimbal to ball joint, in W.
    pub legs_w: [Vector3<f64>; 2],
}

impl SlaveModel {
    /// Builds the model from a validated description.
    pub fn new(d: &SlaveDescription) -> Self {
        let g_mf = Se3::from_rows(&d.g_mf, crate::description::RIGID_TOL).expect("g_mf validated at load");
        let g_fm = g_mf.inverse();
        let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
        let p_o1_m = v(d.p_o1_m);
        let p_o2_m = v(d.p_o2_m);
        let jl = &d.joint_limits;
        let mut model = Self {
            g_mf,
            g_fm,
            s1_w: v(d.s1_w),
            s2_w: v(d.s2_w),
            p_o1_m,
            p_o2_m,
            p_o1_f: g_fm.transform_point(&p_o1_m),
            p_o2_f: g_fm.transform_point(&p_o2_m),
            m_f: g_fm.p,
            y_m_f: g_fm.r * Vector3::y(),
            l: d.L,
            p_wy: d.p_wy,
            wrist_to_gripper: d.wrist_to_gripper,
            limits: [jl.l0, jl.l1, jl.l2, jl.theta0, jl.theta1, jl.theta2],
            insertion: d.passive_limits.insertion,
            u_joint_max: d.passive_limits.u_joint_max,
            ball_joint_max: d.passive_limits.ball_joint_max,
            home_passive: PassiveState { theta_p: [0.0; 5], legs_w: [Vector3::z(); 2] },
        };
        // The passive joints are mounted centred on their angles at the home pose.
        let d_home = 0.5 * (model.insertion[0] + model.insertion[1]);
        model.home_passive = model.parallel_geometry(&Vector3::z(), d_home).1;
        model
    }

    /// The bodies of the slave at a tool frame `g_ft` (F coordinates), as segments: the
    /// instrument's shaft from the tool base `P` (eq. (15): `P = -(L - d) n_f`) to the wrist, its
    /// jaws from the wrist to the gripper tip, and the gross stage outside the body, the five-DOF
    /// arm from its gimbal `M` to the tool base's `W` origin and the two six-DOF arms from their
    /// motor gimbals to the ball joints `S1`, `S2`. The gross stage depends only on the tool
    /// arm's direction and insertion (Lemma 2), so the pose alone places every body.
    pub fn bodies(&self, g_ft: &Se3) -> SlaveBodies {
        let [shaft, jaws] = self.instrument_bodies(g_ft);
        let (p, wrist) = (shaft[0], shaft[1]);
        let d = wrist.norm();
        let n = if d > 0.0 { wrist / d } else { Vector3::z() };
        let (par, _) = self.parallel_geometry(&n, d);
        let w = p - par.r_fw * Vector3::new(0.0, self.p_wy, 0.0);
        SlaveBodies {
            shaft,
            jaws,
            arm: [self.m_f, w],
            legs: [[self.p_o1_f, w + par.r_fw * self.s1_w], [self.p_o2_f, w + par.r_fw * self.s2_w]],
        }
    }

    /// The instrument's bodies of [`SlaveModel::bodies`] alone, the shaft and the jaws, in closed
    /// form (no gross stage geometry).
    pub fn instrument_bodies(&self, g_ft: &Se3) -> [[Vector3<f64>; 2]; 2] {
        let wrist = g_ft.p;
        let d = wrist.norm();
        let n = if d > 0.0 { wrist / d } else { Vector3::z() };
        [[-(self.l - d) * n, wrist], [wrist, self.tip(g_ft)]]
    }

    /// The gripper tip in F for a tool frame: `g_ft (0, 0, wrist_to_gripper)`.
    pub fn tip(&self, g_ft: &Se3) -> Vector3<f64> {
        g_ft.transform_point(&Vector3::new(0.0, 0.0, self.wrist_to_gripper))
    }

    /// The serial chain's forward map, eq. (3), with `g_s(0) = I`:
    /// `g_s = Rx(s1) Ry(s2) Rz(s3) Tz(s4) Ry(s5) Rz(s6)`.
    #[inline]
    pub fn serial_fk(theta_s: &[f64; 6]) -> Se3 {
        Self::serial_fk_sc(theta_s[0].sin_cos(), theta_s[1].sin_cos(), theta_s)
    }

    /// [`SlaveModel::serial_fk`] with the first two angles' `(sin, cos)` given (the gross stage's
    /// solve has them): `R = rot_x rot_y rot_z (theta_s1..3) rot_y(theta_s5) rot_z(theta_s6)`,
    /// `p = rot_x rot_y rot_z (theta_s1..3) (0, 0, theta_s4)`, in closed form.
    #[inline]
    fn serial_fk_sc(s1: (f64, f64), s2: (f64, f64), theta_s: &[f64; 6]) -> Se3 {
        let ra = rot_xyz_sc(s1, s2, theta_s[2].sin_cos());
        Se3 { r: mul_rot_yz_sc(&ra, theta_s[4].sin_cos(), theta_s[5].sin_cos()), p: ra.column(2) * theta_s[3] }
    }

    /// The serial twists of eq. (1).
    pub fn serial_twists() -> [Twist; 6] {
        [e(4), e(5), e(6), e(3), e(5), e(6)]
    }

    /// Inverse kinematics of the whole slave: Lemma 1 (serial part) then Lemma 2 (parallel part,
    /// re-derived in closed form: see `docs/kinematics.md`).
    ///
    /// `previous`, when given, chooses the branch of eq. (6) nearest to it, keeps `theta_s6`
    /// continuous at the wrist singularity, and unwraps `theta0` and `theta1` next to it. Without
    /// it the positive branch is preferred and angles are taken nearest the middle of their range.
    pub fn ik(&self, g_ft: &Se3, previous: Option<&SlaveJoints>) -> Result<SlaveIk, KinematicsError> {
        if !(g_ft.r.iter().all(|x| x.is_finite()) && g_ft.p.iter().all(|x| x.is_finite())) {
            return Err(KinematicsError::NonFinite { what: "g_ft" });
        }
        // Lemma 1, eq. (5).
        let d = g_ft.p.norm();
        let [dmin, dmax] = self.insertion;
        if !(d >= dmin && d <= dmax) {
            return Err(KinematicsError::OutOfLimit { joint: "insertion", value: d, min: dmin, max: dmax });
        }
        // Eq. (8): beta = g_ft^-1 (0,0,0,1), the fulcrum in tool coordinates.
        let beta = -(g_ft.r.transpose() * g_ft.p);
        let rho = (beta.x * beta.x + beta.y * beta.y).sqrt();
        let mid = |k: usize| 0.5 * (self.limits[k][0] + self.limits[k][1]);
        let roll_ref = previous.map_or(mid(4), |p| p.theta1);
        let roll0_ref = previous.map_or(mid(3), |p| p.theta0);

        // Candidate wrist solutions (theta_s5, theta_s6, branch).
        let mut candidates = [(0.0, 0.0, Branch::Singular); 2];
        let n_candidates;
        if rho <= WRIST_SINGULAR_TOL * d {
            // theta_s5 = 0 (or pi): theta_s6 is free. Keep it continuous with the previous one
            // and take the theta_s5 that best fits beta for that theta_s6.
            let s6 = roll_ref;
            let (sn, cs) = s6.sin_cos();
            let s5 = (beta.x * cs - beta.y * sn).atan2(-beta.z);
            candidates[0] = (s5, s6, Branch::Singular);
            n_candidates = 1;
        } else {
            // Eq. (6) both signs; eq. (7) for the positive one, and theta_s6 + pi for the other.
            let s5 = rho.atan2(-beta.z);
            let s6p = (-beta.y).atan2(beta.x);
            let s6n = beta.y.atan2(-beta.x);
            let pos = (s5, unwrap_near(s6p, roll_ref), Branch::Positive);
            let neg = (-s5, unwrap_near(s6n, roll_ref), Branch::Negative);
            let prefer_neg = previous.is_some_and(|p| {
                let dp = (pos.0 - p.theta2).abs() + (pos.1 - p.theta1).abs();
                let dn = (neg.0 - p.theta2).abs() + (neg.1 - p.theta1).abs();
                dn < dp
            });
            candidates = if prefer_neg { [neg, pos] } else { [pos, neg] };
            n_candidates = 2;
        }

        // The parallel part depends only on the tool-arm direction and d (eqs. (10), (11), (15)):
        // n_f = R_a e3 = p_d / d.
        let n_f = g_ft.p / d;
        let par = self.parallel_ik(&n_f, d)?;

        let mut first_err = None;
        for &(s5, s6, branch) in &candidates[..n_candidates] {
            // Eq. (9): the fictitious ball joint R_a = R_d Rz(-s6) Ry(-s5).
            let r_a = g_ft.r * rot_z(-s6) * rot_y(-s5);
            // Eqs. (25)-(26): alpha = R_fw^T R_a e1, theta0 = atan2(alpha_y, alpha_x).
            let alpha = par.r_fw.transpose() * (r_a * Vector3::x());
            let theta0 = unwrap_near(alpha.y.atan2(alpha.x), roll0_ref);
            let joints = SlaveJoints {
                l0: par.l[0],
                l1: par.l[1],
                l2: par.l[2],
                theta0: self.shift_into_range(3, theta0),
                theta1: self.shift_into_range(4, s6),
                theta2: s5,
            };
            match self.check_limits(&joints) {
                Ok(()) => {
                    let tf = par.theta_f;
                    let theta_s = [tf[0], tf[1], tf[2] + joints.theta0, tf[3], s5, joints.theta1];
                    return Ok(SlaveIk { joints, branch, theta_s, theta_p: par.theta_p, theta_f: tf });
                }
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        Err(first_err.expect("at least one candidate"))
    }

    /// Moves a revolute value by multiples of 2 pi into its range when that is possible.
    fn shift_into_range(&self, k: usize, a: f64) -> f64 {
        let [lo, hi] = self.limits[k];
        if a >= lo && a <= hi {
            return a;
        }
        let t = std::f64::consts::TAU;
        for cand in [a - t, a + t] {
            if cand >= lo && cand <= hi {
                return cand;
            }
        }
        a
    }

    /// Lemma 2, re-derived: the gross stage for a tool-arm direction `n_f` and insertion `d`.
    /// Solves the five-DOF (U-P-U) arm first, then the two six-DOF arm lengths (eqs. (23)-(24)),
    /// and checks the passive joints. The tool-arm rotation `theta0` needs the wrist and is done in
    /// [`SlaveModel::ik`].
    pub fn parallel_ik(&self, n_f: &Vector3<f64>, d: f64) -> Result<ParallelIk, KinematicsError> {
        let (par, passive) = self.parallel_geometry(n_f, d);
        self.check_passive_state(&passive)?;
        Ok(par)
    }

    /// The passive joints of a parallel configuration against their limits: the universal
    /// joints' angles about their home values, then the ball joints' swing.
    pub fn check_passive_state(&self, passive: &PassiveState) -> Result<(), KinematicsError> {
        for (k, name) in [(0usize, "theta_p1"), (1, "theta_p2"), (3, "theta_p4"), (4, "theta_p5")] {
            let dev = wrap_pi(passive.theta_p[k] - self.home_passive.theta_p[k]);
            if !(dev.abs() <= self.u_joint_max) {
                let c = self.home_passive.theta_p[k];
                return Err(KinematicsError::OutOfLimit {
                    joint: name,
                    value: passive.theta_p[k],
                    min: c - self.u_joint_max,
                    max: c + self.u_joint_max,
                });
            }
        }
        for (k, name) in [(0usize, "ball_joint_s1"), (1, "ball_joint_s2")] {
            let ang = passive.legs_w[k].dot(&self.home_passive.legs_w[k]).clamp(-1.0, 1.0).acos();
            if !(ang <= self.ball_joint_max) {
                return Err(KinematicsError::OutOfLimit {
                    joint: name,
                    value: ang,
                    min: 0.0,
                    max: self.ball_joint_max,
                });
            }
        }
        Ok(())
    }

    /// The passive joints of a solved gross stage (`theta_f` from [`SlaveModel::fk`]) against the
    /// limits [`SlaveModel::ik`] uses: the insertion `d = theta_f4`, the universal joints and the
    /// ball joints. A configuration that the actuated limits allow can still pull the tool out of
    /// the trocar or swing a passive joint past its stop: this says which.
    pub fn check_passive(&self, theta_f: &[f64; 4]) -> Result<(), KinematicsError> {
        let d = theta_f[3];
        let [dmin, dmax] = self.insertion;
        if !(d >= dmin && d <= dmax) {
            return Err(KinematicsError::OutOfLimit { joint: "insertion", value: d, min: dmin, max: dmax });
        }
        // Eq. (10): the tool-arm direction; theta_f3 turns about it. `rot_x rot_y z`, the third
        // column of `rot_x rot_y`, in closed form (the same numbers: see `se3::rot_xyz_sc`).
        let ((sa, ca), (sb, cb)) = (theta_f[0].sin_cos(), theta_f[1].sin_cos());
        let n_f = Vector3::new(sb, -(sa * cb), ca * cb);
        let (_, passive) = self.parallel_geometry(&n_f, d);
        self.check_passive_state(&passive)
    }

    /// The closed-form geometry of the parallel part, without limit checks.
    ///
    /// In M, with `phi = theta_p2 + theta_p4`, the five-DOF arm gives
    /// `P_m = Ry(p1) [ (0, -l0 sin p2, l0 cos p2) + (0, p_wy cos phi, p_wy sin phi) ]` and
    /// `n_m = Ry(p1) Rx(phi) (sin p5, 0, cos p5)`: `docs/kinematics.md` has the derivation.
    pub fn parallel_geometry(&self, n_f: &Vector3<f64>, d: f64) -> (ParallelIk, PassiveState) {
        // Eq. (15): P = -(L - d) n_f; eqs. (16), (18) into M.
        let p_f = -(self.l - d) * n_f;
        let p_m = self.g_mf.transform_point(&p_f);
        let n_m = self.g_mf.r * n_f;
        // Eq. (17): theta_p1 = atan2(p_mx, p_mz). Then rotate by -theta_p1 about y.
        let p1 = p_m.x.atan2(p_m.z);
        let (s1, c1) = p1.sin_cos();
        let qz = p_m.x * s1 + p_m.z * c1;
        let nx = n_m.x * c1 - n_m.z * s1;
        let ny = n_m.y;
        let nz = n_m.x * s1 + n_m.z * c1;
        // Eq. (19): phi = theta_p2 + theta_p4; eq. (22) for theta_p5 (cos theta_p5 > 0 branch).
        let phi = (-ny).atan2(nz);
        let p5 = nx.atan2((ny * ny + nz * nz).sqrt());
        // Eqs. (20)-(21): the arm vector l0 (-sin p2, cos p2) in the rotated plane.
        let (sphi, cphi) = phi.sin_cos();
        let a = self.p_wy * cphi - p_m.y;
        let b = qz - self.p_wy * sphi;
        let p2 = a.atan2(b);
        let l0 = (a * a + b * b).sqrt();
        let p4 = phi - p2;
        // g_mw of eq. (12), with the sines and cosines of p1 and phi from above.
        let ry1 = rot_y_sc((s1, c1));
        let r_mw = ry1 * rot_x_sc((sphi, cphi)) * rot_y(p5);
        let o_w = ry1 * rot_x(p2) * Vector3::new(0.0, 0.0, l0);
        let g_mw = Se3 { r: r_mw, p: o_w };
        // Eqs. (23)-(24).
        let leg1 = g_mw.transform_point(&self.s1_w) - self.p_o1_m;
        let leg2 = g_mw.transform_point(&self.s2_w) - self.p_o2_m;
        let (l1, l2) = (leg1.norm(), leg2.norm());
        let r_fw = self.g_fm.r * r_mw;
        let (f1, f2, f3) = euler_xyz(&r_fw);
        let legs_w = [r_mw.transpose() * leg1 / l1, r_mw.transpose() * leg2 / l2];
        (
            ParallelIk { l: [l0, l1, l2], theta_p: [p1, p2, l0, p4, p5], theta_f: [f1, f2, f3, d], r_fw },
            PassiveState { theta_p: [p1, p2, l0, p4, p5], legs_w },
        )
    }

    /// Checks the actuated joints against their limits; the first violation is the error.
    pub fn check_limits(&self, j: &SlaveJoints) -> Result<(), KinematicsError> {
        for (k, v) in j.to_array().into_iter().enumerate() {
            let [min, max] = self.limits[k];
            if !v.is_finite() {
                return Err(KinematicsError::NonFinite { what: SLAVE_JOINT_NAMES[k] });
            }
            if v < min || v > max {
                return Err(KinematicsError::OutOfLimit { joint: SLAVE_JOINT_NAMES[k], value: v, min, max });
            }
        }
        Ok(())
    }

    /// The nominal cold start of the Newton solver: tool arm on the F z axis, mid insertion.
    pub fn cold_start(&self) -> [f64; 4] {
        [0.0, 0.0, 0.0, 0.5 * (self.insertion[0] + self.insertion[1])]
    }

    /// Residuals of eqs. (30)-(33) and their analytic Jacobian with respect to `theta_f`.
    #[inline]
    pub fn gross_residual(&self, tf: &[f64; 4], l: &[f64; 3]) -> (Vector4<f64>, Matrix4<f64>) {
        let point = self.gross_point(tf, l);
        (point.residual, point.jacobian(self))
    }

    /// The residuals at `tf` with what their Jacobian is made of, so that the Jacobian is computed
    /// only where Newton takes a step from it: not at the solution, nor at a rejected candidate.
    #[inline]
    fn gross_point(&self, tf: &[f64; 4], l: &[f64; 3]) -> GrossPoint {
        let sc = [tf[0].sin_cos(), tf[1].sin_cos(), tf[2].sin_cos()];
        let r = rot_xyz_sc(sc[0], sc[1], sc[2]);
        // Twist axes of theta_f1..3 in F (all through the fulcrum): x, rot_x y, and rot_x rot_y z,
        // which is also the insertion direction `r z` (rot_z keeps z).
        let w = [Vector3::x(), Vector3::new(0.0, sc[0].1, sc[0].0), r.column(2).into_owned()];
        // g_fw(theta_f) x_w = R (x_w + (0, -p_wy, f4 - L)), eqs. (28)-(29).
        let off = Vector3::new(0.0, -self.p_wy, tf[3] - self.l);
        let w_f = r * off;
        let s1 = r * (self.s1_w + off);
        let s2 = r * (self.s2_w + off);
        let points = [w_f, s1, s2];
        let mut residual = Vector4::zeros();
        let mut units = [Vector3::zeros(); 3];
        for (row, (x, c)) in points.iter().zip([self.m_f, self.p_o1_f, self.p_o2_f]).enumerate() {
            let dv = x - c;
            let len = dv.norm();
            units[row] = dv / len;
            residual[row] = len - l[row];
        }
        // Eq. (33): y_M, y_W and the five-DOF arm M -> W are coplanar: det[y_M, y_W, a] = 0.
        let y_w: Vector3<f64> = r.column(1).into_owned();
        let a = w_f - self.m_f;
        residual[3] = self.y_m_f.dot(&y_w.cross(&a));
        GrossPoint { residual, sc: [sc[0], sc[1]], w, points, units, y_w, a }
    }

    /// Gross-stage forward kinematics, eqs. (27)-(33), by Newton's method with the analytic
    /// Jacobian and a backtracking step, from `start` (the previous solution, or
    /// [`SlaveModel::cold_start`]).
    pub fn gross_fk(
        &self,
        l: &[f64; 3],
        start: &[f64; 4],
        opts: &NewtonOptions,
    ) -> Result<([f64; 4], usize, f64), KinematicsError> {
        self.gross_solve(l, start, opts).map(|(x, it, rn, _)| (x, it, rn))
    }

    /// [`SlaveModel::gross_fk`], with the residuals' point at the solution.
    fn gross_solve(
        &self,
        l: &[f64; 3],
        start: &[f64; 4],
        opts: &NewtonOptions,
    ) -> Result<([f64; 4], usize, f64, GrossPoint), KinematicsError> {
        if l.iter().any(|x| !x.is_finite()) {
            return Err(KinematicsError::NonFinite { what: "linear joint lengths" });
        }
        if start.iter().any(|x| !x.is_finite()) {
            return Err(KinematicsError::NonFinite { what: "Newton start" });
        }
        let mut x = *start;
        let mut point = self.gross_point(&x, l);
        let mut rn = point.residual.amax();
        for it in 0..opts.max_iterations {
            if rn <= opts.tolerance {
                return Ok((x, it, rn, point));
            }
            let Some(step) = point.jacobian(self).lu().solve(&(-point.residual)) else {
                return Err(KinematicsError::NotConverged {
                    solver: "gross-stage Newton (singular Jacobian)",
                    iterations: it,
                    residual: rn,
                });
            };
            // Limit the angular part of a step to 0.3 rad, then backtrack if it does not help.
            let big = step.fixed_rows::<3>(0).amax();
            let mut t = if big > 0.3 { 0.3 / big } else { 1.0 };
            let mut accepted = false;
            for _ in 0..12 {
                let cand = [x[0] + t * step[0], x[1] + t * step[1], x[2] + t * step[2], x[3] + t * step[3]];
                let pc = self.gross_point(&cand, l);
                let rcn = pc.residual.amax();
                if rcn < rn || rcn <= opts.tolerance {
                    x = cand;
                    point = pc;
                    rn = rcn;
                    accepted = true;
                    break;
                }
                t *= 0.5;
            }
            if !accepted {
                return Err(KinematicsError::NotConverged {
                    solver: "gross-stage Newton (no descent)",
                    iterations: it + 1,
                    residual: rn,
                });
            }
        }
        if rn <= opts.tolerance {
            return Ok((x, opts.max_iterations, rn, point));
        }
        Err(KinematicsError::NotConverged {
            solver: "gross-stage Newton",
            iterations: opts.max_iterations,
            residual: rn,
        })
    }

    /// Full forward kinematics: the gross stage (eqs. (27)-(33)), then eqs. (34)-(39) and (3).
    /// `warm` is the previous `theta_f`; `None` starts cold.
    pub fn fk(
        &self,
        j: &SlaveJoints,
        warm: Option<&[f64; 4]>,
        opts: &NewtonOptions,
    ) -> Result<SlaveFk, KinematicsError> {
        if j.to_array().iter().any(|x| !x.is_finite()) {
            return Err(KinematicsError::NonFinite { what: "slave joints" });
        }
        let start = warm.copied().unwrap_or_else(|| self.cold_start());
        let (tf, iterations, residual, point) = self.gross_solve(&[j.l0, j.l1, j.l2], &start, opts)?;
        // theta_s1 and theta_s2 are theta_f1 and theta_f2: their sines and cosines are the solve's.
        let g_ft = Self::serial_fk_sc(point.sc[0], point.sc[1], &Self::theta_s(&tf, j));
        Ok(SlaveFk { g_ft, theta_f: tf, iterations, residual })
    }

    /// [`SlaveModel::fk`] warm-started from `warm`, and started cold when the warm start does not
    /// converge (a warm start from a far configuration can lead Newton astray where the cold start
    /// does not). The error is the cold start's.
    pub fn fk_retrying(
        &self,
        j: &SlaveJoints,
        warm: Option<&[f64; 4]>,
        opts: &NewtonOptions,
    ) -> Result<SlaveFk, KinematicsError> {
        match self.fk(j, warm, opts) {
            Err(KinematicsError::NotConverged { .. }) if warm.is_some() => self.fk(j, None, opts),
            r => r,
        }
    }

    /// Eqs. (34)-(39): the serial joints from the gross-stage coordinates and the wrist.
    #[inline]
    pub fn theta_s(tf: &[f64; 4], j: &SlaveJoints) -> [f64; 6] {
        [tf[0], tf[1], tf[2] + j.theta0, tf[3], j.theta2, j.theta1]
    }

    /// The slave Jacobian at a solved configuration: `V^s = J_s(theta) dq/dt` with `V^s` the spatial
    /// twist `(v, omega)` of the tool frame in F and `q = (l0, l1, l2, theta0, theta1, theta2)`.
    ///
    /// The serial spatial Jacobian of eq. (3) is composed with the gross-stage sensitivity
    /// `d theta_f / d l = J_f^-1 [I_3; 0]` from differentiating eqs. (30)-(33).
    pub fn jacobian_space(&self, tf: &[f64; 4], j: &SlaveJoints) -> Result<(Se3, Matrix6<f64>), KinematicsError> {
        let (_, jf) = self.gross_residual(tf, &[j.l0, j.l1, j.l2]);
        let Some(jf_inv) = jf.try_inverse() else {
            return Err(KinematicsError::Unreachable { reason: "gross stage is singular at this configuration" });
        };
        let ts = Self::theta_s(tf, j);
        let twists = Self::serial_twists();
        let mut g = Se3::identity();
        let mut js = Matrix6::zeros();
        for i in 0..6 {
            js.set_column(i, &adjoint_apply(&g, &twists[i]));
            g = g.compose(&exp6(&twists[i], ts[i]));
        }
        // T: d theta_s / d q.
        let mut t = Matrix6::zeros();
        for row in 0..4 {
            for col in 0..3 {
                t[(row, col)] = jf_inv[(row, col)];
            }
        }
        t[(2, 3)] = 1.0; // theta_s3 = theta_f3 + theta0
        t[(4, 5)] = 1.0; // theta_s5 = theta2 (yaw)
        t[(5, 4)] = 1.0; // theta_s6 = theta1 (roll)
        Ok((g, js * t))
    }

    /// The body Jacobian: `V^b = Ad(g_ft^-1) V^s`, the tool twist in tool coordinates.
    pub fn jacobian_body(&self, tf: &[f64; 4], j: &SlaveJoints) -> Result<(Se3, Matrix6<f64>), KinematicsError> {
        let (g, js) = self.jacobian_space(tf, j)?;
        let ad = crate::se3::adjoint(&g.inverse());
        Ok((g, ad * js))
    }

    /// Sensitivity of a point on the tool axis, `beyond` past the wrist (0 for the wrist, the
    /// wrist-to-gripper length for the tip of a straight wrist), to the linear joints:
    /// `d p / d (l0, l1, l2)` (m/m), from the gross-stage Jacobian. The precision map of Sec. III-B1.
    pub fn axis_point_sensitivity(&self, tf: &[f64; 4], beyond: f64) -> Option<Matrix3<f64>> {
        let (_, jf) = self.gross_residual(tf, &[0.0; 3]);
        let jf_inv = jf.try_inverse()?;
        let rx = rot_x(tf[0]);
        let rxy = rx * rot_y(tf[1]);
        let n = rxy * Vector3::z(); // theta_f3 does not move the wrist point
        let p = n * (tf[3] + beyond);
        let dp = [Vector3::x().cross(&p), (rx * Vector3::y()).cross(&p), Vector3::zeros(), n];
        let mut s = Matrix3::zeros();
        for col in 0..3 {
            let mut v = Vector3::zeros();
            for (k, dpk) in dp.iter().enumerate() {
                v += dpk * jf_inv[(k, col)];
            }
            s.set_column(col, &v);
        }
        Some(s)
    }
}

/// The parallel part's solution for a tool-arm direction and insertion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParallelIk {
    /// `[l0, l1, l2]`.
    pub l: [f64; 3],
    /// `theta_p1 .. theta_p5`.
    pub theta_p: [f64; 5],
    /// `theta_f1 .. theta_f4`.
    pub theta_f: [f64; 4],
    /// Rotation of W in F.
    pub r_fw: Matrix3<f64>,
}

/// The gross stage's residuals at one `theta_f` and the vectors their Jacobian is made of
/// ([`SlaveModel::gross_residual`]).
struct GrossPoint {
    residual: Vector4<f64>,
    /// `(sin, cos)` of theta_f1 and theta_f2, for the serial part (theta_s1 and theta_s2).
    sc: [(f64, f64); 2],
    /// The twist axes of theta_f1..3 in F; the third is also the insertion direction.
    w: [Vector3<f64>; 3],
    /// The wrist's origin and the two leg sockets in F.
    points: [Vector3<f64>; 3],
    /// The unit vectors along the three distances.
    units: [Vector3<f64>; 3],
    y_w: Vector3<f64>,
    /// The five-DOF arm, M to W.
    a: Vector3<f64>,
}

impl GrossPoint {
    /// The residuals' analytic Jacobian with respect to `theta_f`.
    #[inline]
    fn jacobian(&self, m: &SlaveModel) -> Matrix4<f64> {
        let [w1, w2, w3] = self.w;
        // The insertion direction is the third twist axis.
        let n = w3;
        let mut jac = Matrix4::zeros();
        for row in 0..3 {
            let (x, u) = (&self.points[row], &self.units[row]);
            jac[(row, 0)] = u.dot(&w1.cross(x));
            jac[(row, 1)] = u.dot(&w2.cross(x));
            jac[(row, 2)] = u.dot(&w3.cross(x));
            jac[(row, 3)] = u.dot(&n);
        }
        let (ym, y_w, a, w_f) = (m.y_m_f, self.y_w, self.a, self.points[0]);
        for (col, w) in self.w.into_iter().enumerate() {
            jac[(3, col)] = ym.dot(&w.cross(&y_w).cross(&a)) + ym.dot(&y_w.cross(&w.cross(&w_f)));
        }
        jac[(3, 3)] = ym.dot(&y_w.cross(&n));
        jac
    }
}
