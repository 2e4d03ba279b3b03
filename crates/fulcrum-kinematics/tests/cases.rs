//! A configuration worked by hand (docs/kinematics.md), the branches of eq. (6), the wrist
//! singularity, and out-of-reach poses.

#[allow(missing_docs)]
mod common;

use common::*;
use fulcrum_kinematics::se3::{Se3, rot_y, rot_z};
use fulcrum_kinematics::slave::{Branch, NewtonOptions};
use fulcrum_kinematics::{KinematicsError, Robot, RobotDescription};
use nalgebra::Vector3;

#[test]
fn hand_worked_home_configuration() {
    // docs/kinematics.md, "A configuration worked by hand": tool arm on the F z axis, wrist
    // 150 mm past the fulcrum, wrist straight. Every arm is then sqrt(0.30^2 + 0.35^2) long.
    let robot = robot();
    let s = &robot.slave;
    let ik = s.ik(&Se3::from_translation(Vector3::new(0.0, 0.0, 0.15)), None).unwrap();
    let l = (0.30f64.powi(2) + 0.35f64.powi(2)).sqrt();
    assert!((l - 0.460_977_222_864_644_4).abs() < 1e-15);
    for v in [ik.joints.l0, ik.joints.l1, ik.joints.l2] {
        assert!((v - l).abs() < 1e-12, "{v} vs {l}");
    }
    assert!(ik.joints.theta0.abs() < 1e-12 && ik.joints.theta1.abs() < 1e-12 && ik.joints.theta2.abs() < 1e-12);
    // theta_p = (0, 0, l0, atan2(0.30, 0.35), 0): the platform U joint carries the inclination.
    let expected_p = [0.0, 0.0, l, 0.30f64.atan2(0.35), 0.0];
    for (a, b) in ik.theta_p.iter().zip(expected_p) {
        assert!((a - b).abs() < 1e-12, "{:?}", ik.theta_p);
    }
    assert_eq!(ik.branch, Branch::Singular);
}

#[test]
fn wrist_singularity_keeps_roll_continuous() {
    let robot = robot();
    let s = &robot.slave;
    // Tool arm tilted off the axis, wrist straight.
    let base = fulcrum_kinematics::SlaveModel::serial_fk(&[0.1, -0.05, 0.2, 0.15, 0.0, 0.0]);
    let r_a = s.ik(&base, None).unwrap();
    // Sweep yaw through zero at a fixed roll of 0.3 rad, feeding the previous solution.
    let mut prev = r_a.joints;
    prev.theta1 = 0.3;
    let mut seen = vec![];
    for k in -20..=20 {
        let yaw = k as f64 * 1e-3;
        let mut j = prev;
        j.theta2 = yaw;
        let g = s.fk(&j, None, &NewtonOptions::default()).unwrap().g_ft;
        let ik = s.ik(&g, Some(&prev)).unwrap();
        assert!((ik.joints.theta1 - 0.3).abs() < 1e-9, "roll jumped to {} at yaw {yaw}", ik.joints.theta1);
        assert!((ik.joints.theta2 - yaw).abs() < 1e-9);
        seen.push(ik.branch);
        prev = ik.joints;
    }
    assert!(seen.contains(&Branch::Positive) && seen.contains(&Branch::Negative) && seen.contains(&Branch::Singular));
}

#[test]
fn at_the_singularity_roll_is_the_previous_value_and_the_pose_is_exact() {
    let robot = robot();
    let s = &robot.slave;
    // Wrist straight (theta_s5 = 0) on a tilted tool arm: the wrist roll is not determined.
    let g = fulcrum_kinematics::SlaveModel::serial_fk(&[-0.12, 0.08, 0.5, 0.14, 0.0, 0.0]);
    let mut prev = s.ik(&g, None).unwrap().joints;
    prev.theta1 = -0.2;
    let ik = s.ik(&g, Some(&prev)).unwrap();
    assert_eq!(ik.branch, Branch::Singular);
    assert!((ik.joints.theta1 + 0.2).abs() < 1e-15);
    let fk = s.fk(&ik.joints, None, &NewtonOptions::default()).unwrap();
    assert!(pose_distance(&fk.g_ft, &g) < 1e-9);
}

fn wide_roll_robot() -> Robot {
    let mut d = RobotDescription::berkeley_ucsf_1999();
    d.slave.joint_limits.theta1 = [-std::f64::consts::PI, std::f64::consts::PI];
    Robot::new(d)
}

#[test]
fn both_branches_of_eq_6_reach_the_same_pose() {
    let robot = wide_roll_robot();
    let s = &robot.slave;
    let p = Vector3::new(0.02, -0.01, 0.15);
    let g0 = s.ik(&Se3::from_translation(p), None).unwrap();
    let mut j = g0.joints;
    j.theta2 = 0.4;
    j.theta1 = 0.25;
    let g = s.fk(&j, None, &NewtonOptions::default()).unwrap().g_ft;
    let pos = s.ik(&g, None).unwrap();
    assert_eq!(pos.branch, Branch::Positive);
    assert!((pos.joints.theta2 - 0.4).abs() < 1e-12 && (pos.joints.theta1 - 0.25).abs() < 1e-12);
    // A previous solution on the negative side selects the other branch: yaw -0.4, roll + pi.
    let mut prev = pos.joints;
    prev.theta2 = -0.4;
    prev.theta1 = 0.25 - std::f64::consts::PI;
    let neg = s.ik(&g, Some(&prev)).unwrap();
    assert_eq!(neg.branch, Branch::Negative);
    assert!((neg.joints.theta2 + 0.4).abs() < 1e-12);
    assert!((neg.joints.theta1 - (0.25 - std::f64::consts::PI)).abs() < 1e-12);
    // Both map back to g.
    for sol in [pos, neg] {
        let fk = s.fk(&sol.joints, None, &NewtonOptions::default()).unwrap();
        assert!(pose_distance(&fk.g_ft, &g) < 1e-9);
    }
    // The tool-arm roll differs between them by the yaw flip.
    assert!((pos.joints.theta0 - neg.joints.theta0).abs() > 1e-3);
}

#[test]
fn roll_limit_selects_the_only_feasible_branch_on_the_1999_robot() {
    let robot = robot();
    let s = &robot.slave;
    let g0 = s.ik(&Se3::from_translation(Vector3::new(0.0, 0.0, 0.15)), None).unwrap();
    let mut j = g0.joints;
    j.theta2 = -0.5;
    j.theta1 = 0.1;
    let g = s.fk(&j, None, &NewtonOptions::default()).unwrap().g_ft;
    let ik = s.ik(&g, None).unwrap();
    assert_eq!(ik.branch, Branch::Negative);
    assert!((ik.joints.theta1 - 0.1).abs() < 1e-12);
}

#[test]
fn out_of_reach_poses_are_typed_errors_naming_the_joint() {
    let robot = robot();
    let s = &robot.slave;
    // Too deep.
    let e = s.ik(&Se3::from_translation(Vector3::new(0.0, 0.0, 0.35)), None).unwrap_err();
    assert!(
        matches!(e, KinematicsError::OutOfLimit { joint: "insertion", value, .. } if (value - 0.35).abs() < 1e-12),
        "{e}"
    );
    // Roll beyond the 90 deg range of the 1999 millirobot, with the wrist bent so that the roll is
    // determined (at theta_s5 = 0 the tool-arm roll theta0 would take it up instead).
    let g = fulcrum_kinematics::SlaveModel::serial_fk(&[0.0, 0.0, 0.0, 0.15, 0.3, 1.2]);
    let e = s.ik(&g, None).unwrap_err();
    assert!(matches!(e, KinematicsError::OutOfLimit { joint: "theta1", .. }), "{e}");
    // With the wrist straight the same roll is reachable through theta0.
    let g = Se3::new(rot_z(1.2), Vector3::new(0.0, 0.0, 0.15));
    assert!((s.ik(&g, None).unwrap().joints.theta0 - 1.2).abs() < 1e-12);
    // Yaw beyond its range.
    let g = Se3::new(rot_y(1.3), Vector3::new(0.0, 0.0, 0.15));
    let e = s.ik(&g, None).unwrap_err();
    assert!(
        matches!(
            e,
            KinematicsError::OutOfLimit { joint: "theta2", .. } | KinematicsError::OutOfLimit { joint: "theta1", .. }
        ),
        "{e}"
    );
    // Far off axis: a linear joint or passive joint runs out.
    let e = s.ik(&Se3::from_translation(Vector3::new(0.15, 0.0, 0.12)), None).unwrap_err();
    match e {
        KinematicsError::OutOfLimit { joint, value, min, max } => {
            assert!(value < min || value > max, "{joint} {value} [{min}, {max}]");
        }
        other => panic!("expected OutOfLimit, got {other}"),
    }
    // NaN in.
    let e = s.ik(&Se3::from_translation(Vector3::new(f64::NAN, 0.0, 0.1)), None).unwrap_err();
    assert!(matches!(e, KinematicsError::NonFinite { .. }));
    let e = s
        .fk(
            &fulcrum_kinematics::SlaveJoints { l0: f64::INFINITY, ..Default::default() },
            None,
            &NewtonOptions::default(),
        )
        .unwrap_err();
    assert!(matches!(e, KinematicsError::NonFinite { .. }));
}

#[test]
fn newton_reports_non_convergence_with_a_typed_error() {
    let robot = robot();
    let s = &robot.slave;
    // Leg lengths no pose can satisfy: the five-DOF arm far longer than the others allow.
    let j = fulcrum_kinematics::SlaveJoints { l0: 2.0, l1: 0.36, l2: 0.36, ..Default::default() };
    let e = s.fk(&j, None, &NewtonOptions::default()).unwrap_err();
    assert!(matches!(e, KinematicsError::NotConverged { .. }), "{e}");
    // And an iteration cap of 1 from a cold start is reported as such.
    let ik = s.ik(&Se3::from_translation(Vector3::new(0.05, 0.03, 0.2)), None).unwrap();
    let e = s.fk(&ik.joints, None, &NewtonOptions { tolerance: 1e-12, max_iterations: 1 }).unwrap_err();
    assert!(matches!(e, KinematicsError::NotConverged { iterations: 1, .. }), "{e}");
}

#[test]
fn forward_kinematics_reports_passive_joints_past_their_limits_and_retries_cold() {
    use fulcrum_kinematics::KinematicsError;
    let robot = Robot::berkeley_ucsf_1999();
    let s = &robot.slave;
    let opts = NewtonOptions::default();
    // Inside every actuated limit, yet the tool is nearly out of the trocar.
    let j = fulcrum_kinematics::SlaveJoints { l0: 0.36, l1: 0.36, l2: 0.36, theta0: 0.0, theta1: 0.2, theta2: 0.3 };
    s.check_limits(&j).unwrap();
    let fk = s.fk(&j, None, &opts).unwrap();
    match s.check_passive(&fk.theta_f) {
        Err(KinematicsError::OutOfLimit { joint: "insertion", value, min, .. }) => {
            assert!(value < 0.01 && min == 0.03, "{value}");
        }
        other => panic!("{other:?}"),
    }
    // IK refuses that pose for the same reason.
    assert!(matches!(s.ik(&fk.g_ft, None), Err(KinematicsError::OutOfLimit { joint: "insertion", .. })));
    // The home pose passes.
    let home = s.ik(&s.home_pose(), None).unwrap();
    s.check_passive(&home.theta_f).unwrap();
    // A warm start far from the answer that does not converge is retried cold.
    // With a cap of 6 iterations: the cold start converges (in 4), the far warm start does not.
    let capped = NewtonOptions { max_iterations: 6, ..opts };
    let far = [1.2, -1.2, 3.0, 0.29];
    assert!(matches!(s.fk(&home.joints, Some(&far), &capped), Err(KinematicsError::NotConverged { .. })));
    let r = s.fk_retrying(&home.joints, Some(&far), &capped).unwrap();
    assert!((r.g_ft.p - s.home_pose().p).norm() < 1e-9);
}
