//! Helpers shared by the tests that edit the built-in robot description.

use fulcrum_kinematics::RobotDescription;
use fulcrum_kinematics::description::BERKELEY_UCSF_1999;
use fulcrum_plant::Plant;

/// The built-in 1999 description with the first `old` replaced by `new`.
pub fn with(old: &str, new: &str) -> String {
    assert!(BERKELEY_UCSF_1999.contains(old), "{old}");
    BERKELEY_UCSF_1999.replacen(old, new, 1)
}

/// The message a description's plant is refused with; panics if it is accepted.
pub fn plant_error(text: &str) -> String {
    let robot = RobotDescription::from_toml_str(text, "test.toml").expect("kinematic part is valid");
    match Plant::new(&robot) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}
