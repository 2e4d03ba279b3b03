//! Analytic Jacobians against central finite differences.

#[allow(missing_docs)]
mod common;

use common::*;
use fulcrum_kinematics::SlaveJoints;
use fulcrum_kinematics::se3::{Se3, log6};
use fulcrum_kinematics::slave::NewtonOptions;
use nalgebra::{Matrix6, Vector6};

/// Spatial twist of a path at `g0`: `log(g(+h) g(-h)^-1) / 2h`, to second order.
fn spatial_fd(plus: &Se3, minus: &Se3, h: f64) -> Vector6<f64> {
    log6(&plus.compose(&minus.inverse())) / (2.0 * h)
}

fn body_fd(plus: &Se3, minus: &Se3, h: f64) -> Vector6<f64> {
    log6(&minus.inverse().compose(plus)) / (2.0 * h)
}

#[test]
fn master_jacobians_match_finite_differences() {
    let robot = robot();
    let m = &robot.master;
    let mut rng = rng(3);
    let h = 1e-6;
    for _ in 0..200 {
        let q: [f64; 6] = std::array::from_fn(|i| uniform(&mut rng, m.limits[i]) * 0.95);
        let js = m.jacobian_space(&q);
        let jb = m.jacobian_body(&q);
        for i in 0..6 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (gp, gm) = (m.fk(&qp), m.fk(&qm));
            let s_err = (spatial_fd(&gp, &gm, h) - js.column(i)).amax();
            let b_err = (body_fd(&gp, &gm, h) - jb.column(i)).amax();
            assert!(s_err < 1e-7 && b_err < 1e-7, "joint {i}: spatial {s_err:e}, body {b_err:e}");
        }
        // And fk_jacobian_body returns the same pose as fk.
        assert!(pose_distance(&m.fk_jacobian_body(&q).0, &m.fk(&q)) < 1e-15);
    }
}

#[test]
fn slave_jacobians_match_finite_differences_of_the_forward_map() {
    let robot = robot();
    let s = &robot.slave;
    let mut rng = rng(4);
    let h = 1e-6;
    let opts = NewtonOptions::default();
    let (mut checked, mut tried) = (0, 0);
    while checked < 200 {
        tried += 1;
        // About two random poses in three are reachable (round_trip.rs): the draw is bounded.
        assert!(tried < 1000, "only {checked} reachable poses in {tried}");
        let g = random_pose(&mut rng, s);
        let Ok(ik) = s.ik(&g, None) else { continue };
        let q = ik.joints;
        let (g0, js) = s.jacobian_space(&ik.theta_f, &q).unwrap();
        let (_, jb) = s.jacobian_body(&ik.theta_f, &q).unwrap();
        assert!(pose_distance(&g0, &g) < 1e-9);
        let mut fd = Matrix6::zeros();
        let mut fdb = Matrix6::zeros();
        for i in 0..6 {
            let mut a = q.to_array();
            let mut b = q.to_array();
            a[i] += h;
            b[i] -= h;
            let gp = s.fk(&SlaveJoints::from_array(a), Some(&ik.theta_f), &opts).unwrap().g_ft;
            let gm = s.fk(&SlaveJoints::from_array(b), Some(&ik.theta_f), &opts).unwrap().g_ft;
            fd.set_column(i, &spatial_fd(&gp, &gm, h));
            fdb.set_column(i, &body_fd(&gp, &gm, h));
        }
        let (es, eb) = ((fd - js).amax(), (fdb - jb).amax());
        assert!(es < 1e-6 && eb < 1e-6, "slave Jacobian: spatial {es:e}, body {eb:e} at {q:?}");
        checked += 1;
    }
}

#[test]
fn gross_stage_jacobian_matches_finite_differences_of_the_residuals() {
    let robot = robot();
    let s = &robot.slave;
    let mut rng = rng(5);
    let h = 1e-7;
    for _ in 0..200 {
        let tf = [rng_in(&mut rng, 0.4), rng_in(&mut rng, 0.4), rng_in(&mut rng, 0.5), uniform(&mut rng, s.insertion)];
        let l = [0.45, 0.46, 0.44];
        let (_, j) = s.gross_residual(&tf, &l);
        for c in 0..4 {
            let mut a = tf;
            let mut b = tf;
            a[c] += h;
            b[c] -= h;
            let d = (s.gross_residual(&a, &l).0 - s.gross_residual(&b, &l).0) / (2.0 * h);
            assert!((d - j.column(c)).amax() < 1e-7, "column {c}");
        }
    }
}

fn rng_in(rng: &mut rand_pcg::Pcg64, a: f64) -> f64 {
    uniform(rng, [-a, a])
}

#[test]
fn wrist_sensitivity_matches_finite_differences() {
    let robot = robot();
    let s = &robot.slave;
    let ik = s.ik(&Se3::from_translation(nalgebra::Vector3::new(0.03, -0.02, 0.16)), None).unwrap();
    let sens = s.axis_point_sensitivity(&ik.theta_f, 0.0).unwrap();
    let h = 1e-7;
    for c in 0..3 {
        let mut a = ik.joints.to_array();
        let mut b = a;
        a[c] += h;
        b[c] -= h;
        let opts = NewtonOptions::default();
        let pa = s.fk(&SlaveJoints::from_array(a), Some(&ik.theta_f), &opts).unwrap().g_ft.p;
        let pb = s.fk(&SlaveJoints::from_array(b), Some(&ik.theta_f), &opts).unwrap().g_ft.p;
        assert!(((pa - pb) / (2.0 * h) - sens.column(c)).amax() < 1e-6);
    }
}

#[test]
fn master_closed_form_equals_the_product_of_exponentials() {
    let robot = robot();
    let m = &robot.master;
    let mut rng = rng(6);
    for _ in 0..2000 {
        let q: [f64; 6] = std::array::from_fn(|i| uniform(&mut rng, m.limits[i]));
        assert!(pose_distance(&m.fk(&q), &m.fk_poe(&q)) < 1e-14);
        // The spatial Jacobian's columns are the adjoint-mapped twists of eq. (40).
        let js = m.jacobian_space(&q);
        let mut g = Se3::identity();
        for (i, (xi, qi)) in m.twists.iter().zip(q).enumerate() {
            let col = fulcrum_kinematics::se3::adjoint_apply(&g, xi);
            assert!((col - js.column(i)).amax() < 1e-14, "column {i}");
            g = g.compose(&fulcrum_kinematics::se3::exp6(xi, qi));
        }
    }
}

#[test]
fn master_zero_configuration_is_eq_41() {
    let robot = robot();
    let g = robot.master.fk(&[0.0; 6]);
    let (h, w) = (robot.description.master.h, robot.description.master.w);
    assert!((g.p - nalgebra::Vector3::new(0.0, -w, h)).norm() < 1e-15);
    assert!((g.r - nalgebra::Matrix3::identity()).amax() < 1e-15);
}
