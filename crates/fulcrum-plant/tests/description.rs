//! The `[plant]` section: bad parameter sets are refused at load, naming the key.

mod common;

use common::{plant_error, with};
use fulcrum_kinematics::RobotDescription;
use fulcrum_plant::{PlantDescription, SlaveAxes};

#[test]
fn the_built_in_plant_loads_and_integrates_at_10_khz() {
    let robot = RobotDescription::berkeley_ucsf_1999();
    let (_, p) = SlaveAxes::new(&robot).unwrap();
    assert!(p.dt <= 1e-4);
}

#[test]
fn negative_mass_is_refused() {
    let e = plant_error(&with("inertia = 0.5 ", "inertia = -0.5 "));
    assert!(e.contains("plant.linear_joint.load.inertia") && e.contains("-0.5"), "{e}");
}

#[test]
fn non_finite_values_are_refused() {
    let e = plant_error(&with("resistance = 2.0\n", "resistance = nan\n"));
    assert!(e.contains("plant.tool_roll.motor.resistance") && e.contains("NaN"), "{e}");
    let e = plant_error(&with("length = 0.90", "length = inf"));
    assert!(e.contains("plant.hydraulic.sections[0].length"), "{e}");
}

#[test]
fn a_bad_tactile_pitch_is_refused_and_a_missing_array_is_the_default() {
    let e = plant_error(&with("pitch = 6.0e-4", "pitch = 0.0"));
    assert!(e.contains("plant.tactile.pitch") && e.contains('0'), "{e}");
    let e = plant_error(&with("pitch = 6.0e-4", "pitch = nan"));
    assert!(e.contains("plant.tactile.pitch") && e.contains("NaN"), "{e}");
    let text = with("[plant.tactile]\npitch = 6.0e-4", "");
    let robot = RobotDescription::from_toml_str(&text, "no tactile").unwrap();
    let plant = fulcrum_plant::Plant::new(&robot).expect("the plant without its array");
    assert_eq!(plant.description.tactile, fulcrum_plant::tactile::TactileDescription::default());
}

#[test]
fn zero_wall_modulus_and_bad_efficiency_are_refused() {
    let e = plant_error(&with("youngs_modulus = 3.447e6", "youngs_modulus = 0.0"));
    assert!(e.contains("plant.hydraulic.sections[0].youngs_modulus"), "{e}");
    let e = plant_error(&with("efficiency = 0.40", "efficiency = 1.4"));
    assert!(e.contains("plant.linear_joint.transmission.efficiency") && e.contains("1.4"), "{e}");
}

#[test]
fn zero_wall_thickness_is_refused() {
    // t = 0 makes d/t infinite.
    let e = plant_error(&with("d_over_t = 3.5", "d_over_t = inf"));
    assert!(e.contains("plant.hydraulic.sections[0].d_over_t") && e.contains("inf"), "{e}");
    let e = plant_error(&with("d_over_t = 2.2", "d_over_t = 0.0"));
    assert!(e.contains("plant.hydraulic.sections[1].d_over_t"), "{e}");
}

#[test]
fn unknown_and_missing_keys_are_refused() {
    let e = plant_error(&with("backlash = 1.0e-4", "backlash = 1.0e-4\nslop = 1"));
    assert!(e.contains("slop"), "{e}");
    let e = plant_error(&with("dt = 1.0e-4 # s: 10 kHz", ""));
    assert!(e.contains("missing field `dt`"), "{e}");
    let e = plant_error(&with("dt = 1.0e-4", "dt = 1.0e-3"));
    assert!(e.contains("plant.dt") && e.contains("0.001") && e.contains("[1e-5, 1e-4]"), "{e}");
    // Finer than 100 kHz is refused too: the hydraulic lines' segments grow as 1/dt.
    let e = plant_error(&with("dt = 1.0e-4", "dt = 1.0e-7"));
    assert!(e.contains("plant.dt") && e.contains("1e-7"), "{e}");
    // Every physical parameter has a plausible range, named with its key and value.
    let e = plant_error(&with("density = 998.0", "density = 1e308"));
    assert!(e.contains("plant.hydraulic.density") && e.contains("1e308") && e.contains("[5e2, 2e3]"), "{e}");
    let e = plant_error(&with("rotational_damping = 0.01", "rotational_damping = 0.5"));
    assert!(e.contains("plant.hand.rotational_damping") && e.contains("dt"), "{e}");
}

#[test]
fn a_description_without_a_plant_says_so() {
    let d = RobotDescription::berkeley_ucsf_1999();
    let e = PlantDescription::from_table(None).unwrap_err().to_string();
    assert!(e.contains("[plant]"));
    assert!(d.plant.is_some());
}
