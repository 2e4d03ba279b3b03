//! Scenarios: the built-in scripts parse and move smoothly; bad scripts are refused naming the key.

use fulcrum_kinematics::Robot;
use fulcrum_kinematics::se3::log3;
use fulcrum_sim::Workstation;
use fulcrum_sim::scenario::{BUILT_IN, Scenario, ScenarioError};

#[test]
fn the_built_in_scenarios_move_smoothly_and_their_velocities_agree_with_their_motion() {
    let robot = Robot::berkeley_ucsf_1999();
    let home = robot.master.fk(&[0.0; 6]);
    for (name, _) in BUILT_IN {
        let sc = Scenario::built_in(name).unwrap();
        assert!(sc.duration() > 10.0, "{name}: {} s", sc.duration());
        assert!(!sc.phases().is_empty());
        let dt = 1e-3;
        let n = (sc.duration() / dt) as usize;
        let mut prev = sc.sample(&home, 0.0);
        for i in 1..n {
            let h = sc.sample(&home, i as f64 * dt);
            let v = (h.pose.p - prev.pose.p) / dt;
            // No jumps: position and orientation change by what the velocities say.
            assert!(
                (v - 0.5 * (h.velocity + prev.velocity)).norm() < 2e-3,
                "{name} at {} s: {v:?} vs {:?}",
                i as f64 * dt,
                h.velocity
            );
            let w = log3(&(h.pose.r * prev.pose.r.transpose())) / dt;
            assert!(
                (w - 0.5 * (h.angular_velocity + prev.angular_velocity)).norm() < 2e-2,
                "{name} at {} s",
                i as f64 * dt
            );
            assert!((0.0..=1.0).contains(&h.grip), "{name}: grip {}", h.grip);
            prev = h;
        }
        // The motion starts and ends at rest at the home pose.
        assert!(sc.sample(&home, 0.0).velocity.norm() < 1e-12);
        let end = sc.sample(&home, sc.duration() + 1.0);
        assert!((end.pose.p - home.p).norm() < 1e-12 && end.velocity.norm() < 1e-12, "{name} does not return home");
    }
}

fn script(phase: &str) -> String {
    format!("[scenario]\nname = \"t\"\ndescription = \"d\"\n\n[[phases]]\n{phase}\n")
}

#[test]
fn a_bad_script_is_refused_naming_the_key_and_the_value() {
    let ok = "name = \"a\"\nwhat = \"b\"\nduration = 1.0\nposition_mm = [0.0, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\ngrip = 0.5";
    assert!(Scenario::from_script_str(&script(ok), "ok.toml").is_ok());
    let e =
        Scenario::from_script_str(&script(&ok.replace("duration = 1.0", "duration = -2.0")), "bad.toml").unwrap_err();
    assert!(
        e.to_string().contains("bad.toml")
            && e.to_string().contains("phases[0].duration")
            && e.to_string().contains("-2"),
        "{e}"
    );
    let e = Scenario::from_script_str(&script(&ok.replace("grip = 0.5", "grip = 2.0")), "bad.toml").unwrap_err();
    assert!(matches!(&e, ScenarioError::Value { key, .. } if key == "phases[0].grip"), "{e}");
    let e = Scenario::from_script_str(&script(&format!("{ok}\nspeed = 3.0")), "bad.toml").unwrap_err();
    assert!(matches!(e, ScenarioError::Parse { .. }) && e.to_string().contains("speed"), "{e}");
    let e = Scenario::from_script_str("phases = []\n[scenario]\nname = \"t\"\ndescription = \"d\"\n", "empty.toml")
        .unwrap_err();
    assert!(e.to_string().contains("at least one phase"), "{e}");
}

#[test]
fn an_unknown_scenario_names_the_choices() {
    let robot = Robot::berkeley_ucsf_1999();
    let e = Scenario::resolve("juggling", fulcrum_sim::jigsaws::Hand::Right, None, &robot.master).unwrap_err();
    assert!(e.to_string().contains("juggling") && e.to_string().contains("knot-tying"), "{e}");
}

#[test]
fn a_bad_control_section_is_refused_naming_the_key() {
    use fulcrum_kinematics::RobotDescription;
    use fulcrum_kinematics::description::BERKELEY_UCSF_1999;
    let build = |text: &str| Workstation::new(Robot::new(RobotDescription::from_toml_str(text, "t.toml").unwrap()));
    let e = build(&BERKELEY_UCSF_1999.replacen("servo_rate_hz = 1000.0", "servo_rate_hz = 3000.0", 1)).unwrap_err();
    assert!(e.to_string().contains("control.servo_rate_hz") && e.to_string().contains("3000"), "{e}");
    let e = build(&BERKELEY_UCSF_1999.replacen("position_scale = 0.5", "position_scale = 0.0", 1)).unwrap_err();
    assert!(e.to_string().contains("control.teleop.position_scale"), "{e}");
    let e = build(&BERKELEY_UCSF_1999.replacen("derivative_cutoff_hz = 20.0", "derivative_cutoff_hz = 0.0", 1))
        .unwrap_err();
    assert!(e.to_string().contains("control.servo.theta1.derivative_cutoff_hz"), "{e}");
    let e =
        build(&BERKELEY_UCSF_1999.replacen("home_wrist_yaw_deg = 20.0", "home_wrist_yaw_deg = 80.0", 1)).unwrap_err();
    assert!(e.to_string().contains("theta2"), "{e}");
    let e = build(&BERKELEY_UCSF_1999.replacen("points = 21", "points = 3", 1)).unwrap_err();
    assert!(e.to_string().contains("control.calibration.points"), "{e}");
}

#[test]
fn a_scenario_holds_a_needle_into_its_tissue_and_names_a_contact_it_does_not_know() {
    use fulcrum_sim::scenario::Contact;
    let sc = Scenario::built_in("needle").unwrap();
    assert_eq!(sc.tissue().unwrap().contact, Contact::Needle);
    assert_eq!(Scenario::built_in("palpation").unwrap().tissue().unwrap().contact, Contact::Block);
    let text = include_str!("../../../scenarios/needle.toml").replace("contact = \"needle\"", "contact = \"knife\"");
    let e = Scenario::from_script_str(&text, "bad contact").unwrap_err().to_string();
    assert!(e.contains("knife") && e.contains("needle") && e.contains("block"), "{e}");
}
