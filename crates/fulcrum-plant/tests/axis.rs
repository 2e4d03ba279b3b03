//! The electromechanical axes against their closed-form behaviour.

use fulcrum_kinematics::RobotDescription;
use fulcrum_plant::description::AxisDescription;
use fulcrum_plant::{AxisModel, PlantDescription, SlaveAxes};
use nalgebra::{Matrix2, Vector2};

fn plant() -> PlantDescription {
    PlantDescription::from_table(RobotDescription::berkeley_ucsf_1999().plant.as_ref()).unwrap()
}

/// The tool-roll axis without Coulomb friction and with its stops out of the way: a linear
/// second-order system in (current, speed).
fn linear_roll() -> (AxisModel, AxisDescription) {
    let mut d = plant().tool_roll;
    d.motor.coulomb_friction = 0.0;
    d.load.coulomb_friction = 0.0;
    (AxisModel::new("tool_roll", "test", d, [-1e6, 1e6], 1e-4).unwrap(), d)
}

#[test]
fn dc_motor_step_response_matches_the_matrix_exponential() {
    let (axis, d) = linear_roll();
    let m = d.motor;
    let j = m.rotor_inertia + d.load.inertia;
    let b = m.viscous_friction + d.load.viscous_friction;
    let a =
        Matrix2::new(-m.resistance / m.inductance, -m.back_emf_constant / m.inductance, m.torque_constant / j, -b / j);
    let bu = Vector2::new(1.0 / m.inductance, 0.0);
    let u = 6.0;
    let a_inv = a.try_inverse().unwrap();
    let mut s = axis.rest(0.0);
    let steady = (a_inv * (-bu * u))[1];
    let mut worst = 0.0f64;
    for k in 1..=1000 {
        axis.step(&mut s, u, 0.0);
        let t = k as f64 * 1e-4;
        let exact = a_inv * ((a * t).exp() - Matrix2::identity()) * bu * u;
        worst = worst.max((s.motor_speed - exact[1]).abs() / steady);
        if k % 100 == 0 {
            assert!(
                (s.current - exact[0]).abs() < 0.02 * m.current_limit,
                "current at {t}: {} vs {}",
                s.current,
                exact[0]
            );
        }
    }
    assert!(worst < 0.01, "speed error {worst:.4} of steady state");
    // And it settles at the closed-form no-load speed Kt u / (R b + Kt Ke).
    for _ in 0..20_000 {
        axis.step(&mut s, u, 0.0);
    }
    let no_load = m.torque_constant * u / (m.resistance * b + m.torque_constant * m.back_emf_constant);
    assert!((s.motor_speed - no_load).abs() < 1e-3 * no_load, "{} vs {no_load}", s.motor_speed);
}

#[test]
fn backlash_is_a_dead_zone_of_its_width() {
    let p = plant();
    let axis = AxisModel::new("linear_joint", "test", p.linear_joint, [0.0, 1.0], p.dt).unwrap();
    let b = p.linear_joint.transmission.backlash;
    let k = p.linear_joint.transmission.stiffness;
    // The coupling carries nothing inside the gap and k (|delta| - b/2) past it.
    assert_eq!(axis.coupling_force(0.49 * b, 0.0), 0.0);
    assert_eq!(axis.coupling_force(-0.49 * b, 0.0), 0.0);
    assert!((axis.coupling_force(0.5 * b + 1e-6, 0.0) - k * 1e-6).abs() < 1e-6);
    assert!((axis.coupling_force(-0.5 * b - 2e-6, 0.0) + 2.0 * k * 1e-6).abs() < 1e-6);
    // Driven back and forth, the load lags the motor by the gap on each reversal.
    let mut s = axis.rest(0.5);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    let n = p.linear_joint.transmission.ratio;
    for step in 0..20_000 {
        let t = step as f64 * p.dt;
        axis.step(&mut s, 4.0 * (std::f64::consts::TAU * 2.0 * t).sin(), 0.0);
        if t > 0.5 {
            let delta = n * s.motor_angle - s.position;
            lo = lo.min(delta);
            hi = hi.max(delta);
        }
    }
    let width = hi - lo;
    // The gap plus the coupling's deflection under the load's friction and inertia.
    assert!(width > b && width < 1.15 * b, "hysteresis {width:e} vs backlash {b:e}");
}

#[test]
fn end_stop_holds_the_joint_and_the_screw_gives_its_stall_force() {
    let p = plant();
    let d = p.linear_joint;
    let axis = AxisModel::new("linear_joint", "test", d, [0.35, 0.565], p.dt).unwrap();
    let mut s = axis.rest(0.55);
    for _ in 0..10_000 {
        axis.step(&mut s, 24.0, 0.0);
    }
    assert!(s.velocity.abs() < 1e-6);
    // Stalled at the current limit, the nut pushes Kt i_max eta / ratio into the stop.
    assert!((s.current - d.motor.current_limit).abs() < 1e-12);
    let stall = d.motor.torque_constant * d.motor.current_limit * d.transmission.efficiency / d.transmission.ratio;
    let stop = -axis.end_stop_force(s.position, 0.0);
    // At rest, static friction can hold anything within the load's Coulomb force plus the motor's
    // Coulomb torque seen through the screw.
    let band = d.load.coulomb_friction + d.motor.coulomb_friction * d.transmission.efficiency / d.transmission.ratio;
    assert!((stop - stall).abs() <= band + 1e-6, "stop force {stop} vs stall {stall} +- {band}");
    assert!(s.position - 0.565 < 1e-3 && s.position > 0.565);
}

#[test]
fn wrist_yaw_gives_the_table_ii_torque_at_stall() {
    // Table II: wrist flexion (yaw) torque 30 N-cm.
    let robot = RobotDescription::berkeley_ucsf_1999();
    let (axes, _) = SlaveAxes::new(&robot).unwrap();
    let yaw = &axes.wrist_yaw;
    let mut s = yaw.rest(1.0);
    for _ in 0..20_000 {
        yaw.step(&mut s, 24.0, 0.0);
    }
    let torque = -yaw.end_stop_force(s.position, 0.0);
    assert!((torque - 0.30).abs() < 0.01, "yaw stall torque {torque} N m");
}

#[test]
fn coulomb_friction_holds_a_load_below_it_and_yields_above_it() {
    let (_, mut d) = linear_roll();
    d.load.coulomb_friction = 0.01;
    let axis = AxisModel::new("tool_roll", "test", d, [-1e6, 1e6], 1e-4).unwrap();
    let mut s = axis.rest(0.0);
    for _ in 0..1000 {
        axis.step(&mut s, 0.0, 0.009);
    }
    assert_eq!(s.velocity, 0.0);
    assert_eq!(s.position, 0.0);
    for _ in 0..1000 {
        axis.step(&mut s, 0.0, 0.011);
    }
    assert!(s.velocity > 0.0);
}

#[test]
fn a_step_too_coarse_for_the_parameters_is_refused_naming_the_key() {
    let mut d = plant().linear_joint;
    d.transmission.stiffness = 1e9;
    let e = AxisModel::new("linear_joint", "test", d, [0.35, 0.565], 1e-4).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("plant.linear_joint.transmission.stiffness") && msg.contains("dt"), "{msg}");
    // The suggested step is accepted.
    assert!(AxisModel::new("linear_joint", "test", d, [0.35, 0.565], e.suggested).is_ok());
    let mut d = plant().wrist_yaw;
    d.load.end_stop_damping = 10.0;
    let e = AxisModel::new("wrist_yaw", "test", d, [-1.0, 1.0], 1e-4).unwrap_err();
    assert!(e.to_string().contains("plant.wrist_yaw.load.end_stop_damping"));
}

#[test]
fn the_same_inputs_give_the_same_run_bit_for_bit() {
    let robot = RobotDescription::berkeley_ucsf_1999();
    let run = || {
        let (axes, _) = SlaveAxes::new(&robot).unwrap();
        let mut s = axes.linear[1].rest(0.45);
        for k in 0..5000 {
            axes.linear[1].step(&mut s, (k as f64 * 0.01).sin() * 10.0, 1.0);
        }
        s
    };
    let (a, b) = (run(), run());
    assert_eq!(a.position.to_bits(), b.position.to_bits());
    assert_eq!(a, b);
}

#[test]
fn a_nan_force_is_not_friction_holding_the_body() {
    use fulcrum_plant::axis::coulomb_step;
    assert!(coulomb_step(0.0, f64::NAN, 1.0, 1.0, 1e-4).is_nan());
    assert!(coulomb_step(f64::NAN, 0.0, 1.0, 1.0, 1e-4).is_nan());
    // Below the friction, a finite force is held.
    assert_eq!(coulomb_step(0.0, 0.5, 1.0, 1.0, 1e-4), 0.0);
}
