//! Tissue and contact: Kelvin-Voigt and Hunt-Crossley contact, the phases of needle insertion
//! (Okamura, Simone and O'Leary, IEEE TBME 51(10), 2004), a tissue surface with a hidden stiffer
//! inclusion (a lump or an artery, Sec. VI-A), and the abdominal wall at the trocar.
//!
//! All forces are magnitudes along the stated direction; contact never pulls (no adhesion).

use crate::literature::{self, Material, NeedleSet};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A penetration contact law.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum ContactModel {
    /// `F = k d + b d'` (Kelvin-Voigt), never negative.
    KelvinVoigt {
        /// Stiffness (N/m).
        stiffness: f64,
        /// Damping (N s/m).
        damping: f64,
    },
    /// `F = k d^n + lambda d^n d'` (Hunt and Crossley, 1975), never negative: damping that
    /// vanishes with the penetration, so the force is continuous at first contact.
    HuntCrossley {
        /// Stiffness (N/m^n).
        stiffness: f64,
        /// Exponent `n` (1.5 for Hertzian contact).
        exponent: f64,
        /// Damping `lambda` (N s/m^(n+1)).
        damping: f64,
    },
}

impl ContactModel {
    /// The normal force at penetration `depth` (m, positive into the tissue) and rate `rate` (m/s).
    #[inline]
    pub fn force(&self, depth: f64, rate: f64) -> f64 {
        if depth <= 0.0 {
            return 0.0;
        }
        match *self {
            ContactModel::KelvinVoigt { stiffness, damping } => (stiffness * depth + damping * rate).max(0.0),
            ContactModel::HuntCrossley { stiffness, exponent, damping } => {
                let dn = depth.powf(exponent);
                (stiffness * dn + damping * dn * rate).max(0.0)
            }
        }
    }

    /// The kind of law.
    pub fn kind(&self) -> ContactKind {
        match self {
            ContactModel::KelvinVoigt { .. } => ContactKind::KelvinVoigt,
            ContactModel::HuntCrossley { .. } => ContactKind::HuntCrossley,
        }
    }
}

/// Which contact law.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    /// [`ContactModel::KelvinVoigt`].
    KelvinVoigt,
    /// [`ContactModel::HuntCrossley`].
    HuntCrossley,
}

/// A contact law computed from a cited tissue modulus and the instrument's tip.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MaterialContact {
    /// The cited material.
    pub material: &'static Material,
    /// Radius of the instrument's tip (m): a sphere for Hunt-Crossley (Hertz), a flat punch for
    /// Kelvin-Voigt (Boussinesq).
    pub tip_radius: f64,
    /// Hunt-Crossley's damping factor `alpha` (s/m), `lambda = 3/2 alpha k` (Marhefka and Orin).
    pub alpha: f64,
    /// Kelvin-Voigt's retardation time (s), `b = k tau`.
    pub retardation_time: f64,
}

impl MaterialContact {
    /// The law of kind `kind` for this material and tip.
    pub fn law(&self, kind: ContactKind) -> ContactModel {
        match kind {
            ContactKind::HuntCrossley => {
                let k = self.material.hertz_stiffness(self.tip_radius);
                ContactModel::HuntCrossley { stiffness: k, exponent: 1.5, damping: 1.5 * self.alpha * k }
            }
            ContactKind::KelvinVoigt => {
                let k = self.material.punch_stiffness(self.tip_radius);
                ContactModel::KelvinVoigt { stiffness: k, damping: k * self.retardation_time }
            }
        }
    }
}

/// A tissue's contact: the law in use and, when it was computed from a cited material, where
/// it came from.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "ContactSpec", into = "ContactSpec")]
pub struct Contact {
    /// The law.
    pub law: ContactModel,
    /// The cited material and tip it was computed from, if it was.
    pub material: Option<MaterialContact>,
}

impl Contact {
    /// A contact given by its law alone.
    pub fn from_law(law: ContactModel) -> Self {
        Contact { law, material: None }
    }

    /// The normal force at penetration `depth` (m) and rate `rate` (m/s).
    #[inline]
    pub fn force(&self, depth: f64, rate: f64) -> f64 {
        self.law.force(depth, rate)
    }
}

/// `[plant.environment.tissue.contact]` as written: either a cited material and the tip, or the
/// law's own coefficients.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct ContactSpec {
    model: ContactKind,
    #[serde(skip_serializing_if = "Option::is_none")]
    material: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tip_radius: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    alpha: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    retardation_time: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    stiffness: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    exponent: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    damping: Option<f64>,
}

const CONTACT: &str = "plant.environment.tissue.contact";

fn need(v: Option<f64>, key: &str, why: &str) -> Result<f64, String> {
    v.ok_or_else(|| format!("`{key}` is missing: {why}"))
}

/// The largest magnitude a contact or needle coefficient may have (SI units): far above any
/// tissue's (a stiffness of 1e9 N/m is steel on steel), low enough that no typing slip makes the
/// contact diverge.
const COEFFICIENT_MAX: f64 = 1e9;

/// `v` positive (or non-negative) and at most [`COEFFICIENT_MAX`].
fn checked(v: f64, key: &str, positive: bool) -> Result<f64, String> {
    let ok = v <= COEFFICIENT_MAX && if positive { v > 0.0 } else { v >= 0.0 };
    if ok {
        Ok(v)
    } else {
        let sign = if positive { "positive" } else { "non-negative" };
        Err(format!("`{key}` = {v}: must be {sign} and at most {COEFFICIENT_MAX:e}"))
    }
}

impl TryFrom<ContactSpec> for Contact {
    type Error = String;

    fn try_from(s: ContactSpec) -> Result<Self, String> {
        let key = |k: &str| format!("{CONTACT}.{k}");
        if let Some(name) = &s.material {
            let material = literature::material(name).ok_or_else(|| {
                format!(
                    "`{}` = \"{name}\": no such tissue set; the sets are {}",
                    key("material"),
                    literature::material_names()
                )
            })?;
            for (k, v) in [("stiffness", s.stiffness), ("exponent", s.exponent), ("damping", s.damping)] {
                if v.is_some() {
                    return Err(format!("`{}`: give either a material or the law's coefficients, not both", key(k)));
                }
            }
            let why = "a material's contact law needs the instrument's tip";
            let tip_radius = checked(need(s.tip_radius, &key("tip_radius"), why)?, &key("tip_radius"), true)?;
            // The viscous term of the law in use must be given; the other law's may be, so that
            // experiments can compare the two on the same tissue.
            let (alpha, retardation_time) = match s.model {
                ContactKind::HuntCrossley => (
                    need(s.alpha, &key("alpha"), "Hunt-Crossley's damping factor (s/m)")?,
                    s.retardation_time.unwrap_or(0.0),
                ),
                ContactKind::KelvinVoigt => (
                    s.alpha.unwrap_or(0.0),
                    need(s.retardation_time, &key("retardation_time"), "Kelvin-Voigt's retardation time (s)")?,
                ),
            };
            let mc = MaterialContact {
                material,
                tip_radius,
                alpha: checked(alpha, &key("alpha"), false)?,
                retardation_time: checked(retardation_time, &key("retardation_time"), false)?,
            };
            return Ok(Contact { law: mc.law(s.model), material: Some(mc) });
        }
        for (k, v) in [("tip_radius", s.tip_radius), ("alpha", s.alpha), ("retardation_time", s.retardation_time)] {
            if v.is_some() {
                return Err(format!("`{}` belongs to a material's contact law: name the `material`", key(k)));
            }
        }
        let why = "without a material, the law's own coefficients";
        let stiffness = checked(need(s.stiffness, &key("stiffness"), why)?, &key("stiffness"), true)?;
        let damping = checked(need(s.damping, &key("damping"), why)?, &key("damping"), false)?;
        let law = match s.model {
            ContactKind::KelvinVoigt => {
                if s.exponent.is_some() {
                    return Err(format!("`{}`: Kelvin-Voigt is linear, it has no exponent", key("exponent")));
                }
                ContactModel::KelvinVoigt { stiffness, damping }
            }
            ContactKind::HuntCrossley => ContactModel::HuntCrossley {
                stiffness,
                exponent: checked(need(s.exponent, &key("exponent"), why)?, &key("exponent"), true)?,
                damping,
            },
        };
        Ok(Contact::from_law(law))
    }
}

impl From<Contact> for ContactSpec {
    fn from(c: Contact) -> Self {
        let mut s = ContactSpec {
            model: c.law.kind(),
            material: None,
            tip_radius: None,
            alpha: None,
            retardation_time: None,
            stiffness: None,
            exponent: None,
            damping: None,
        };
        match (c.material, c.law) {
            (Some(m), _) => {
                s.material = Some(m.material.name.to_string());
                s.tip_radius = Some(m.tip_radius);
                s.alpha = Some(m.alpha);
                s.retardation_time = Some(m.retardation_time);
            }
            (None, ContactModel::KelvinVoigt { stiffness, damping }) => {
                s.stiffness = Some(stiffness);
                s.damping = Some(damping);
            }
            (None, ContactModel::HuntCrossley { stiffness, exponent, damping }) => {
                s.stiffness = Some(stiffness);
                s.exponent = Some(exponent);
                s.damping = Some(damping);
            }
        }
        s
    }
}

/// A tissue block: a plane surface in the fulcrum frame and a spherical inclusion under it.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(try_from = "TissueSpec", into = "TissueSpec")]
pub struct TissueDescription {
    /// A point of the surface (F coordinates, m).
    pub surface_point: [f64; 3],
    /// Unit normal of the surface, out of the tissue (towards the fulcrum).
    pub surface_normal: [f64; 3],
    /// The tissue's contact law.
    pub contact: Contact,
    /// Centre of the inclusion (F coordinates, m).
    pub inclusion_centre: [f64; 3],
    /// Radius of the inclusion (m).
    pub inclusion_radius: f64,
    /// Extra stiffness felt once the indentation reaches the inclusion (N/m).
    pub inclusion_stiffness: f64,
    /// The cited material the inclusion's stiffness was computed from, if it was: the flat-punch
    /// stiffness of that material at the contact's tip.
    pub inclusion_material: Option<&'static Material>,
}

/// `[plant.environment.tissue]` as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct TissueSpec {
    surface_point: [f64; 3],
    surface_normal: [f64; 3],
    contact: Contact,
    inclusion_centre: [f64; 3],
    inclusion_radius: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    inclusion_stiffness: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    inclusion_material: Option<String>,
}

impl TryFrom<TissueSpec> for TissueDescription {
    type Error = String;

    fn try_from(s: TissueSpec) -> Result<Self, String> {
        const KEY: &str = "plant.environment.tissue";
        let (inclusion_stiffness, inclusion_material) = match (&s.inclusion_material, s.inclusion_stiffness) {
            (Some(name), None) => {
                let m = literature::material(name).ok_or_else(|| {
                    format!(
                        "`{KEY}.inclusion_material` = \"{name}\": no such tissue set; the sets are {}",
                        literature::material_names()
                    )
                })?;
                let tip = s.contact.material.map(|c| c.tip_radius).ok_or_else(|| {
                    format!("`{KEY}.inclusion_material` needs the contact's `tip_radius`: give the contact a material")
                })?;
                (m.punch_stiffness(tip), Some(m))
            }
            (None, Some(k)) => (checked(k, &format!("{KEY}.inclusion_stiffness"), false)?, None),
            _ => {
                return Err(format!("give exactly one of `{KEY}.inclusion_material` and `{KEY}.inclusion_stiffness`"));
            }
        };
        Ok(TissueDescription {
            surface_point: s.surface_point,
            surface_normal: s.surface_normal,
            contact: s.contact,
            inclusion_centre: s.inclusion_centre,
            inclusion_radius: s.inclusion_radius,
            inclusion_stiffness,
            inclusion_material,
        })
    }
}

impl From<TissueDescription> for TissueSpec {
    fn from(t: TissueDescription) -> Self {
        TissueSpec {
            surface_point: t.surface_point,
            surface_normal: t.surface_normal,
            contact: t.contact,
            inclusion_centre: t.inclusion_centre,
            inclusion_radius: t.inclusion_radius,
            inclusion_stiffness: t.inclusion_material.is_none().then_some(t.inclusion_stiffness),
            inclusion_material: t.inclusion_material.map(|m| m.name.to_string()),
        }
    }
}

impl TissueDescription {
    /// Penetration of a tool point `p` below the surface (m).
    pub fn depth(&self, p: &Vector3<f64>) -> f64 {
        let n = Vector3::from(self.surface_normal).normalize();
        (Vector3::from(self.surface_point) - p).dot(&n)
    }

    /// The force on a tool point at `p` moving at `v` (F coordinates): along the surface normal,
    /// the tissue's law plus the inclusion's spring once the indentation reaches its top.
    pub fn force(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let n = Vector3::from(self.surface_normal).normalize();
        let depth = self.depth(p);
        if depth <= 0.0 {
            return Vector3::zeros();
        }
        let rate = -v.dot(&n);
        let mut f = self.contact.force(depth, rate);
        // The inclusion: under the tool, its top is at the depth where the tool's line meets it.
        if let Some(top) = self.inclusion_top(p)
            && depth > top
        {
            f += self.inclusion_stiffness * (depth - top);
        }
        n * f
    }

    /// The depth under the surface of the inclusion's top on the normal through `p` (m), `None`
    /// where that line misses it.
    pub fn inclusion_top(&self, p: &Vector3<f64>) -> Option<f64> {
        let n = Vector3::from(self.surface_normal).normalize();
        let c = Vector3::from(self.inclusion_centre);
        let below = (Vector3::from(self.surface_point) - c).dot(&n); // centre depth
        let lateral = ((p - c) - n * (p - c).dot(&n)).norm();
        (lateral < self.inclusion_radius)
            .then(|| below - (self.inclusion_radius * self.inclusion_radius - lateral * lateral).sqrt())
    }
}

/// Needle insertion (Okamura, Simone and O'Leary 2004): before puncture the capsule deforms with
/// a stiffness force `a1 z + a2 z^2`; at the puncture force it gives way; after it, friction along
/// the inserted length in the paper's modified Karnopp form (per unit length: Coulomb and viscous
/// terms for each direction of motion, and a static band in which the shaft sticks and holds its
/// force up to the static friction), and a cutting force at the tip while advancing.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(try_from = "NeedleSpec", into = "NeedleSpec")]
pub struct NeedleDescription {
    /// Linear stiffness of the capsule before puncture (N/m).
    pub a1: f64,
    /// Quadratic stiffness of the capsule (N/m^2).
    pub a2: f64,
    /// Force at which the capsule punctures (N).
    pub puncture_force: f64,
    /// Coulomb friction per inserted length `[withdrawing, inserting]` (N/m); the withdrawing
    /// one negative.
    pub coulomb: [f64; 2],
    /// Viscous friction per inserted length `[withdrawing, inserting]` (N s/m^2); the withdrawing
    /// one negative.
    pub viscous: [f64; 2],
    /// Static friction per inserted length `[withdrawing, inserting]` (N/m).
    pub static_friction: [f64; 2],
    /// Cutting force at the tip while advancing (N).
    pub cutting_force: f64,
    /// Half-width of the static band of the Karnopp model, `Delta v / 2` (m/s).
    pub stick_speed: f64,
    /// The cited set the coefficients come from, if they do.
    pub set: Option<&'static NeedleSet>,
}

/// `[plant.environment.needle]` as written: a cited set, or the coefficients.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct NeedleSpec {
    #[serde(skip_serializing_if = "Option::is_none")]
    set: Option<String>,
    stick_speed: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    a1: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    a2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    puncture_force: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    coulomb: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    viscous: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    static_friction: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    cutting_force: Option<f64>,
}

impl TryFrom<NeedleSpec> for NeedleDescription {
    type Error = String;

    fn try_from(s: NeedleSpec) -> Result<Self, String> {
        const KEY: &str = "plant.environment.needle";
        let stick_speed = checked(s.stick_speed, &format!("{KEY}.stick_speed"), true)?;
        if let Some(name) = &s.set {
            let set = literature::needle(name).ok_or_else(|| {
                format!("`{KEY}.set` = \"{name}\": no such needle set; the sets are {}", literature::needle_names())
            })?;
            let given = [
                ("a1", s.a1.is_some()),
                ("a2", s.a2.is_some()),
                ("puncture_force", s.puncture_force.is_some()),
                ("coulomb", s.coulomb.is_some()),
                ("viscous", s.viscous.is_some()),
                ("static_friction", s.static_friction.is_some()),
                ("cutting_force", s.cutting_force.is_some()),
            ];
            if let Some((k, _)) = given.iter().find(|(_, g)| *g) {
                return Err(format!("`{KEY}.{k}`: give either a `set` or the coefficients, not both"));
            }
            return Ok(NeedleDescription::from_set(set, stick_speed));
        }
        let why = "without a `set`, the model's coefficients";
        let key = |k: &str| format!("{KEY}.{k}");
        let pair = |v: Option<[f64; 2]>, k: &str| -> Result<[f64; 2], String> {
            let p = v.ok_or_else(|| format!("`{}` is missing: {why}", key(k)))?;
            if !(p[0].is_finite() && p[1].is_finite() && p[0] <= 0.0 && p[1] >= 0.0) {
                return Err(format!("`{}` = {p:?}: [withdrawing <= 0, inserting >= 0]", key(k)));
            }
            Ok(p)
        };
        Ok(NeedleDescription {
            a1: checked(need(s.a1, &key("a1"), why)?, &key("a1"), true)?,
            a2: checked(need(s.a2, &key("a2"), why)?, &key("a2"), false)?,
            puncture_force: checked(
                need(s.puncture_force, &key("puncture_force"), why)?,
                &key("puncture_force"),
                true,
            )?,
            coulomb: pair(s.coulomb, "coulomb")?,
            viscous: pair(s.viscous, "viscous")?,
            static_friction: pair(s.static_friction, "static_friction")?,
            cutting_force: checked(need(s.cutting_force, &key("cutting_force"), why)?, &key("cutting_force"), false)?,
            stick_speed,
            set: None,
        })
    }
}

impl From<NeedleDescription> for NeedleSpec {
    fn from(n: NeedleDescription) -> Self {
        match n.set {
            Some(set) => NeedleSpec {
                set: Some(set.name.to_string()),
                stick_speed: n.stick_speed,
                a1: None,
                a2: None,
                puncture_force: None,
                coulomb: None,
                viscous: None,
                static_friction: None,
                cutting_force: None,
            },
            None => NeedleSpec {
                set: None,
                stick_speed: n.stick_speed,
                a1: Some(n.a1),
                a2: Some(n.a2),
                puncture_force: Some(n.puncture_force),
                coulomb: Some(n.coulomb),
                viscous: Some(n.viscous),
                static_friction: Some(n.static_friction),
                cutting_force: Some(n.cutting_force),
            },
        }
    }
}

/// The phase of a needle insertion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum NeedlePhase {
    /// Outside the tissue.
    Outside,
    /// Pressing on the capsule, not yet through.
    Deflecting,
    /// Through the capsule.
    Inserted,
}

/// The state of a needle insertion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeedleState {
    /// Phase.
    pub phase: NeedlePhase,
    /// The shaft's friction force at the last step (N, positive pushes the needle out): what a
    /// sticking shaft holds.
    pub friction: f64,
}

impl NeedleState {
    /// A needle outside the tissue.
    pub fn outside() -> Self {
        NeedleState { phase: NeedlePhase::Outside, friction: 0.0 }
    }
}

impl NeedleDescription {
    /// The model of a cited set, with a static band of half-width `stick_speed` (m/s).
    pub fn from_set(set: &'static NeedleSet, stick_speed: f64) -> Self {
        NeedleDescription {
            a1: set.a1,
            a2: set.a2,
            puncture_force: set.puncture_force,
            coulomb: set.coulomb,
            viscous: set.viscous,
            static_friction: set.static_friction,
            cutting_force: set.cutting_force,
            stick_speed,
            set: Some(set),
        }
    }

    /// The force resisting the needle (positive pushes it back out) at tip `depth` below the
    /// surface (m) moving inward at `rate` (m/s); updates the phase.
    pub fn force(&self, s: &mut NeedleState, depth: f64, rate: f64) -> f64 {
        if depth <= 0.0 {
            *s = NeedleState::outside();
            return 0.0;
        }
        match s.phase {
            NeedlePhase::Outside | NeedlePhase::Deflecting => {
                s.phase = NeedlePhase::Deflecting;
                let f = self.a1 * depth + self.a2 * depth * depth;
                if f < self.puncture_force {
                    return f;
                }
                s.phase = NeedlePhase::Inserted;
                self.inserted_force(s, depth, rate)
            }
            NeedlePhase::Inserted => self.inserted_force(s, depth, rate),
        }
    }

    fn inserted_force(&self, s: &mut NeedleState, length: f64, rate: f64) -> f64 {
        let [cn, cp] = self.coulomb;
        let [bn, bp] = self.viscous;
        let [dn, dp] = self.static_friction;
        s.friction = if rate >= self.stick_speed {
            length * (cp + bp * rate)
        } else if rate <= -self.stick_speed {
            // The withdrawing coefficients are negative: a force that pulls the needle in.
            length * (cn + bn * rate.abs())
        } else {
            // Sticking: the shaft holds what it carried, up to the static friction.
            s.friction.clamp(length * dn, length * dp)
        };
        let cutting = if rate >= self.stick_speed { self.cutting_force } else { 0.0 };
        s.friction + cutting
    }

    /// The depth at which the capsule punctures (m): where `a1 z + a2 z^2` reaches the puncture
    /// force.
    pub fn puncture_depth(&self) -> f64 {
        if self.a2 == 0.0 {
            return self.puncture_force / self.a1;
        }
        (-self.a1 + (self.a1 * self.a1 + 4.0 * self.a2 * self.puncture_force).sqrt()) / (2.0 * self.a2)
    }
}

/// The abdominal wall at the trocar: a lateral spring-damper on the tool arm when its axis does
/// not pass through the fulcrum (Sec. I: "the stiffness of the inflated abdominal wall").
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrocarDescription {
    /// Lateral stiffness of the wall at the port (N/m).
    pub stiffness: f64,
    /// Lateral damping (N s/m).
    pub damping: f64,
}

impl TrocarDescription {
    /// The force on the tool arm, whose axis passes through `point` with unit direction `axis`
    /// (F coordinates), the arm moving at `velocity` where it crosses the wall: it pushes the arm
    /// back towards the fulcrum (the origin), perpendicular to the arm.
    pub fn force(&self, point: &Vector3<f64>, axis: &Vector3<f64>, velocity: &Vector3<f64>) -> Vector3<f64> {
        let a = axis.normalize();
        // The point of the axis nearest the fulcrum, and the arm's offset from it.
        let nearest = point - a * point.dot(&a);
        let v_perp = velocity - a * velocity.dot(&a);
        -(nearest * self.stiffness + v_perp * self.damping)
    }
}

/// The `[plant.tissue]`, `[plant.needle]` and `[plant.trocar]` sections together.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentDescription {
    /// The tissue block.
    pub tissue: TissueDescription,
    /// The needle.
    pub needle: NeedleDescription,
    /// The trocar.
    pub trocar: TrocarDescription,
}
