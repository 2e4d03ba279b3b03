//! The JIGSAWS reader, on a small generated recording, on malformed ones, and on the real trials
//! when they are present beside the repository.

mod common;

use fulcrum_sim::jigsaws::{self, ArmSample, Frame, JigsawsError};
use nalgebra::{Matrix3, Vector3};

fn generated(n: usize) -> Vec<Frame> {
    (0..n)
        .map(|k| {
            let t = k as f64 / jigsaws::RATE_HZ;
            let arm = |s: f64| ArmSample {
                p: Vector3::new(0.1 + 0.02 * (t + s).sin(), -0.05 + 0.01 * t, 0.3),
                r: fulcrum_kinematics::se3::rot_z(0.3 * t + s),
                v: Vector3::new(0.02 * (t + s).cos(), 0.01, 0.0),
                w: Vector3::new(0.0, 0.0, 0.3),
                gripper: 0.2 * (2.0 * t).sin(),
            };
            Frame { master: [arm(0.0), arm(1.0)], instrument: [arm(2.0), arm(3.0)] }
        })
        .collect()
}

#[test]
fn a_generated_recording_round_trips() {
    let frames = generated(60);
    let text = jigsaws::format(&frames);
    let back = jigsaws::parse(&text, "generated.txt").unwrap();
    assert_eq!(back.len(), 60);
    for (a, b) in frames.iter().zip(&back) {
        assert!((a.master[1].p - b.master[1].p).norm() < 1e-8);
        assert!((a.instrument[0].r - b.instrument[0].r).amax() < 1e-8);
        assert!((a.master[0].gripper - b.master[0].gripper).abs() < 1e-8);
    }
}

#[test]
fn a_bad_number_is_reported_with_line_and_column() {
    let mut text = jigsaws::format(&generated(3));
    let lines: Vec<&str> = text.lines().collect();
    let mut fields: Vec<String> = lines[1].split_whitespace().map(str::to_string).collect();
    fields[4] = "0.1x".into();
    let bad = fields.join(" ");
    let column = bad.find("0.1x").unwrap() + 1;
    text = format!("{}\n{}\n{}\n", lines[0], bad, lines[2]);
    let e = jigsaws::parse(&text, "bad.txt").unwrap_err();
    assert_eq!(e, JigsawsError::BadNumber { origin: "bad.txt".into(), line: 2, column, field: 5, text: "0.1x".into() });
    assert!(e.to_string().starts_with(&format!("bad.txt:2:{column}:")));
    // NaN is refused too.
    let e = jigsaws::parse(&text.replace("0.1x", "NaN"), "bad.txt").unwrap_err();
    assert!(matches!(e, JigsawsError::BadNumber { line: 2, field: 5, .. }));
}

#[test]
fn a_short_or_long_line_is_reported() {
    let text = jigsaws::format(&generated(2));
    let short: Vec<&str> = text.lines().collect();
    let cut = short[1].rsplit_once(' ').unwrap().0;
    let e = jigsaws::parse(&format!("{}\n{cut}\n", short[0]), "short.txt").unwrap_err();
    assert!(matches!(e, JigsawsError::FieldCount { line: 2, found: 75, .. }), "{e}");
    let e = jigsaws::parse(&format!("{} 1.0\n", short[0]), "long.txt").unwrap_err();
    assert!(matches!(e, JigsawsError::FieldCount { line: 1, found: 77, .. }), "{e}");
    assert!(matches!(jigsaws::parse("\n\n", "empty.txt"), Err(JigsawsError::Empty { .. })));
}

#[test]
fn orthonormalize_gives_the_nearest_rotation() {
    let r = fulcrum_kinematics::se3::rot_x(0.4) * fulcrum_kinematics::se3::rot_z(-1.1);
    let noisy = r + Matrix3::from_fn(|i, j| 1e-3 * ((i * 3 + j) as f64).sin());
    let q = jigsaws::orthonormalize(&noisy);
    assert!((q.transpose() * q - Matrix3::identity()).amax() < 1e-12);
    assert!((q.determinant() - 1.0).abs() < 1e-12);
    assert!((q - r).amax() < 3e-3);
}

#[test]
#[ignore = "needs the recorded JIGSAWS trials (FULCRUM_JIGSAWS_DIR or ../shared/data/jigsaws)"]
fn the_recorded_trials_parse() {
    for (file, rows) in [("Suturing_D005.txt", 1779), ("Knot_Tying_D004.txt", 1049)] {
        let text = std::fs::read_to_string(common::recorded(file)).unwrap();
        let frames = jigsaws::parse(&text, file).unwrap();
        assert_eq!(frames.len(), rows);
        // Master positions span roughly 0.1-0.3 m (the data's README).
        assert!(frames.iter().all(|f| f.master.iter().all(|a| a.p.norm() < 1.0)));
    }
}

#[test]
fn a_fitted_replay_follows_the_recorded_hand_on_this_master() {
    let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
    let frames = generated(90);
    let map = jigsaws::ReplayMapping::fit(&frames, jigsaws::Hand::Right, &robot.master, 0.03);
    // The first frame lands on the master's home orientation; the mean on its home position.
    let home = robot.master.fk(&[0.0; 6]);
    assert!((map.handle_pose(&frames[0]).r - home.r).amax() < 1e-9);
    let q = jigsaws::replay(&frames, &map, &robot.master);
    for (f, (joints, err)) in frames.iter().zip(&q) {
        assert!(*err < 1e-6, "residual {err}");
        let g = robot.master.fk(joints);
        assert!((g.p - map.handle_pose(f).p).norm() < 1e-6);
        robot.master.check_limits(joints).unwrap();
    }
    // The recorded motion, scaled: displacements keep their ratio.
    let d_rec = frames[30].master[1].p - frames[0].master[1].p;
    let d_map = map.handle_pose(&frames[30]).p - map.handle_pose(&frames[0]).p;
    assert!((d_map - d_rec * map.scale).norm() < 1e-12);
}

#[test]
#[ignore = "needs the recorded JIGSAWS trials (FULCRUM_JIGSAWS_DIR or ../shared/data/jigsaws)"]
fn the_recorded_suturing_trial_replays_on_this_master() {
    let text = std::fs::read_to_string(common::recorded("Suturing_D005.txt")).unwrap();
    let frames = jigsaws::parse(&text, "Suturing_D005.txt").unwrap();
    let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
    let map = jigsaws::ReplayMapping::fit(&frames, jigsaws::Hand::Right, &robot.master, 0.05);
    let q = jigsaws::replay(&frames, &map, &robot.master);
    let followed = q.iter().filter(|(_, e)| *e < 1e-6).count();
    eprintln!("suturing, right hand: {followed} of {} frames followed exactly", q.len());
    assert!(q.iter().all(|(j, _)| j.iter().all(|v| v.is_finite())));
    assert!(followed > 0);
}
