//! Prints the step response of every joint servo (for tuning the gains of a robot file).
use fulcrum_kinematics::{Robot, RobotDescription};
use fulcrum_sim::Workstation;
use fulcrum_sim::experiments::step_response;

fn main() {
    let path = std::env::args().nth(1);
    let desc = match path {
        Some(p) => RobotDescription::from_file(std::path::Path::new(&p)).expect("robot file"),
        None => RobotDescription::berkeley_ucsf_1999(),
    };
    let ws = Workstation::new(Robot::new(desc)).expect("workstation");
    let steps = [2e-3, 2e-3, 2e-3, 0.1, 0.2, 0.1, 2e-3];
    for (k, st) in steps.iter().enumerate() {
        let r = step_response(&ws, k, *st, 1.0);
        println!(
            "{:8} step {:8.4}  rise {:?}  overshoot {:5.1}%  settle {:?}  final err {:.2e}",
            fulcrum_control::SERVO_JOINTS[k],
            st,
            r.rise_time,
            r.overshoot * 100.0,
            r.settling_time,
            r.final_error
        );
    }
}
