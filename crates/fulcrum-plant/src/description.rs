//! The `[plant]` section of the robot description: every physical parameter of the actuators,
//! SI units, validated strictly (unknown or missing keys, non-finite or out-of-range values are
//! refused naming the dotted key and the value). `docs/plant.md` gives the source of each number.

use serde::{Deserialize, Serialize};

/// The `[plant]` section.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlantDescription {
    /// Fixed integration step of the plant (s); at most 1e-4 (10 kHz or faster).
    pub dt: f64,
    /// Each linear joint of the gross stage (`l0`, `l1`, `l2`): DC servo motor on a lead screw.
    pub linear_joint: AxisDescription,
    /// The tool-arm roll `theta0`: direct-drive DC servo.
    pub tool_roll: AxisDescription,
    /// The wrist yaw `theta2`: DC servo outside the body pulling tendons.
    pub wrist_yaw: AxisDescription,
    /// The hydraulic lines to the millirobot's bladders (Sec. IV-A).
    pub hydraulic: HydraulicDescription,
    /// The wrist roll `theta1`: a pair of bladders turning the grasper (rad).
    pub roll: BladderJointDescription,
    /// The gripper: a pair of bladders closing the jaws; the coordinate is the jaw's closing
    /// travel (m).
    pub gripper: BladderJointDescription,
    /// The sensors.
    pub sensors: crate::sensors::SensorsDescription,
    /// The master device's dynamics.
    pub master: crate::master_device::MasterDeviceDescription,
    /// The surgeon's hand.
    pub hand: crate::master_device::HandDescription,
    /// Tissue, needle and trocar.
    pub environment: crate::tissue::EnvironmentDescription,
    /// The tactile array at the jaws' tip (optional: the default array where it is not given).
    #[serde(default)]
    pub tactile: crate::tactile::TactileDescription,
}

/// A joint moved by an antagonistic pair of water bladders, each at the end of its own line.
///
/// The pair is driven at `p0 + delta` and `p0 - delta`; the joint feels `2 delta area arm`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BladderJointDescription {
    /// Largest differential pressure `p1 - p2` the supply can command (Pa).
    pub supply_pressure: f64,
    /// Flow resistance of the manifold's valve and diaphragm chamber in front of the line
    /// (Pa s/m^3): near the first section's characteristic impedance, it absorbs the waves that
    /// return from the bladder.
    pub source_resistance: f64,
    /// Compliance of one bladder at rest, volume per pressure (m^3/Pa).
    pub bladder_compliance: f64,
    /// Effective area of one bladder (m^2).
    pub bladder_area: f64,
    /// Moment arm of the bladder force about the joint (m); 1 for a jaw that moves with the bladder.
    pub arm: f64,
    /// Inertia (kg m^2) or mass (kg) of the moving part.
    pub inertia: f64,
    /// Viscous friction (N m s/rad or N s/m).
    pub viscous_friction: f64,
    /// Elastic return of bladders and diaphragms, at the joint (N m/rad or N/m).
    pub stiffness: f64,
    /// Joint range `[min, max]` (rad or m): where the bladders bottom out.
    pub range: [f64; 2],
    /// Stiffness of the ends of the range (N m/rad or N/m).
    pub end_stop_stiffness: f64,
    /// Damping at the ends of the range.
    pub end_stop_damping: f64,
}

/// A brushed DC servo motor and its amplifier limits.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MotorDescription {
    /// Armature resistance (ohm).
    pub resistance: f64,
    /// Armature inductance (H).
    pub inductance: f64,
    /// Torque constant (N m / A).
    pub torque_constant: f64,
    /// Back-EMF constant (V s / rad).
    pub back_emf_constant: f64,
    /// Rotor inertia (kg m^2).
    pub rotor_inertia: f64,
    /// Viscous friction at the rotor (N m s / rad).
    pub viscous_friction: f64,
    /// Coulomb friction at the rotor (N m).
    pub coulomb_friction: f64,
    /// Amplifier current limit (A).
    pub current_limit: f64,
    /// Amplifier voltage limit (V).
    pub voltage_limit: f64,
}

/// How the motor drives its joint.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TransmissionDescription {
    /// Joint displacement per motor radian (m/rad for a lead screw: lead / 2 pi; rad/rad for a
    /// reduction: 1 / ratio; 1 for direct drive).
    pub ratio: f64,
    /// Efficiency in (0, 1]; losses apply in both directions of power flow.
    pub efficiency: f64,
    /// Stiffness of the coupling at the joint (N/m or N m/rad); 0 for a rigid coupling.
    pub stiffness: f64,
    /// Damping of the coupling at the joint (N s/m or N m s/rad).
    pub damping: f64,
    /// Total backlash (free play) at the joint (m or rad); needs a compliant coupling.
    pub backlash: f64,
}

/// What the joint moves, and its end stops.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LoadDescription {
    /// Mass or inertia moved by the joint, at the joint (kg or kg m^2).
    pub inertia: f64,
    /// Viscous friction at the joint (N s/m or N m s/rad).
    pub viscous_friction: f64,
    /// Coulomb friction at the joint (N or N m).
    pub coulomb_friction: f64,
    /// Stiffness of the end stops at the joint limits (N/m or N m/rad).
    pub end_stop_stiffness: f64,
    /// Damping of the end stops (N s/m or N m s/rad).
    pub end_stop_damping: f64,
}

/// One actuated axis: motor, transmission, load.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AxisDescription {
    /// The motor.
    pub motor: MotorDescription,
    /// The transmission.
    pub transmission: TransmissionDescription,
    /// The load.
    pub load: LoadDescription,
}

/// The fluid and the tubes of the hydraulic lines.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HydraulicDescription {
    /// Bulk modulus of the fluid `K` (Pa).
    pub bulk_modulus: f64,
    /// Density of the fluid `rho` (kg/m^3).
    pub density: f64,
    /// Dynamic viscosity of the fluid (Pa s): laminar losses in the tubes.
    pub viscosity: f64,
    /// The tube sections from the manifold to the bladders, in order.
    pub sections: Vec<TubeSectionDescription>,
    /// How the lines are simulated (`docs/plant.md`): `tlm`, the transmission-line method with
    /// frequency-dependent laminar friction (the default), or `segmented`, the reference ladder of
    /// lumped segments with the steady (Poiseuille) resistance.
    #[serde(default)]
    pub line_model: LineModel,
}

/// The simulation method of the hydraulic lines.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LineModel {
    /// Transmission-line elements (pure delays) joined through lumped frequency-dependent friction:
    /// a cost per step that does not grow with the line's length.
    #[default]
    Tlm,
    /// The reference: lumped segments of transit at least two steps, steady laminar resistance.
    Segmented,
}

/// One tube section of eq. (43).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TubeSectionDescription {
    /// Name used in reports (e.g. `thick`).
    pub name: String,
    /// Tube material, for reports.
    pub material: String,
    /// Diameter over wall thickness `d/t`.
    pub d_over_t: f64,
    /// Young's modulus of the wall `E` (Pa).
    pub youngs_modulus: f64,
    /// Inner diameter `d` (m).
    pub inner_diameter: f64,
    /// Length (m).
    pub length: f64,
    /// Retardation time of the wall, `eta / E` of a Kelvin-Voigt wall (s): its viscoelastic loss.
    pub wall_retardation_time: f64,
}

/// Why a plant description was refused.
#[derive(Debug, thiserror::Error)]
pub enum PlantDescriptionError {
    /// The description has no `[plant]` section.
    #[error("robot description has no [plant] section")]
    Missing,
    /// Unknown key, missing key, wrong type.
    #[error("robot description [plant]: {0}")]
    Parse(String),
    /// A value is not acceptable.
    #[error("robot description: `{key}` = {value}: {reason}")]
    Value {
        /// Dotted key.
        key: String,
        /// The value.
        value: String,
        /// What is wrong.
        reason: String,
    },
}

impl PlantDescription {
    /// Parses and validates the `[plant]` table of a robot description.
    pub fn from_table(table: Option<&toml::Table>) -> Result<Self, PlantDescriptionError> {
        let table = table.ok_or(PlantDescriptionError::Missing)?;
        let d: PlantDescription =
            fulcrum_kinematics::description::parse_section(table).map_err(PlantDescriptionError::Parse)?;
        d.validate()?;
        Ok(d)
    }

    fn validate(&self) -> Result<(), PlantDescriptionError> {
        // 10 kHz or faster, and no finer than 100 kHz: the hydraulic lines' segments grow as 1/dt.
        within("plant.dt", self.dt, 1e-5, 1e-4)?;
        for (name, a) in
            [("linear_joint", &self.linear_joint), ("tool_roll", &self.tool_roll), ("wrist_yaw", &self.wrist_yaw)]
        {
            a.validate(&format!("plant.{name}"))?;
        }
        let h = &self.hydraulic;
        // Liquids: from oils to mercury-free brines; a gas-laden liquid to a rigid one.
        within("plant.hydraulic.bulk_modulus", h.bulk_modulus, 1e7, 1e11)?;
        within("plant.hydraulic.density", h.density, 500.0, 2000.0)?;
        if h.sections.is_empty() {
            return Err(PlantDescriptionError::Value {
                key: "plant.hydraulic.sections".into(),
                value: "[]".into(),
                reason: "at least one tube section".into(),
            });
        }
        for (i, s) in h.sections.iter().enumerate() {
            let key = |k: &str| format!("plant.hydraulic.sections[{i}].{k}");
            within(&key("d_over_t"), s.d_over_t, 1.0, 100.0)?;
            // From soft elastomers to steel.
            within(&key("youngs_modulus"), s.youngs_modulus, 1e5, 3e11)?;
            within(&key("length"), s.length, 1e-3, 10.0)?;
            within(&key("inner_diameter"), s.inner_diameter, 1e-4, 0.05)?;
            within(&key("wall_retardation_time"), s.wall_retardation_time, 0.0, 1.0)?;
            if h.line_model == LineModel::Tlm && s.wall_retardation_time != 0.0 {
                return Err(PlantDescriptionError::Value {
                    key: key("wall_retardation_time"),
                    value: s.wall_retardation_time.to_string(),
                    reason: "the transmission-line model (plant.hydraulic.line_model = \"tlm\") has no wall loss; \
                             set it to 0 or choose line_model = \"segmented\""
                        .into(),
                });
            }
        }
        within("plant.hydraulic.viscosity", h.viscosity, 1e-5, 1.0)?;
        for (name, b) in [("roll", &self.roll), ("gripper", &self.gripper)] {
            b.validate(&format!("plant.{name}"))?;
        }
        let md = &self.master;
        for i in 0..6 {
            let key = |k: &str| format!("plant.master.{k}[{i}]");
            // kg m^2 for the revolute joints, kg for the insertion.
            within(&key("inertia"), md.inertia[i], 1e-7, 10.0)?;
            within(&key("viscous_friction"), md.viscous_friction[i], 0.0, 100.0)?;
            within(&key("coulomb_friction"), md.coulomb_friction[i], 0.0, 100.0)?;
            within(&key("motor_limit"), md.motor_limit[i], 0.0, 1000.0)?;
            within(&key("end_stop_stiffness"), md.end_stop_stiffness[i], 0.0, 1e7)?;
            within(&key("end_stop_damping"), md.end_stop_damping[i], 0.0, 1e4)?;
        }
        within("plant.master.handle_mass", md.handle_mass, 0.0, 10.0)?;
        for (k, g) in md.gravity.iter().enumerate() {
            within(&format!("plant.master.gravity[{k}]"), *g, -20.0, 20.0)?;
        }
        let hd = &self.hand;
        // A human hand and arm: masses of a few kilograms, stiffnesses to a few kN/m.
        for (k, v, hi) in [
            ("mass", hd.mass, 10.0),
            ("stiffness", hd.stiffness, 1e4),
            ("damping", hd.damping, 1e3),
            ("rotational_stiffness", hd.rotational_stiffness, 100.0),
            ("rotational_damping", hd.rotational_damping, 10.0),
        ] {
            within(&format!("plant.hand.{k}"), v, 0.0, hi)?;
        }
        let env = &self.environment;
        let t = &env.tissue;
        let n = nalgebra::Vector3::from(t.surface_normal).norm();
        if !(n.is_finite() && (n - 1.0).abs() < 1e-6) {
            return Err(PlantDescriptionError::Value {
                key: "plant.environment.tissue.surface_normal".into(),
                value: format!("{:?}", t.surface_normal),
                reason: "must be a unit vector".into(),
            });
        }
        // The contact law, the inclusion's stiffness and the needle's coefficients were checked
        // as they were read (a cited set or the coefficients, each positive where it must be).
        within("plant.environment.tissue.inclusion_radius", t.inclusion_radius, 1e-7, 0.1)?;
        for (k, v) in t.surface_point.iter().chain(&t.inclusion_centre).enumerate() {
            let name = if k < 3 { format!("surface_point[{k}]") } else { format!("inclusion_centre[{}]", k - 3) };
            within(&format!("plant.environment.tissue.{name}"), *v, -2.0, 2.0)?;
        }
        within("plant.environment.trocar.stiffness", env.trocar.stiffness, 0.0, 1e7)?;
        within("plant.environment.trocar.damping", env.trocar.damping, 0.0, 1e5)?;
        // From a MEMS array's tenths of a millimetre to a jaw's centimetre.
        within("plant.tactile.pitch", self.tactile.pitch, 1e-5, 0.01)?;
        let se = &self.sensors;
        for (name, e) in [
            ("linear_encoder", se.linear_encoder),
            ("tool_roll_encoder", se.tool_roll_encoder),
            ("wrist_yaw_encoder", se.wrist_yaw_encoder),
        ] {
            if !(1..=1 << 24).contains(&e.counts_per_rev) {
                return Err(bad(
                    &format!("plant.sensors.{name}.counts_per_rev"),
                    e.counts_per_rev as f64,
                    "between 1 and 16777216",
                ));
            }
        }
        for (name, a) in [("roll_sensor", &se.roll_sensor), ("gripper_sensor", &se.gripper_sensor)] {
            let key = |k: &str| format!("plant.sensors.{name}.{k}");
            // Volts, and the polynomial's coefficients in V per joint unit squared and cubed (a
            // millimetre-scale gripper has large ones).
            for (k, v, m) in [("offset", a.offset, 100.0), ("c2", a.c2, 1e9), ("c3", a.c3, 1e12)] {
                within(&key(k), v, -m, m)?;
            }
            within(&key("gain"), a.gain.abs(), 1e-3, 1e3)?;
            within(&key("noise_std"), a.noise_std, 0.0, 10.0)?;
            within(&key("drift_per_sqrt_s"), a.drift_per_sqrt_s, 0.0, 1.0)?;
            if !(1..=24).contains(&a.adc_bits) {
                return Err(bad(&key("adc_bits"), a.adc_bits as f64, "between 1 and 24"));
            }
            if !(a.adc_range[0] >= -100.0 && a.adc_range[1] <= 100.0 && a.adc_range[0] < a.adc_range[1]) {
                return Err(PlantDescriptionError::Value {
                    key: key("adc_range"),
                    value: format!("{:?}", a.adc_range),
                    reason: "within [-100, 100] V, min below max".into(),
                });
            }
        }
        Ok(())
    }
}

impl AxisDescription {
    fn validate(&self, key: &str) -> Result<(), PlantDescriptionError> {
        let m = &self.motor;
        // Small DC servo motors, from a few watts to a few kilowatts.
        for (k, v, lo, hi) in [
            ("resistance", m.resistance, 1e-3, 1e3),
            ("inductance", m.inductance, 1e-7, 1.0),
            ("torque_constant", m.torque_constant, 1e-4, 10.0),
            ("back_emf_constant", m.back_emf_constant, 1e-4, 10.0),
            ("rotor_inertia", m.rotor_inertia, 1e-10, 1.0),
            ("current_limit", m.current_limit, 1e-3, 1e3),
            ("voltage_limit", m.voltage_limit, 0.1, 1e3),
            ("viscous_friction", m.viscous_friction, 0.0, 10.0),
            ("coulomb_friction", m.coulomb_friction, 0.0, 10.0),
        ] {
            within(&format!("{key}.motor.{k}"), v, lo, hi)?;
        }
        let t = &self.transmission;
        within(&format!("{key}.transmission.ratio"), t.ratio, 1e-7, 10.0)?;
        within(&format!("{key}.transmission.efficiency"), t.efficiency, 1e-2, 1.0)?;
        for (k, v, hi) in
            [("stiffness", t.stiffness, 1e11), ("damping", t.damping, 1e6), ("backlash", t.backlash, 0.05)]
        {
            within(&format!("{key}.transmission.{k}"), v, 0.0, hi)?;
        }
        if t.backlash > 0.0 && t.stiffness == 0.0 {
            return Err(bad(
                &format!("{key}.transmission.backlash"),
                t.backlash,
                "backlash needs a compliant coupling (stiffness > 0)",
            ));
        }
        let l = &self.load;
        within(&format!("{key}.load.inertia"), l.inertia, 1e-8, 100.0)?;
        for (k, v, hi) in [
            ("viscous_friction", l.viscous_friction, 1e4),
            ("coulomb_friction", l.coulomb_friction, 1e3),
            ("end_stop_stiffness", l.end_stop_stiffness, 1e11),
            ("end_stop_damping", l.end_stop_damping, 1e6),
        ] {
            within(&format!("{key}.load.{k}"), v, 0.0, hi)?;
        }
        Ok(())
    }
}

impl BladderJointDescription {
    fn validate(&self, key: &str) -> Result<(), PlantDescriptionError> {
        for (k, v, lo, hi) in [
            ("supply_pressure", self.supply_pressure, 1e3, 1e8),
            ("source_resistance", self.source_resistance, 1e3, 1e16),
            ("bladder_compliance", self.bladder_compliance, 1e-18, 1e-6),
            ("bladder_area", self.bladder_area, 1e-8, 1e-2),
            // m for the roll; 1 (dimensionless) for the gripper, whose jaws move with the bladder.
            ("arm", self.arm, 1e-5, 1.0),
            ("inertia", self.inertia, 1e-12, 1.0),
            ("viscous_friction", self.viscous_friction, 0.0, 100.0),
            ("stiffness", self.stiffness, 0.0, 1e6),
            ("end_stop_stiffness", self.end_stop_stiffness, 0.0, 1e8),
            ("end_stop_damping", self.end_stop_damping, 0.0, 1e4),
        ] {
            within(&format!("{key}.{k}"), v, lo, hi)?;
        }
        within(&format!("{key}.range[0]"), self.range[0], -10.0, 10.0)?;
        within(&format!("{key}.range[1]"), self.range[1], -10.0, 10.0)?;
        if self.range[0] >= self.range[1] {
            return Err(PlantDescriptionError::Value {
                key: format!("{key}.range"),
                value: format!("{:?}", self.range),
                reason: "min must be below max".into(),
            });
        }
        Ok(())
    }
}

fn bad(key: &str, v: f64, reason: &str) -> PlantDescriptionError {
    // Very large and very small values in scientific notation (1e308, not 309 digits).
    let value =
        if v != 0.0 && v.is_finite() && !(1e-3..1e6).contains(&v.abs()) { format!("{v:e}") } else { v.to_string() };
    PlantDescriptionError::Value { key: key.to_string(), value, reason: reason.to_string() }
}

/// `v` within `[lo, hi]`: a physical parameter in its plausible range (NaN and infinities fail).
/// The ranges are wide (orders of magnitude around what a laparoscopic robot has) and exist so that
/// a typing slip cannot make a model diverge or a run take hours.
pub fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), PlantDescriptionError> {
    if v >= lo && v <= hi {
        return Ok(());
    }
    Err(bad(key, v, &format!("must be within [{lo:e}, {hi:e}] (SI units)")))
}
