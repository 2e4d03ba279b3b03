//! Closed-loop experiments on the assembled workstation: the step response of each joint servo.

use fulcrum_control::Command;
use fulcrum_kinematics::se3::Se3;
use fulcrum_plant::master_device::HandIntent;
use nalgebra::Vector3;
use serde::Serialize;

use crate::workstation::{OperatorInput, Workstation, WorkstationState};

/// A joint's response to a setpoint step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepResponse {
    /// Joint index (`SERVO_JOINTS`).
    pub joint: usize,
    /// Step size (m or rad).
    pub step: f64,
    /// Position before the step (m or rad).
    pub start: f64,
    /// Time from 10 % to 90 % of the step (s); `None` if never reached.
    pub rise_time: Option<f64>,
    /// Largest excursion past the target, as a fraction of the step.
    pub overshoot: f64,
    /// Time after which the joint stays within 5 % of the step of the target (s).
    pub settling_time: Option<f64>,
    /// Error at the end (m or rad).
    pub final_error: f64,
    /// Time (s) and true joint position of every cycle.
    pub samples: Vec<(f64, f64)>,
}

/// The hand resting on the handle at the master's zero configuration.
pub fn resting_hand(ws: &Workstation) -> OperatorInput {
    let pose: Se3 = ws.handle_home;
    OperatorInput {
        hand: HandIntent { pose, velocity: Vector3::zeros(), angular_velocity: Vector3::zeros() },
        grip: 0.0,
        engage: false,
        mark_goal: false,
    }
}

/// The workstation enabled and homed, at rest.
pub fn enabled_and_homed(ws: &Workstation, seed: u64) -> WorkstationState {
    let mut s = ws.initial_state(seed);
    let mut events = Vec::new();
    let input = resting_hand(ws);
    ws.command(&mut s, Command::Enable, &mut events).expect("enable from DISABLED");
    ws.command(&mut s, Command::Home, &mut events).expect("home when ENABLED");
    while !s.slave.machine.is_homed {
        ws.cycle(&mut s, &input, &mut events);
    }
    s
}

/// Steps joint `k`'s setpoint by `step` from the home pose (by `servo_jp`) and records `duration`
/// seconds of its true position. A robot whose limits leave no room for the step from its home
/// pose refuses it, with `servo_jp`'s reason.
pub fn step_response(
    ws: &Workstation,
    k: usize,
    step: f64,
    duration: f64,
) -> Result<StepResponse, crate::workstation::ServoJpRefusal> {
    let mut s = enabled_and_homed(ws, 7);
    let mut events = Vec::new();
    let input = resting_hand(ws);
    for _ in 0..100 {
        ws.cycle(&mut s, &input, &mut events);
    }
    let x0 = Workstation::actual(&s)[k];
    let mut sp = s.slave.setpoint;
    sp[k] = x0 + step;
    ws.servo_jp(&mut s, &sp)?;
    let target = sp[k];
    let n = (duration / ws.dt).round() as usize;
    let mut samples = Vec::with_capacity(n);
    for i in 0..n {
        ws.cycle(&mut s, &input, &mut events);
        samples.push(((i + 1) as f64 * ws.dt, Workstation::actual(&s)[k]));
    }
    let frac = |x: f64| (x - x0) / step;
    let t10 = samples.iter().find(|(_, x)| frac(*x) >= 0.1).map(|p| p.0);
    let t90 = samples.iter().find(|(_, x)| frac(*x) >= 0.9).map(|p| p.0);
    let overshoot = samples.iter().map(|(_, x)| frac(*x) - 1.0).fold(0.0, f64::max);
    let settling_time = samples
        .iter()
        .rposition(|(_, x)| (frac(*x) - 1.0).abs() > 0.05)
        .map_or(Some(0.0), |i| (i + 1 < samples.len()).then(|| samples[i + 1].0));
    let final_error = target - samples.last().map_or(x0, |p| p.1);
    Ok(StepResponse {
        joint: k,
        step,
        start: x0,
        rise_time: t10.zip(t90).map(|(a, b)| b - a),
        overshoot,
        settling_time,
        final_error,
        samples,
    })
}
