//! Rigid motions and twists in the product-of-exponentials form of Murray, Li and Sastry (1994),
//! the paper's reference \[21\]. Twists are written `(v, omega)`, as in the paper: `e1..e3` are unit
//! translations along x, y, z and `e4..e6` unit rotations about x, y, z through the origin.
//!
//! Names follow Lynch and Park's *Modern Robotics* (`exp6`, `log6`, `adjoint`) in Rust case.

use nalgebra::{Matrix3, Matrix3x6, Matrix4, Matrix6, Vector3, Vector6};

/// A twist `xi = (v, omega)` in R^6.
pub type Twist = Vector6<f64>;

/// Tolerance below which a rotation angle is treated as zero in `exp6` and `log6`.
const SMALL_ANGLE: f64 = 1e-9;

/// A rigid transform `g = [R p; 0 1]` in SE(3), stored as its rotation and translation.
///
/// The paper's subscripts say what a transform maps: `g_mf` takes F coordinates to M coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation part `R`.
    pub r: Matrix3<f64>,
    /// Translation part `p`.
    pub p: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self { r: Matrix3::identity(), p: Vector3::zeros() }
    }

    /// A transform from its rotation and translation.
    pub fn new(r: Matrix3<f64>, p: Vector3<f64>) -> Self {
        Self { r, p }
    }

    /// A pure translation.
    pub fn from_translation(p: Vector3<f64>) -> Self {
        Self { r: Matrix3::identity(), p }
    }

    /// The composition `self * other`.
    #[inline]
    pub fn compose(&self, other: &Se3) -> Se3 {
        Se3 { r: self.r * other.r, p: self.r * other.p + self.p }
    }

    /// The inverse `[R^T, -R^T p]`.
    #[inline]
    pub fn inverse(&self) -> Se3 {
        let rt = self.r.transpose();
        Se3 { r: rt, p: -(rt * self.p) }
    }

    /// Acts on a point (homogeneous coordinate 1).
    #[inline]
    pub fn transform_point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r * x + self.p
    }

    /// Acts on a direction (homogeneous coordinate 0).
    #[inline]
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.r * v
    }

    /// The 4x4 homogeneous matrix.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.p);
        m
    }

    /// Reads a 4x4 homogeneous matrix, checking that it is a rigid transform: finite entries,
    /// last row `[0 0 0 1]`, `R^T R = I` and `det R = +1` within `tol`.
    pub fn from_matrix(m: &Matrix4<f64>, tol: f64) -> Result<Se3, RigidError> {
        if let Some((i, j)) = (0..16).map(|k| (k / 4, k % 4)).find(|&(i, j)| !m[(i, j)].is_finite()) {
            return Err(RigidError::NonFinite { row: i, col: j, value: m[(i, j)] });
        }
        let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        let expected = [0.0, 0.0, 0.0, 1.0];
        if last.iter().zip(expected).any(|(a, b)| (a - b).abs() > tol) {
            return Err(RigidError::LastRow { row: last });
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
        if orth > tol {
            return Err(RigidError::NotOrthonormal { deviation: orth });
        }
        let det = r.determinant();
        if (det - 1.0).abs() > tol {
            return Err(RigidError::NotProper { determinant: det });
        }
        Ok(Se3 { r, p: m.fixed_view::<3, 1>(0, 3).into_owned() })
    }

    /// Row-major nested arrays, the form used on the command line and in JSON.
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        let m = self.to_matrix();
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }

    /// Reads row-major nested arrays (see [`Se3::from_matrix`]).
    pub fn from_rows(rows: &[[f64; 4]; 4], tol: f64) -> Result<Se3, RigidError> {
        Se3::from_matrix(&Matrix4::from_fn(|i, j| rows[i][j]), tol)
    }
}

impl std::ops::Mul for Se3 {
    type Output = Se3;
    fn mul(self, rhs: Se3) -> Se3 {
        self.compose(&rhs)
    }
}

/// Why a 4x4 matrix is not a rigid transform.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RigidError {
    /// An entry is NaN or infinite.
    #[error("entry [{row}][{col}] is not finite ({value})")]
    NonFinite {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// The entry.
        value: f64,
    },
    /// The last row is not `[0 0 0 1]`.
    #[error("last row is {row:?}, expected [0, 0, 0, 1]")]
    LastRow {
        /// The last row as given.
        row: [f64; 4],
    },
    /// `R^T R` is not the identity.
    #[error("rotation part is not orthonormal (max |R^T R - I| = {deviation:.3e})")]
    NotOrthonormal {
        /// Largest entry of `|R^T R - I|`.
        deviation: f64,
    },
    /// `det R` is not +1 (a reflection).
    #[error("rotation part has determinant {determinant:.6}, expected +1")]
    NotProper {
        /// The determinant of `R`.
        determinant: f64,
    },
}

/// The skew-symmetric matrix `w^` with `w^ x = w × x`.
#[inline]
pub fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// The twist hat `xi^ = [omega^ v; 0 0]` as a 4x4 matrix.
pub fn hat(xi: &Twist) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew(&omega(xi)));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&linear(xi));
    m
}

/// The linear part `v` of a twist.
#[inline]
pub fn linear(xi: &Twist) -> Vector3<f64> {
    Vector3::new(xi[0], xi[1], xi[2])
}

/// The angular part `omega` of a twist.
#[inline]
pub fn omega(xi: &Twist) -> Vector3<f64> {
    Vector3::new(xi[3], xi[4], xi[5])
}

/// A twist from its linear and angular parts.
#[inline]
pub fn twist(v: Vector3<f64>, w: Vector3<f64>) -> Twist {
    Twist::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// The unit twist `e_i` (1-based, as the paper writes it).
pub fn e(i: usize) -> Twist {
    assert!((1..=6).contains(&i), "e_i is defined for i in 1..=6, got {i}");
    let mut x = Twist::zeros();
    x[i - 1] = 1.0;
    x
}

/// Rodrigues' formula `exp(w^ theta)` for a unit `w` (or any `w`, scaled by `theta`).
#[inline]
pub fn exp3(w: &Vector3<f64>, theta: f64) -> Matrix3<f64> {
    let k = skew(w);
    let (s, c) = theta.sin_cos();
    Matrix3::identity() + k * s + k * k * (1.0 - c)
}

/// The exponential of a twist, `exp(xi^ theta)` (Murray, Li, Sastry eq. (2.36)).
///
/// Any twist is accepted; joint twists have a unit `omega` (rotation) or zero `omega`
/// (translation), and take the fast path.
#[inline]
pub fn exp6(xi: &Twist, theta: f64) -> Se3 {
    let w = omega(xi);
    let v = linear(xi);
    let wn2 = w.norm_squared();
    if wn2 < SMALL_ANGLE * SMALL_ANGLE {
        return Se3 { r: Matrix3::identity(), p: v * theta };
    }
    let (w, v, theta) = if (wn2 - 1.0).abs() < 1e-12 {
        (w, v, theta)
    } else {
        let wn = wn2.sqrt();
        (w / wn, v / wn, theta * wn)
    };
    let r = exp3(&w, theta);
    // p = (I - R) (w x v) + w w^T v theta, for unit w.
    let p = (Matrix3::identity() - r) * w.cross(&v) + w * w.dot(&v) * theta;
    Se3 { r, p }
}

/// The rotation angle and unit axis of a rotation matrix (`log` of SO(3)), as `(axis * angle)`.
pub fn log3(r: &Matrix3<f64>) -> Vector3<f64> {
    let cos = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let vee = Vector3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]);
    let sin = 0.5 * vee.norm();
    let angle = sin.atan2(cos);
    if angle < SMALL_ANGLE {
        return 0.5 * vee;
    }
    if std::f64::consts::PI - angle > 1e-6 {
        return vee * (angle / (2.0 * sin));
    }
    // Near pi: the axis from the symmetric part, R = 2 w w^T - I.
    let b = (r + Matrix3::identity()) * 0.5;
    let (k, _) = (0..3).map(|k| (k, b[(k, k)])).fold((0, f64::MIN), |a, x| if x.1 > a.1 { x } else { a });
    let mut axis: Vector3<f64> = b.column(k).into_owned() / b[(k, k)].max(0.0).sqrt();
    // Fix the sign with the antisymmetric part when it carries any information.
    if axis.dot(&vee) < 0.0 {
        axis = -axis;
    }
    axis.normalize() * angle
}

/// The logarithm of a rigid motion: the twist `xi theta` with `exp6(xi theta, 1) = g`
/// (Murray, Li, Sastry Prop. 2.9). `omega` has norm in `[0, pi]`.
pub fn log6(g: &Se3) -> Twist {
    let w = log3(&g.r);
    let angle = w.norm();
    if angle < SMALL_ANGLE {
        return twist(g.p, w);
    }
    // v = A^{-1} p with A = I - (1 - cos)/angle^2 w^ + (angle - sin)/angle^3 w^2 inverted in
    // closed form (Lynch and Park eq. (3.92), scaled by the angle).
    let k = skew(&w);
    let half = 0.5 * angle;
    let coef = (1.0 - half * half.cos() / half.sin()) / (angle * angle);
    let a_inv = Matrix3::identity() - 0.5 * k + coef * k * k;
    twist(a_inv * g.p, w)
}

/// The adjoint `Ad_g = [R p^R; 0 R]` that maps twists in the frame of `g` to its reference frame.
pub fn adjoint(g: &Se3) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&g.r);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&g.p) * g.r));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&g.r);
    m
}

/// The Jacobian of a point `p` (in the base frame) moving with a body whose spatial Jacobian is
/// `js` (twists `(v, omega)` of eq. (3)): `p' = J_p q'`, column `i` being `v_i + omega_i x p`.
pub fn point_jacobian(js: &Matrix6<f64>, p: &Vector3<f64>) -> Matrix3x6<f64> {
    let mut jp = Matrix3x6::zeros();
    for i in 0..6 {
        let w = Vector3::new(js[(3, i)], js[(4, i)], js[(5, i)]);
        jp.set_column(i, &(Vector3::new(js[(0, i)], js[(1, i)], js[(2, i)]) + w.cross(p)));
    }
    jp
}

/// `Ad_g xi`, without forming the 6x6 matrix.
#[inline]
pub fn adjoint_apply(g: &Se3, xi: &Twist) -> Twist {
    let w = g.r * omega(xi);
    let v = g.r * linear(xi) + g.p.cross(&w);
    twist(v, w)
}

/// Rotation about x by `a`.
#[inline]
pub fn rot_x(a: f64) -> Matrix3<f64> {
    rot_x_sc(a.sin_cos())
}

/// Rotation about x by the angle whose `(sin, cos)` is given.
#[inline]
pub fn rot_x_sc((s, c): (f64, f64)) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about y by `a`.
#[inline]
pub fn rot_y(a: f64) -> Matrix3<f64> {
    rot_y_sc(a.sin_cos())
}

/// Rotation about y by the angle whose `(sin, cos)` is given.
#[inline]
pub fn rot_y_sc((s, c): (f64, f64)) -> Matrix3<f64> {
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about z by `a`.
#[inline]
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// `rot_x(a) rot_y(b) rot_z(c)` from the three angles' `(sin, cos)`, as `(s, c)` pairs: the
/// products' numbers to the bit, without their multiplications by 0 and 1. Each entry sums its
/// nonzero terms in the order the matrix product does (`(p0 + p1) + p2` over the inner index),
/// and a term of a 0 or a 1 adds or scales nothing: only the sign of an entry that is exactly zero
/// can differ. A test compares the two on random angles.
#[inline]
pub fn rot_xyz_sc((sa, ca): (f64, f64), (sb, cb): (f64, f64), (sc, cc): (f64, f64)) -> Matrix3<f64> {
    // rot_x(a) rot_y(b), row by row: (cb, 0, sb), (sa sb, ca, -sa cb), (-ca sb, sa, ca cb).
    let (m10, m12, m20, m22) = (sa * sb, -(sa * cb), -(ca * sb), ca * cb);
    Matrix3::new(
        cb * cc,
        -(cb * sc),
        sb,
        m10 * cc + ca * sc,
        m10 * -sc + ca * cc,
        m12,
        m20 * cc + sa * sc,
        m20 * -sc + sa * cc,
        m22,
    )
}

/// `m rot_y(b) rot_z(c)` from the angles' `(sin, cos)`: the products' numbers to the bit, as
/// [`rot_xyz_sc`] is.
#[inline]
pub fn mul_rot_yz_sc(m: &Matrix3<f64>, (sb, cb): (f64, f64), (sc, cc): (f64, f64)) -> Matrix3<f64> {
    // m rot_y(b): column 0 = m0 cb - m2 sb, column 1 = m1, column 2 = m0 sb + m2 cb.
    let c0 = m.column(0) * cb + m.column(2) * -sb;
    let c2 = m.column(0) * sb + m.column(2) * cb;
    let c1 = m.column(1);
    Matrix3::from_columns(&[c0 * cc + c1 * sc, c0 * -sc + c1 * cc, c2])
}

/// The angles `(a, b, c)` with `R = rot_x(a) rot_y(b) rot_z(c)`, `b` in `[-pi/2, pi/2]`:
/// the fictitious ball joint at the fulcrum, `xi_s1 = e4, xi_s2 = e5, xi_s3 = e6` (eq. (1)).
pub fn euler_xyz(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let b = r[(0, 2)].atan2((r[(1, 2)] * r[(1, 2)] + r[(2, 2)] * r[(2, 2)]).sqrt());
    let a = (-r[(1, 2)]).atan2(r[(2, 2)]);
    let c = (-r[(0, 1)]).atan2(r[(0, 0)]);
    (a, b, c)
}

/// Wraps an angle into `(-pi, pi]`.
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * ((a + std::f64::consts::PI) / t).floor();
    if w <= -std::f64::consts::PI { w + t } else { w }
}

/// The angle equal to `a` modulo 2 pi that is nearest to `reference`.
#[inline]
pub fn unwrap_near(a: f64, reference: f64) -> f64 {
    reference + wrap_pi(a - reference)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx_eq::close;

    mod approx_eq {
        pub fn close(a: f64, b: f64, tol: f64) -> bool {
            (a - b).abs() <= tol
        }
    }

    /// The closed forms give the rotation products' own numbers, bit for bit (-0.0 told apart
    /// from 0.0 by the bits), over angles of every quadrant and a general matrix in front.
    #[test]
    fn closed_form_rotations_are_the_products_to_the_bit() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 8.0
        };
        let bits = |m: &Matrix3<f64>| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for _ in 0..20_000 {
            let (a, b, c) = (next(), next(), next());
            let product = rot_x(a) * rot_y(b) * rot_z(c);
            assert_eq!(bits(&rot_xyz_sc(a.sin_cos(), b.sin_cos(), c.sin_cos())), bits(&product), "{a} {b} {c}");
            let m = Matrix3::from_fn(|_, _| next());
            let product = m * rot_y(b) * rot_z(c);
            assert_eq!(bits(&mul_rot_yz_sc(&m, b.sin_cos(), c.sin_cos())), bits(&product), "{m} {b} {c}");
        }
        // Zero angles make exact zeros; their values agree (the sign of a zero may not).
        for (a, b, c) in [(0.0f64, 0.0f64, 0.0f64), (0.3, 0.0, -0.2), (0.0, -0.4, 0.0), (-0.0, 0.0, 0.7)] {
            assert_eq!(rot_xyz_sc(a.sin_cos(), b.sin_cos(), c.sin_cos()), rot_x(a) * rot_y(b) * rot_z(c));
        }
    }

    #[test]
    fn exp6_of_pure_rotation_about_offset_axis_moves_origin_on_a_circle() {
        // Rotation about -x through (0, 0, h): the paper's xi_m4.
        let h = 0.2;
        let xi = Twist::new(0.0, -h, 0.0, -1.0, 0.0, 0.0);
        let g = exp6(&xi, std::f64::consts::FRAC_PI_2);
        // The axis point is fixed.
        let q = g.transform_point(&Vector3::new(0.0, 0.0, h));
        assert!((q - Vector3::new(0.0, 0.0, h)).norm() < 1e-15);
        // The origin rotates by -90 deg about x around (0,0,h): (0,0,0) -> (0, -h, h).
        let o = g.transform_point(&Vector3::zeros());
        assert!((o - Vector3::new(0.0, -h, h)).norm() < 1e-15, "{o}");
    }

    #[test]
    fn exp6_matches_matrix_exponential_series() {
        let xi = Twist::new(0.3, -0.2, 0.5, 0.6, 0.0, 0.8); // |omega| = 1
        let theta = 0.7;
        let a = hat(&xi) * theta;
        let mut term = Matrix4::identity();
        let mut sum = Matrix4::identity();
        for k in 1..30 {
            term = term * a / k as f64;
            sum += term;
        }
        assert!((exp6(&xi, theta).to_matrix() - sum).abs().max() < 1e-14);
    }

    #[test]
    fn log6_inverts_exp6_including_near_pi() {
        for &(theta, w) in &[
            (0.0, [0.0, 0.0, 1.0]),
            (1e-12, [1.0, 0.0, 0.0]),
            (0.9, [0.0, 0.6, 0.8]),
            (std::f64::consts::PI - 1e-6, [0.0, 0.0, 1.0]),
            (std::f64::consts::PI, [0.6, 0.8, 0.0]),
        ] {
            let xi = twist(Vector3::new(0.1, -0.4, 0.25), Vector3::from(w));
            let g = exp6(&xi, theta);
            let back = exp6(&log6(&g), 1.0);
            let err = (back.to_matrix() - g.to_matrix()).abs().max();
            assert!(err < 1e-9, "theta {theta}: error {err:e}");
        }
    }

    #[test]
    fn adjoint_maps_body_to_spatial_velocity() {
        let g = exp6(&Twist::new(0.1, 0.2, 0.3, 0.0, 0.6, 0.8), 0.9);
        let xi = Twist::new(0.5, -0.1, 0.2, 0.3, 0.1, -0.7);
        // Ad_g xi = (g xi^ g^-1)^vee
        let m = g.to_matrix() * hat(&xi) * g.inverse().to_matrix();
        let expected = Twist::new(m[(0, 3)], m[(1, 3)], m[(2, 3)], m[(2, 1)], m[(0, 2)], m[(1, 0)]);
        assert!((adjoint(&g) * xi - expected).norm() < 1e-14);
        assert!((adjoint_apply(&g, &xi) - expected).norm() < 1e-14);
    }

    #[test]
    fn euler_xyz_round_trip() {
        let (a, b, c) = (0.3, -1.1, 2.5);
        let r = rot_x(a) * rot_y(b) * rot_z(c);
        let (a2, b2, c2) = euler_xyz(&r);
        assert!(close(a, a2, 1e-14) && close(b, b2, 1e-14) && close(c, c2, 1e-14));
    }

    #[test]
    fn from_matrix_rejects_non_rigid() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = -1.0;
        assert!(matches!(Se3::from_matrix(&m, 1e-9), Err(RigidError::NotProper { .. })));
        let mut m = Matrix4::identity();
        m[(0, 1)] = 0.1;
        assert!(matches!(Se3::from_matrix(&m, 1e-9), Err(RigidError::NotOrthonormal { .. })));
        let mut m = Matrix4::identity();
        m[(3, 0)] = 0.5;
        assert!(matches!(Se3::from_matrix(&m, 1e-9), Err(RigidError::LastRow { .. })));
        let mut m = Matrix4::identity();
        m[(1, 3)] = f64::NAN;
        assert!(matches!(Se3::from_matrix(&m, 1e-9), Err(RigidError::NonFinite { row: 1, col: 3, .. })));
    }

    #[test]
    fn wrap_and_unwrap() {
        assert!(close(wrap_pi(3.0 * std::f64::consts::PI), std::f64::consts::PI, 1e-12));
        assert!(close(wrap_pi(-std::f64::consts::PI), std::f64::consts::PI, 1e-12));
        assert!(close(unwrap_near(-3.0, 3.0), -3.0 + std::f64::consts::TAU, 1e-12));
    }
}
