//! Criterion benches of the plant's 10 kHz step and its parts (`cargo bench -p fulcrum-plant`).
//! `fulcrum bench` reports the whole step (`plant_step_ns`) from the command line.
#![allow(missing_docs)] // criterion_group! and criterion_main! generate undocumented items

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use fulcrum_kinematics::RobotDescription;
use fulcrum_plant::master_device::{HandIntent, MasterState};
use fulcrum_plant::{Plant, PlantInput};

fn step(c: &mut Criterion) {
    let robot = RobotDescription::berkeley_ucsf_1999();
    let plant = Plant::new(&robot).expect("the built-in robot builds");
    let joints = fulcrum_kinematics::SlaveJoints { l0: 0.3, l1: 0.3, l2: 0.3, theta0: 0.0, theta1: 0.0, theta2: 0.0 };
    let inputs: Vec<PlantInput> = (0..1000)
        .map(|k| {
            let t = k as f64 * 1e-4;
            PlantInput {
                voltages: [t.sin(), t.cos(), -t.sin(), 0.5, -0.5],
                roll_pressure: 1e5 * (3.0 * t).sin(),
                gripper_pressure: 1e5,
                external: [0.0; 7],
            }
        })
        .collect();
    let hand = HandIntent {
        pose: plant.master.kin.fk(&[0.0; 6]),
        velocity: nalgebra::Vector3::zeros(),
        angular_velocity: nalgebra::Vector3::zeros(),
    };
    let mut ps = plant.rest(&joints, 1);
    let mut i = 0;
    c.bench_function("slave_plant_step", |b| {
        b.iter(|| {
            i = (i + 1) % inputs.len();
            plant.step(&mut ps, black_box(&inputs[i]));
        })
    });
    let mut axis = ps.linear[0];
    c.bench_function("axis_step", |b| {
        b.iter(|| {
            i = (i + 1) % inputs.len();
            plant.axes.linear[0].step(&mut axis, black_box(inputs[i].voltages[0]), 0.0);
        })
    });
    let mut roll = ps.roll.clone();
    c.bench_function("roll_line_step", |b| {
        b.iter(|| {
            i = (i + 1) % inputs.len();
            plant.roll.step(&mut roll, black_box(inputs[i].roll_pressure), 0.0);
        })
    });
    let mut ms = MasterState::default();
    c.bench_function("master_device_step", |b| b.iter(|| plant.master.step(&mut ms, &[0.0; 6], black_box(&hand))));
}

criterion_group!(benches, step);
criterion_main!(benches);
