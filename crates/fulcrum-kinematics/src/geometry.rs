//! Distances between the robot's bodies, modelled as capsules (segments swept by a sphere): the
//! instruments' shafts and jaws, the gross stage's arm and legs. Two arms in one patient are kept
//! apart on these distances (`docs/bimanual.md`).

use nalgebra::Vector3;

/// A segment swept by a sphere of `radius`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// One end of the axis.
    pub a: Vector3<f64>,
    /// The other end.
    pub b: Vector3<f64>,
    /// Radius (m).
    pub radius: f64,
}

impl Capsule {
    /// The capsule moved by a rigid transformation.
    pub fn transformed(&self, g: &crate::Se3) -> Self {
        Self { a: g.transform_point(&self.a), b: g.transform_point(&self.b), radius: self.radius }
    }

    /// Least distance between the two surfaces (m; negative: they overlap by that much).
    pub fn distance(&self, other: &Capsule) -> f64 {
        segment_distance(&self.a, &self.b, &other.a, &other.b).0 - self.radius - other.radius
    }
}

/// Least distance between the segments `[p0, p1]` and `[q0, q1]`, and the parameters `(s, t)` in
/// `[0, 1]` of the two closest points `p0 + s (p1 - p0)` and `q0 + t (q1 - q0)`. The closed form of
/// the two lines' common normal, clamped to the segments (Ericson, *Real-Time Collision
/// Detection*, 2005, Sec. 5.1.9); a segment of zero length is its point.
pub fn segment_distance(p0: &Vector3<f64>, p1: &Vector3<f64>, q0: &Vector3<f64>, q1: &Vector3<f64>) -> (f64, f64, f64) {
    const EPS: f64 = 1e-18;
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            // Parallel segments: any s; take 0 and clamp t from it.
            let mut s = if denom > EPS * a * e { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    let cp = p0 + d1 * s;
    let cq = q0 + d2 * t;
    ((cp - cq).norm(), s, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn closed_forms() {
        // Two skew lines along x and y, 0.3 apart in z: the common normal.
        let (d, s, t) = segment_distance(&v(-1.0, 0.0, 0.0), &v(1.0, 0.0, 0.0), &v(0.0, -1.0, 0.3), &v(0.0, 1.0, 0.3));
        assert!((d - 0.3).abs() < 1e-15 && (s - 0.5).abs() < 1e-15 && (t - 0.5).abs() < 1e-15);
        // The common normal's foot beyond an end: end to segment.
        let (d, s, _) = segment_distance(&v(1.0, 0.0, 0.0), &v(2.0, 0.0, 0.0), &v(0.0, -1.0, 0.0), &v(0.0, 1.0, 0.0));
        assert!((d - 1.0).abs() < 1e-15 && s == 0.0);
        // Parallel segments side by side, overlapping in x: their separation.
        let (d, ..) = segment_distance(&v(0.0, 0.0, 0.0), &v(1.0, 0.0, 0.0), &v(0.5, 0.2, 0.0), &v(1.5, 0.2, 0.0));
        assert!((d - 0.2).abs() < 1e-15);
        // Collinear, apart: the gap between the ends.
        let (d, ..) = segment_distance(&v(0.0, 0.0, 0.0), &v(1.0, 0.0, 0.0), &v(1.25, 0.0, 0.0), &v(2.0, 0.0, 0.0));
        assert!((d - 0.25).abs() < 1e-15);
        // Crossing segments.
        let (d, ..) = segment_distance(&v(-1.0, -1.0, 0.0), &v(1.0, 1.0, 0.0), &v(-1.0, 1.0, 0.0), &v(1.0, -1.0, 0.0));
        assert!(d.abs() < 1e-15);
        // A point (a segment of zero length) against a segment: point to line, 3-4-5.
        let (d, ..) = segment_distance(&v(0.0, 3.0, 4.0), &v(0.0, 3.0, 4.0), &v(-1.0, 0.0, 0.0), &v(1.0, 0.0, 0.0));
        assert!((d - 5.0).abs() < 1e-15);
        // Capsules: the surfaces' gap.
        let a = Capsule { a: v(0.0, 0.0, 0.0), b: v(1.0, 0.0, 0.0), radius: 0.05 };
        let b = Capsule { a: v(0.0, 0.3, 0.0), b: v(1.0, 0.3, 0.0), radius: 0.1 };
        assert!((a.distance(&b) - 0.15).abs() < 1e-15);
    }

    /// The bodies are the gross stage's: the arm's length is `l0` and the legs' are `l1`, `l2` of
    /// the inverse kinematics, the shaft is `L` long through the fulcrum, the jaws end at the tip.
    #[test]
    fn the_slaves_bodies_have_the_joints_lengths() {
        let robot = crate::Robot::berkeley_ucsf_1999();
        let s = &robot.slave;
        for (dx, dy, dz) in [(0.0, 0.0, 0.0), (0.03, -0.02, 0.04), (-0.04, 0.03, -0.05)] {
            let mut g = s.home_pose();
            g.p += v(dx, dy, dz);
            let ik = s.ik(&g, None).unwrap();
            let b = s.bodies(&g);
            let len = |seg: [Vector3<f64>; 2]| (seg[1] - seg[0]).norm();
            assert!((len(b.arm) - ik.joints.l0).abs() < 1e-12);
            assert!((len(b.legs[0]) - ik.joints.l1).abs() < 1e-12);
            assert!((len(b.legs[1]) - ik.joints.l2).abs() < 1e-12);
            assert!((len(b.shaft) - s.l).abs() < 1e-12);
            let (through, ..) = segment_distance(&b.shaft[0], &b.shaft[1], &Vector3::zeros(), &Vector3::zeros());
            assert!(through < 1e-12);
            assert!((b.jaws[1] - s.tip(&g)).norm() < 1e-15);
        }
    }

    proptest! {
        /// The closed form is the least over a fine sampling of both segments (to the sampling's
        /// resolution), and never above it.
        #[test]
        fn the_least_distance_over_samples(c in proptest::array::uniform12(-1.0f64..1.0)) {
            let (p0, p1, q0, q1) = (v(c[0], c[1], c[2]), v(c[3], c[4], c[5]), v(c[6], c[7], c[8]), v(c[9], c[10], c[11]));
            let (d, s, t) = segment_distance(&p0, &p1, &q0, &q1);
            let at = |s: f64, t: f64| ((p0 + (p1 - p0) * s) - (q0 + (q1 - q0) * t)).norm();
            prop_assert!((at(s, t) - d).abs() < 1e-12);
            let n = 200;
            let mut least = f64::INFINITY;
            for i in 0..=n {
                for j in 0..=n {
                    least = least.min(at(i as f64 / n as f64, j as f64 / n as f64));
                }
            }
            prop_assert!(d <= least + 1e-12);
            let step = ((p1 - p0).norm() + (q1 - q0).norm()) / n as f64;
            prop_assert!(least - d <= step);
        }
    }
}
