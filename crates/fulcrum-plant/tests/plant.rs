//! The assembled plant: one state value, deterministic for a seed.

use fulcrum_kinematics::{Robot, se3::Se3};
use fulcrum_plant::master_device::{HandIntent, MasterState};
use fulcrum_plant::{Plant, PlantInput, PlantReadings, PlantState};
use nalgebra::Vector3;

fn run(seed: u64) -> (PlantState, Vec<PlantReadings>, MasterState) {
    let robot = Robot::berkeley_ucsf_1999();
    let plant = Plant::new(&robot.description).unwrap();
    let home = robot.slave.ik(&robot.slave.home_pose(), None).unwrap().joints;
    let mut s = plant.rest(&home, seed);
    let mut master = MasterState::default();
    let hand = HandIntent {
        pose: Se3::from_translation(Vector3::new(0.01, -0.04, 0.15)),
        velocity: Vector3::zeros(),
        angular_velocity: Vector3::zeros(),
    };
    let mut readings = vec![];
    for k in 0..5000 {
        let t = k as f64 * 1e-4;
        let u = PlantInput {
            voltages: [2.0 * t.sin(), -1.0, 0.5, 1.0, -2.0 * (3.0 * t).cos()],
            roll_pressure: 1e5 * (5.0 * t).sin(),
            gripper_pressure: 2e5,
            external: [0.5, 0.0, -0.5, 0.0, 0.0, 0.0, 0.0],
        };
        plant.step(&mut s, &u);
        plant.master.step(&mut master, &[0.01, 0.0, 0.5, 0.0, 0.0, 0.0], &hand);
        if k % 10 == 0 {
            readings.push(plant.read(&mut s, 1e-3));
        }
    }
    (s, readings, master)
}

#[test]
fn the_same_seed_gives_the_same_run_bit_for_bit() {
    let (a, ra, ma) = run(42);
    let (b, rb, mb) = run(42);
    assert_eq!(a, b);
    assert_eq!(ma, mb);
    assert_eq!(ra, rb);
    assert_eq!(a.roll.position.to_bits(), b.roll.position.to_bits());
    // Another seed changes only what is noisy: the analog readings, not the mechanics.
    let (c, rc, _) = run(43);
    assert_eq!(a.linear, c.linear);
    assert_ne!(
        ra.iter().map(|r| r.roll_volts).collect::<Vec<_>>(),
        rc.iter().map(|r| r.roll_volts).collect::<Vec<_>>()
    );
    // Everything moved.
    assert!(a.linear.iter().all(|x| x.velocity != 0.0 || x.position != 0.0));
    assert!(a.gripper.position > 0.0);
    assert!(ma.q.iter().any(|q| *q != 0.0));
}
