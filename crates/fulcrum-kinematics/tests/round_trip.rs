//! Inverse then forward, and forward then inverse, over the whole workspace (Pinocchio-style
//! cross-checks of one algorithm against another).

#[allow(missing_docs)]
mod common;

use common::*;
use fulcrum_kinematics::slave::NewtonOptions;

const SAMPLES: usize = 10_000;

#[test]
fn ik_then_fk_recovers_the_pose_over_10k_random_poses() {
    let robot = robot();
    let s = &robot.slave;
    let mut rng = rng(1);
    let (mut ok, mut tried, mut worst) = (0, 0, 0.0f64);
    let mut max_iter = 0;
    while ok < SAMPLES {
        tried += 1;
        assert!(tried < 5 * SAMPLES, "too few reachable samples: {ok} of {tried}");
        let g = random_pose(&mut rng, s);
        let Ok(ik) = s.ik(&g, None) else { continue };
        // Cold start every time: the forward map must converge from the nominal pose anywhere.
        let fk = s.fk(&ik.joints, None, &NewtonOptions::default()).expect("fk converges");
        assert!(fk.residual <= 1e-12, "residual {}", fk.residual);
        max_iter = max_iter.max(fk.iterations);
        let err = pose_distance(&fk.g_ft, &g);
        worst = worst.max(err);
        assert!(err < 1e-9, "pose error {err:e} for joints {:?}", ik.joints);
        ok += 1;
    }
    eprintln!("IK->FK: {ok} of {tried} poses reachable; worst error {worst:e}; max Newton iterations {max_iter}");
}

#[test]
fn fk_then_ik_recovers_the_joints_over_10k_random_configurations() {
    let robot = robot();
    let s = &robot.slave;
    let mut rng = rng(2);
    let (mut ok, mut tried, mut worst) = (0, 0, 0.0f64);
    // Why configurations inside the actuated limits are outside the workspace: the passive joint
    // that FK's check names. Each one is counted; none is skipped without a reason.
    let mut outside: std::collections::BTreeMap<&'static str, usize> = Default::default();
    while ok < SAMPLES {
        tried += 1;
        assert!(tried < 2 * SAMPLES, "too few configurations in the workspace: {ok} of {tried}, {outside:?}");
        let j = random_joints(&mut rng, s);
        // Inside the actuated limits, the gross stage always assembles: FK answers.
        let fk = s.fk(&j, None, &NewtonOptions::default()).unwrap_or_else(|e| panic!("FK of {j:?}: {e}"));
        match s.check_passive(&fk.theta_f) {
            Ok(()) => {}
            Err(fulcrum_kinematics::KinematicsError::OutOfLimit { joint, .. }) => {
                *outside.entry(joint).or_default() += 1;
                // IK refuses the same pose.
                assert!(s.ik(&fk.g_ft, None).is_err(), "FK refuses {j:?} on {joint}, IK answers its pose");
                continue;
            }
            Err(e) => panic!("{e}"),
        }
        // FK accepts: IK must answer the pose, with the same joints.
        let ik = s.ik(&fk.g_ft, Some(&j)).unwrap_or_else(|e| panic!("FK accepts {j:?}, IK refuses its pose: {e}"));
        let (a, b) = (ik.joints.to_array(), j.to_array());
        let err = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        worst = worst.max(err);
        assert!(err < 1e-9, "joint error {err:e}: {a:?} vs {b:?}");
        // The intermediate gross-stage coordinates agree too.
        let tf_err = ik.theta_f.iter().zip(fk.theta_f).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(tf_err < 1e-9);
        ok += 1;
    }
    let refused: usize = outside.values().sum();
    eprintln!("FK->IK: {ok} of {tried} configurations in the workspace; outside: {outside:?}; worst error {worst:e}");
    // The passive limits cut a bounded part of the actuated box (about 14 % of it).
    assert!(refused * 4 < tried, "{refused} of {tried} outside the passive limits");
}

#[test]
fn warm_started_fk_tracks_a_continuous_path_in_few_iterations() {
    let robot = robot();
    let s = &robot.slave;
    let mut warm = None;
    let mut total = 0;
    let steps = 1000;
    for k in 0..steps {
        // A circle of radius 40 mm at 150 mm depth, 1 mm apart: a servo-rate path.
        let a = std::f64::consts::TAU * k as f64 / steps as f64;
        let p = nalgebra::Vector3::new(0.04 * a.cos(), 0.04 * a.sin(), 0.15);
        // Wrist straight along the tool arm: Rx(a) Ry(b) e3 = p / |p|.
        let n = p.normalize();
        let g = fulcrum_kinematics::SlaveModel::serial_fk(&[(-n.y).atan2(n.z), n.x.asin(), 0.0, p.norm(), 0.0, 0.0]);
        let ik = s.ik(&g, None).unwrap();
        let fk = s.fk(&ik.joints, warm.as_ref(), &NewtonOptions::default()).unwrap();
        total += fk.iterations;
        warm = Some(fk.theta_f);
        assert!((fk.g_ft.p - p).norm() < 1e-10);
    }
    let mean = total as f64 / steps as f64;
    assert!(mean <= 3.0, "mean Newton iterations when warm: {mean}");
}
