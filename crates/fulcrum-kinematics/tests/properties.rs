//! Property tests: the kinematics never returns a NaN, whatever the input.

use fulcrum_kinematics::se3::{Se3, exp3};
use fulcrum_kinematics::slave::NewtonOptions;
use fulcrum_kinematics::{KinematicsError, Robot, SlaveJoints};
use nalgebra::Vector3;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn slave_ik_is_finite_or_a_typed_error(
        x in -0.5f64..0.5, y in -0.5f64..0.5, z in -0.5f64..0.5,
        wx in -1.0f64..1.0, wy in -1.0f64..1.0, wz in -1.0f64..1.0, a in -3.2f64..3.2,
    ) {
        let robot = Robot::berkeley_ucsf_1999();
        let w = Vector3::new(wx, wy, wz);
        let r = if w.norm() > 1e-6 { exp3(&w.normalize(), a) } else { nalgebra::Matrix3::identity() };
        match robot.slave.ik(&Se3::new(r, Vector3::new(x, y, z)), None) {
            Ok(ik) => {
                prop_assert!(ik.joints.to_array().iter().all(|v| v.is_finite()));
                robot.slave.check_limits(&ik.joints).unwrap();
                robot.slave.check_passive(&ik.theta_f).unwrap();
            }
            // A refusal names the limit it would pass, with finite numbers.
            Err(KinematicsError::OutOfLimit { value, min, max, .. }) => {
                prop_assert!(value.is_finite() && min.is_finite() && max.is_finite());
                prop_assert!(value < min || value > max, "{value} within [{min}, {max}]");
            }
            Err(e) => prop_assert!(false, "an unexpected refusal: {e}"),
        }
    }

    #[test]
    fn slave_fk_is_finite_or_a_typed_error(
        l0 in 0.0f64..1.0, l1 in 0.0f64..1.0, l2 in 0.0f64..1.0,
        t0 in -4.0f64..4.0, t1 in -4.0f64..4.0, t2 in -4.0f64..4.0,
    ) {
        let robot = Robot::berkeley_ucsf_1999();
        let j = SlaveJoints { l0, l1, l2, theta0: t0, theta1: t1, theta2: t2 };
        let inside = robot.slave.check_limits(&j).is_ok();
        match robot.slave.fk(&j, None, &NewtonOptions::default()) {
            Ok(fk) => {
                prop_assert!(fk.g_ft.to_matrix().iter().all(|v| v.is_finite()));
                prop_assert!(fk.residual <= 1e-12);
            }
            // Inside the actuated limits the gross stage always assembles; outside them Newton
            // may find no assembly, and says so.
            Err(e) => {
                prop_assert!(!inside, "FK refused joints inside the limits: {e}");
                prop_assert!(matches!(e, KinematicsError::NotConverged { .. }), "{e}");
            }
        }
    }

    #[test]
    fn master_ik_recovers_reachable_poses(q in proptest::array::uniform6(-0.5f64..0.5)) {
        let robot = Robot::berkeley_ucsf_1999();
        let m = &robot.master;
        let mut q = q;
        q[2] *= 0.1; // the prismatic joint is in metres
        let g = m.fk(&q);
        let (sol, err) = m.ik_dls(&g, &[0.0; 6], &Default::default()).unwrap();
        prop_assert!(err < 1e-9);
        let back = m.fk(&sol);
        prop_assert!((back.to_matrix() - g.to_matrix()).abs().max() < 1e-8);
    }
}
