//! The master device and the hand.

use fulcrum_kinematics::RobotDescription;
use fulcrum_kinematics::se3::Se3;
use fulcrum_plant::Plant;
use fulcrum_plant::master_device::{HandIntent, MasterState};
use nalgebra::Vector3;

fn plant() -> Plant {
    Plant::new(&RobotDescription::berkeley_ucsf_1999()).unwrap()
}

fn still(pose: Se3) -> HandIntent {
    HandIntent { pose, velocity: Vector3::zeros(), angular_velocity: Vector3::zeros() }
}

fn run(p: &Plant, s: &mut MasterState, motor: &[f64; 6], intent: &HandIntent, seconds: f64) {
    for _ in 0..(seconds / p.master.dt) as usize {
        p.master.step(s, motor, intent);
    }
}

#[test]
fn the_hand_brings_the_handle_to_its_intended_pose() {
    let p = plant();
    let mut s = MasterState::default();
    let start = p.master.handle(&s);
    let target = Se3::new(start.r, start.p + Vector3::new(0.01, -0.008, 0.012));
    run(&p, &mut s, &[0.0; 6], &still(target), 3.0);
    let end = p.master.handle(&s);
    // The handle's weight sags the hand's spring by m g / k; friction leaves a little more.
    let sag = p.master.d.handle_mass * 9.81 / p.master.hand.stiffness;
    let err = (end.p - target.p).norm();
    assert!(err < sag + 2e-3, "error {err} (sag {sag})");
    assert!(err < 0.2 * 0.0176, "the handle moved most of the 17.6 mm");
}

#[test]
fn the_hand_feels_what_the_master_pushes() {
    let p = plant();
    let mut s = MasterState::default();
    let start = p.master.handle(&s);
    // The insertion motor pushes up with 2 N; the hand holds the handle where it is.
    let mut motor = [0.0; 6];
    motor[2] = 2.0;
    run(&p, &mut s, &motor, &still(start), 3.0);
    // At rest: hand force + motor force + weight = 0 along the shaft (z at this pose).
    let weight = p.master.d.handle_mass * 9.81;
    let fz = s.hand_wrench[2];
    assert!((fz - (weight - 2.0)).abs() < 0.1, "hand force {fz}");
    // And the handle was pushed up by about that force over the hand's stiffness.
    let rise = p.master.handle(&s).p.z - start.p.z;
    assert!((rise - (2.0 - weight) / p.master.hand.stiffness).abs() < 1e-3, "rise {rise}");
}

#[test]
fn unactuated_joints_ignore_motor_commands_and_motors_saturate() {
    let p = plant();
    let start = p.master.handle(&MasterState::default());
    let mut a = MasterState::default();
    let mut b = MasterState::default();
    let mut motor = [0.0; 6];
    motor[3] = 1.0; // theta_m3, the joystick's own roll: no motor
    run(&p, &mut a, &motor, &still(start), 0.5);
    run(&p, &mut b, &[0.0; 6], &still(start), 0.5);
    assert_eq!(a.q, b.q);
    // A command beyond the motor limit acts as the limit.
    let mut c = MasterState::default();
    let mut d = MasterState::default();
    let mut big = [0.0; 6];
    big[2] = 100.0;
    let mut lim = [0.0; 6];
    lim[2] = p.master.d.motor_limit[2];
    run(&p, &mut c, &big, &still(start), 0.5);
    run(&p, &mut d, &lim, &still(start), 0.5);
    assert_eq!(c.q, d.q);
}

#[test]
fn the_mass_matrix_kept_for_a_servo_period_moves_the_handle_as_the_exact_one_does() {
    use fulcrum_plant::master_device::MASS_REFRESH_S;
    let p = plant();
    let home = p.master.handle(&MasterState::default());
    // The hand draws a 30 mm circle at 2 Hz (0.38 m/s, the fast end of surgical motion) while
    // the motors push: the configuration moves as fast as it ever does.
    let (r, f) = (0.015, 2.0);
    let intent = |t: f64| {
        let w = std::f64::consts::TAU * f;
        HandIntent {
            pose: Se3::new(home.r, home.p + Vector3::new(r * (w * t).cos() - r, r * (w * t).sin(), 0.0)),
            velocity: Vector3::new(-r * w * (w * t).sin(), r * w * (w * t).cos(), 0.0),
            angular_velocity: Vector3::zeros(),
        }
    };
    let motor = [0.05, -0.05, 1.0, 0.01, 0.0, 0.0];
    let (mut kept, mut exact) = (MasterState::default(), MasterState::default());
    let mut worst: f64 = 0.0;
    let mut refactored: usize = 0;
    for k in 0..(1.0 / p.master.dt) as usize {
        let t = k as f64 * p.master.dt;
        p.master.step(&mut kept, &motor, &intent(t));
        if kept.mass.is_some_and(|m| m.age <= p.master.dt * 1.5) {
            refactored += 1;
        }
        exact.mass = None; // factored at every step
        p.master.step(&mut exact, &motor, &intent(t));
        worst = worst.max((p.master.handle(&kept).p - p.master.handle(&exact).p).norm());
    }
    // Factored once a servo period: ten times fewer factorizations...
    let expected = (1.0 / MASS_REFRESH_S).round() as usize;
    assert!(refactored.abs_diff(expected) <= 1, "{refactored} factorizations, not {expected}");
    // ...and the handle within a ten-thousandth of the circle of the exact path (1.5 um when this
    // was written): scaled onto the slave (0.5), below one count of its linear joints' encoders
    // (1 um), and a hundredth of a hand's physiological tremor (about 0.1-0.4 mm).
    assert!(worst < 1e-4 * 2.0 * r, "the handle {:.3} um from the exact path", worst * 1e6);
    assert!(worst > 0.0, "the two paths are not the same computation");
}

#[test]
fn kinetic_energy_is_half_the_mass_matrix_s_quadratic_form() {
    let p = plant();
    let mut s = MasterState::default();
    assert_eq!(p.master.kinetic_energy(&s), 0.0);
    // The insertion (theta_m2, a prismatic joint along the joystick's shaft) at 0.1 m/s carries
    // its own 0.15 kg and the hand's 0.3 kg, whose point moves along the shaft as fast.
    s.qd[2] = 0.1;
    let expected = 0.5 * (p.master.d.inertia[2] + p.master.hand.mass) * 0.01;
    assert!((p.master.kinetic_energy(&s) - expected).abs() < 1e-9 * expected, "{}", p.master.kinetic_energy(&s));
    // Twice the speed, four times the energy.
    s.qd[2] = 0.2;
    assert!((p.master.kinetic_energy(&s) - 4.0 * expected).abs() < 1e-9 * expected);
}

#[test]
fn steps_a_cycle_at_a_time_gives_each_step_to_the_bit_and_skips_only_a_device_at_rest() {
    let p = plant();
    let home = p.master.handle(&MasterState::default());
    let (mut by_cycle, mut by_step) = (MasterState::default(), MasterState::default());
    // A constant push of the insertion motor: about the handle's weight on the hand after 0.2 s
    // at home (at most 1 N), which the hand then holds still.
    let mut motor = [0.0; 6];
    for _ in 0..2000 {
        p.master.step(&mut by_step, &motor, &still(home));
    }
    let hold = by_step.hand_wrench;
    motor[2] = -hold[2].clamp(-1.0, 1.0);
    by_step = MasterState::default();
    let mut at_rest = [0; 4];
    // Phases of 10-step cycles: the hand moves, holds still, the motor pushes, holds still.
    let phase = |cycle: usize| [300, 1300, 1800].iter().filter(|&&end| cycle >= end).count();
    for cycle in 0..2300 {
        let t = cycle as f64 * 10.0 * p.master.dt;
        let intent = match phase(cycle) {
            0 => HandIntent {
                pose: Se3::new(home.r, home.p + Vector3::new(0.01 * (6.0 * t).sin(), 0.0, 0.005 * t)),
                velocity: Vector3::new(0.06 * (6.0 * t).cos(), 0.0, 0.005),
                angular_velocity: Vector3::zeros(),
            },
            _ => still(Se3::new(home.r, home.p + Vector3::new(0.0, 0.0, 0.0015))),
        };
        let m = if phase(cycle) == 2 { [0.0, 0.0, motor[2] + 0.3, 0.0, 0.0, 0.0] } else { motor };
        let before = by_cycle;
        p.master.steps(&mut by_cycle, &m, &intent, 10);
        for _ in 0..10 {
            p.master.step(&mut by_step, &m, &intent);
        }
        // Debug prints each number exactly (and -0.0 apart from 0.0).
        assert_eq!(format!("{by_cycle:?}"), format!("{by_step:?}"), "cycle {cycle}");
        at_rest[phase(cycle)] += usize::from(before.q == by_cycle.q && before.qd == by_cycle.qd);
    }
    // The still phases come to rest (the skipped path ran), the moving one does not.
    assert!(at_rest[0] == 0 && at_rest[1] > 100 && at_rest[3] > 100, "cycles at rest by phase: {at_rest:?}");
}
