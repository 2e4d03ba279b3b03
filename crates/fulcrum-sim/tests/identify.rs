//! Identification: the twin fitted to its own logs, made with a robot file whose parameters were
//! perturbed, recovers them; a parameter the log cannot determine is reported as such; bad input
//! is refused with a message that names it.

use std::io::Cursor;

use fulcrum_kinematics::{Robot, RobotDescription};
use fulcrum_sim::identify::{self, IdentifyError};
use fulcrum_sim::record::McapRecorder;
use fulcrum_sim::{RunOptions, Scenario, Workstation};

/// The built-in robot with the parameters at `keys` multiplied by `factors`.
fn perturbed(keys: &[&str], factors: &[f64]) -> RobotDescription {
    let d = RobotDescription::berkeley_ucsf_1999();
    let keys: Vec<String> = keys.iter().map(|k| k.to_string()).collect();
    let params = identify::params(&d, &keys).unwrap();
    let values: Vec<f64> = params.iter().zip(factors).map(|(p, f)| p.initial * f).collect();
    identify::with_values(&d, &params, &values).unwrap()
}

/// A log of `seconds` of the built-in suturing on a robot, as `fulcrum sim` writes it.
fn log_of(d: &RobotDescription, seconds: f64) -> Vec<u8> {
    let ws = Workstation::new(fulcrum_sim::checked_robot(d.clone()).unwrap()).unwrap();
    let sc = Scenario::built_in("suturing").unwrap();
    let meta = identify::geometry(d).into_iter().collect();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &meta).unwrap();
    fulcrum_sim::run(&ws, &sc, &RunOptions { duration: Some(seconds), seed: 3 }, &mut rec, |_, _| {}).unwrap();
    rec.finish().unwrap().into_inner()
}

#[test]
fn the_line_and_the_bladders_are_recovered_and_an_unseen_parameter_is_reported_so() {
    // The robot that made the log: its water 40 % more viscous (a colder line, a glycol mix),
    // its bladders' elastic return 30 % stiffer than the file the fit starts from says.
    let keys = ["plant.hydraulic.viscosity", "plant.roll.stiffness"];
    let truth = perturbed(&keys, &[1.4, 1.3]);
    let log = identify::read_log(&log_of(&truth, 2.0)).unwrap();
    let nominal = RobotDescription::berkeley_ucsf_1999();
    // An end stop the motion never reaches: nothing in the log depends on it.
    let mut asked: Vec<String> = keys.iter().map(|k| k.to_string()).collect();
    asked.push("plant.linear_joint.load.end_stop_stiffness".into());
    let id = identify::identify(&nominal, &log, &asked, &|_| {}).unwrap();
    for (p, want) in id.params.iter().zip([1.4e-3, 0.13]) {
        let v = p.value.unwrap_or_else(|| panic!("{} not determined: {:?}", p.key, p.why_not));
        assert!(p.identifiable, "{}", p.key);
        assert!((v - want).abs() <= 0.05 * want, "{}: {v} against the truth {want}", p.key);
        let [lo, hi] = p.ci95.unwrap();
        assert!(lo < v && v < hi, "{}: {v} outside its interval [{lo}, {hi}]", p.key);
    }
    let stop = &id.params[2];
    assert!(!stop.identifiable && stop.value.is_none() && stop.ci95.is_none(), "{stop:?}");
    assert!(stop.why_not.as_deref().is_some_and(|w| w.contains("does not change")), "{stop:?}");
    assert!(id.residual_after < id.residual_before, "{} -> {}", id.residual_before, id.residual_after);
    assert!(id.joints["theta1"].after < 0.5 * id.joints["theta1"].before, "{:?}", id.joints["theta1"]);
    assert!(id.commands_fitted);
    // The fitted robot file holds the determined values and leaves the other as it was.
    let fitted = id.fitted.as_ref().unwrap();
    let back = identify::params(fitted, &asked).unwrap();
    assert_eq!(back[0].initial, id.params[0].value.unwrap());
    assert_eq!(back[2].initial, 2.0e5);
}

#[test]
fn the_twins_own_log_replays_exactly_on_its_encoders() {
    // The same robot: the replay's expected encoder readings are within a count of the log's.
    let d = RobotDescription::berkeley_ucsf_1999();
    let log = identify::read_log(&log_of(&d, 0.5)).unwrap();
    let sim = identify::replay(&d, &log).unwrap();
    let count = std::f64::consts::TAU / 2000.0 * 3.183098861837907e-4;
    for (m, s) in log.measured.iter().zip(&sim.measured) {
        for k in 0..3 {
            assert!((m[k] - s[k]).abs() <= count, "l{k}: {} against {}", m[k], s[k]);
        }
    }
}

#[test]
fn bad_keys_are_refused_naming_them() {
    let d = RobotDescription::berkeley_ucsf_1999();
    let refuse = |key: &str| match identify::params(&d, &[key.to_string()]) {
        Err(IdentifyError::Key { key: k, reason }) => {
            assert_eq!(k, key);
            reason
        }
        other => panic!("{key}: {other:?}"),
    };
    assert!(refuse("plant.roll.no_such_thing").contains("no such key"));
    assert!(refuse("plant.nowhere.viscosity").contains("no table `plant.nowhere`"));
    assert!(refuse("plant.roll.range").contains("is not a number"));
    assert!(refuse("slave.tool_length").contains("only keys under `plant.` or `control.`"));
    assert!(refuse("plant.tool_roll.transmission.backlash").contains("nonzero guess"));
    assert!(refuse("plant").contains("inside its section"));
}

#[test]
fn a_log_without_the_topics_or_of_another_robot_is_refused() {
    // A log with no servo cycle in it.
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &Default::default()).unwrap();
    let empty = {
        use fulcrum_sim::record::Recorder;
        rec.record_safety(&[]).unwrap();
        rec.finish().unwrap().into_inner()
    };
    let e = identify::read_log(&empty).unwrap_err();
    assert!(matches!(e, IdentifyError::MissingTopic("/slave/setpoint_js")), "{e}");
    assert!(e.to_string().contains("/slave/setpoint_js"), "{e}");
    // A log of a robot with another slave geometry: its metadata says so.
    let d = RobotDescription::berkeley_ucsf_1999();
    let mut log = identify::read_log(&log_of(&d, 0.3)).unwrap();
    let mut slave: serde_json::Value = serde_json::from_str(&log.metadata["geometry.slave"]).unwrap();
    // The first leg's stroke, 10 % longer.
    let l0 = &mut slave["joint_limits"]["l0"][1];
    *l0 = serde_json::json!(l0.as_f64().expect("slave.joint_limits.l0") * 1.1);
    log.metadata.insert("geometry.slave".into(), slave.to_string());
    let d = RobotDescription::berkeley_ucsf_1999();
    let ws = Workstation::new(Robot::new(d.clone())).unwrap();
    let e = identify::check_robot(&log, &d, &ws).unwrap_err();
    assert!(e.to_string().contains("another [slave] section"), "{e}");
}

#[test]
fn friction_behind_the_servos_is_recovered_from_the_commands_and_a_notch_is_not_taken_for_a_value() {
    // 40 % more friction on the linear joints' loads and in the yaw's sheath, 30 % less at the
    // trocar. The encoders hardly see it (the servos' integral pushes the count back); the
    // commands carry the push. The arm's roll theta0 hardly moves in the scripts and its encoder
    // counts 0.18 deg: its objective is a notch at the truth and jagged around it.
    let keys = [
        "plant.linear_joint.load.coulomb_friction",
        "plant.tool_roll.load.coulomb_friction",
        "plant.wrist_yaw.load.coulomb_friction",
    ];
    let truth = perturbed(&keys, &[1.4, 0.7, 1.4]);
    let log = identify::read_log(&log_of(&truth, 2.0)).unwrap();
    let asked: Vec<String> = keys.iter().map(|k| k.to_string()).collect();
    let id = identify::identify(&RobotDescription::berkeley_ucsf_1999(), &log, &asked, &|_| {}).unwrap();
    for (p, want) in [(&id.params[0], 2.8), (&id.params[2], 7.0e-3)] {
        let v = p.value.unwrap_or_else(|| panic!("{} not determined: {:?}", p.key, p.why_not));
        assert!((v - want).abs() <= 0.05 * want, "{}: {v} against the truth {want}", p.key);
    }
    let roll = &id.params[1];
    assert!(!roll.identifiable && roll.value.is_none(), "{roll:?}");
    assert!(roll.why_not.as_deref().is_some_and(|w| w.contains("notch")), "{roll:?}");
}
