//! The tactile array of Fig. 11's tactile loop: a grid of pressure sensing elements (taxels) at
//! the tip of the closed jaws, as the paper's group built them (Cohn, Lam and Fearing, "Tactile
//! feedback for teleoperation", Proc. SPIE 1833, 1993; Gray and Fearing, "A surface
//! micromachined microtactile sensor array", ICRA 1996), reading the pressure the tissue block
//! puts on the tip.
//!
//! The pressure is the contact theory behind the block's law (Johnson, *Contact Mechanics*,
//! Cambridge 1985): for Hunt and Crossley's law, a sphere of the tip's radius `R` at the depth
//! `d`, Hertz's `p(r) = p0 sqrt(1 - r^2 / a^2)` over the contact circle `a = sqrt(R d)`, `p0 = 3 F
//! / (2 pi a^2)` (sec. 4.2); for Kelvin and Voigt's law, the flat punch of radius `R`,
//! Boussinesq's `p(r) = F / (2 pi R sqrt(R^2 - r^2))` (sec. 3.8), `F` the law's force. The
//! inclusion adds, under each point of the contact whose own indentation (for the sphere `d - r^2
//! / (2R)`) passes the inclusion's top under that point, its stiffness times the excess over the
//! contact's area: where the block's force takes the inclusion at the tip's line only, the array
//! resolves it across the contact. Each taxel reads the force on its square (integrated on an 8 by
//! 8 grid of points) over its area.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::tissue::{ContactModel, TissueDescription};

/// Taxels along each side of the square array.
pub const SIDE: usize = 4;
/// Taxels in the array, row by row (`SIDE` by `SIDE`).
pub const TAXELS: usize = SIDE * SIDE;
/// Integration points along each side of a taxel.
const POINTS: usize = 8;

/// `[plant.tactile]`: the array's spacing.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TactileDescription {
    /// The distance between neighbouring taxels' centres, and each taxel's side (m).
    pub pitch: f64,
}

impl Default for TactileDescription {
    /// 0.6 mm: the four by four array spans 2.4 mm, the contact circle of the robot files' 2.5 mm
    /// tip at 0.6 mm of indentation.
    fn default() -> Self {
        Self { pitch: 6.0e-4 }
    }
}

impl TactileDescription {
    /// The centre of taxel `(row, col)` in the array's plane, from the array's centre (m): rows
    /// along `v`, columns along `u`.
    pub fn centre(&self, row: usize, col: usize) -> (f64, f64) {
        let half = (SIDE as f64 - 1.0) / 2.0;
        ((col as f64 - half) * self.pitch, (row as f64 - half) * self.pitch)
    }

    /// The pressure each taxel reads (Pa, row by row) with the tip at `tip` (F) moving into the
    /// tissue at `rate` (m/s): zero out of contact. The array lies in the surface's plane, centred
    /// under the tip, its columns along `u` (the fulcrum frame's `x` projected onto the surface)
    /// and its rows along `v = n x u`: the image is in the tissue's frame, as the endoscope shows
    /// it, and does not turn with the jaws' roll.
    pub fn read(&self, tissue: &TissueDescription, tip: &Vector3<f64>, rate: f64) -> [f64; TAXELS] {
        let depth = tissue.depth(tip);
        let mut out = [0.0; TAXELS];
        let Some(radius) = tissue.contact.material.map(|m| m.tip_radius) else { return out };
        if !(depth > 0.0 && rate.is_finite()) {
            return out;
        }
        let n = Vector3::from(tissue.surface_normal).normalize();
        let (u, v) = surface_axes(&n);
        let f = tissue.contact.force(depth, rate);
        let sphere = matches!(tissue.contact.law, ContactModel::HuntCrossley { .. });
        // The contact circle, and the pressure at a distance `r` from its centre.
        let a = if sphere { (radius * depth).sqrt() } else { radius };
        let pressure = |r: f64| -> f64 {
            if r >= a {
                0.0
            } else if sphere {
                3.0 * f / (2.0 * std::f64::consts::PI * a * a) * (1.0 - r * r / (a * a)).sqrt()
            } else {
                f / (2.0 * std::f64::consts::PI * a * (a * a - r * r).sqrt())
            }
        };
        let area = std::f64::consts::PI * a * a;
        let step = self.pitch / POINTS as f64;
        for row in 0..SIDE {
            for col in 0..SIDE {
                let (cu, cv) = self.centre(row, col);
                let mut force = 0.0;
                for i in 0..POINTS {
                    for j in 0..POINTS {
                        let du = cu + (i as f64 + 0.5 - POINTS as f64 / 2.0) * step;
                        let dv = cv + (j as f64 + 0.5 - POINTS as f64 / 2.0) * step;
                        let r = (du * du + dv * dv).sqrt();
                        if r >= a {
                            continue;
                        }
                        let mut p = pressure(r);
                        // The point's own indentation, and the inclusion's top under it.
                        let local = if sphere { depth - r * r / (2.0 * radius) } else { depth };
                        let at = tip + u * du + v * dv;
                        if let Some(top) = tissue.inclusion_top(&at)
                            && local > top
                        {
                            p += tissue.inclusion_stiffness * (local - top) / area;
                        }
                        force += p * step * step;
                    }
                }
                out[row * SIDE + col] = force / (self.pitch * self.pitch);
            }
        }
        out
    }

    /// The force the array reads in all (N): each taxel's pressure times its area.
    pub fn total(&self, pressures: &[f64; TAXELS]) -> f64 {
        pressures.iter().sum::<f64>() * self.pitch * self.pitch
    }
}

/// The array's axes in a surface of normal `n`: `u` the fulcrum frame's `x` projected onto the
/// surface (its `y` where `x` is along the normal), `v = n x u`.
pub fn surface_axes(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = (x - n * n.dot(&x)).normalize();
    (u, n.cross(&u))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tissue::{Contact, MaterialContact};

    /// The robot files' block: its surface 170 mm from the fulcrum, facing it, a vessel of 2 mm
    /// radius 4 mm under it and 20 mm along x; the 2.5 mm tip.
    fn block(law: ContactModel, inclusion_stiffness: f64) -> TissueDescription {
        let material = crate::literature::material("human-liver-in-vivo").expect("a cited set");
        TissueDescription {
            surface_point: [0.0, 0.0, 0.17],
            surface_normal: [0.0, 0.0, -1.0],
            contact: Contact {
                law,
                material: Some(MaterialContact { material, tip_radius: 2.5e-3, alpha: 1.0, retardation_time: 0.01 }),
            },
            inclusion_centre: [0.02, 0.0, 0.174],
            inclusion_radius: 0.002,
            inclusion_stiffness,
            inclusion_material: None,
        }
    }

    #[test]
    fn the_array_reads_the_contact_force_and_peaks_under_the_tip() {
        let t = block(ContactModel::HuntCrossley { stiffness: 3000.0, exponent: 1.5, damping: 0.0 }, 0.0);
        let a = TactileDescription::default();
        // 0.5 mm into the tissue, far from the inclusion: the contact circle (1.1 mm) lies within
        // the array (2.4 mm), which reads the law's whole force.
        let tip = Vector3::new(-0.02, 0.0, 0.1705);
        let p = a.read(&t, &tip, 0.0);
        let f = t.contact.force(5e-4, 0.0);
        assert!((a.total(&p) - f).abs() < 0.03 * f, "{} N of {f} N", a.total(&p));
        // Symmetric about the tip, highest at the four central taxels.
        let c = p[SIDE + 1];
        for (k, x) in p.iter().enumerate() {
            assert!(*x <= c + 1e-9, "{k}: {x} over {c}");
            assert!((x - p[TAXELS - 1 - k]).abs() < 1e-9 * c.max(1.0));
        }
        assert!(p[0] < 0.2 * c, "the corners are outside most of the circle: {p:?}");
        // Out of contact, and on a bad rate: nothing.
        assert_eq!(a.read(&t, &Vector3::new(-0.02, 0.0, 0.169), 0.0), [0.0; TAXELS]);
        assert_eq!(a.read(&t, &tip, f64::NAN), [0.0; TAXELS]);
    }

    #[test]
    fn an_inclusion_beside_the_tip_shows_on_the_taxels_over_it() {
        let t = block(ContactModel::HuntCrossley { stiffness: 3000.0, exponent: 1.5, damping: 0.0 }, 2000.0);
        let a = TactileDescription::default();
        // Inclusion at x = 20 mm, 4 mm deep, radius 2 mm: its top reaches 2 mm under the surface.
        // A fictive shallow one, moved up so that its top is 0.1 mm under the surface, with the
        // tip 1.5 mm off its centre along x (its edge is 0.5 mm beyond the tip).
        let mut t = t;
        t.inclusion_centre = [0.02, 0.0, 0.1721];
        let tip = Vector3::new(0.0185, 0.0, 0.1706);
        let p = a.read(&t, &tip, 0.0);
        // Columns run along x: the side nearer the inclusion's centre (+x) reads more.
        let col = |c: usize| (0..SIDE).map(|r| p[r * SIDE + c]).sum::<f64>();
        assert!(col(2) > 1.2 * col(1) && col(3) > col(0), "{p:?}");
        // The block's own force takes the inclusion at the tip's line only, where its top is 0.78
        // mm deep, past the 0.6 mm indentation: the point feels the liver alone, the array more.
        let point = t.force(&tip, &Vector3::zeros()).z.abs();
        assert!((point - t.contact.force(6e-4, 0.0)).abs() < 1e-12);
        assert!(a.total(&p) > 1.05 * point, "{} N against {point} N", a.total(&p));
        // Far from it, the array reads the law alone, symmetric.
        let q = a.read(&t, &Vector3::new(0.0, 0.0, 0.1706), 0.0);
        assert!((q[0] - q[TAXELS - 1]).abs() < 1e-9 * q[0].max(1.0));
    }

    #[test]
    fn a_flat_punch_reads_its_edge_highest() {
        let t = block(ContactModel::KelvinVoigt { stiffness: 500.0, damping: 0.0 }, 0.0);
        let a = TactileDescription { pitch: 1.5e-3 };
        let p = a.read(&t, &Vector3::new(-0.02, 0.0, 0.1705), 0.0);
        // Boussinesq: the pressure rises towards the punch's edge (2.5 mm).
        assert!(p[0] > 0.0 && p[1] > p[SIDE + 1], "{p:?}");
        let f = t.contact.force(5e-4, 0.0);
        assert!(a.total(&p) < f && a.total(&p) > 0.7 * f, "{} of {f}", a.total(&p));
    }
}
