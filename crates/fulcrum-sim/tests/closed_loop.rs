//! The workstation in closed loop: each joint's step response, anti-windup and dead-band in the
//! loop, the clutch, the operating states, clamping of unreachable commands, determinism of the
//! run and of its log, and the paper's pattern on the default scenario.

mod common;

use std::io::Cursor;

use fulcrum_control::{Command, OperatingState};
use fulcrum_kinematics::Robot;
use fulcrum_kinematics::se3::{Se3, rot_z};
use fulcrum_plant::master_device::HandIntent;
use fulcrum_sim::experiments::{enabled_and_homed, resting_hand, step_response};
use fulcrum_sim::record::{McapRecorder, NoRecord, read_tracking};
use fulcrum_sim::workstation::{Event, OperatorInput, ServoJpRefusal};
use fulcrum_sim::{RunOptions, Scenario, Workstation};
use nalgebra::Vector3;

fn ws() -> Workstation {
    Workstation::new(Robot::berkeley_ucsf_1999()).expect("the built-in robot assembles")
}

fn hand_at(pose: Se3, engage: bool) -> OperatorInput {
    OperatorInput {
        hand: HandIntent { pose, velocity: Vector3::zeros(), angular_velocity: Vector3::zeros() },
        grip: 0.0,
        engage,
        mark_goal: false,
    }
}

#[test]
fn every_joint_follows_a_setpoint_step() {
    let ws = ws();
    // (joint, step, longest 10-90 % rise (s), largest overshoot, settles within (s), final error).
    let cases = [
        (0, 2e-3, 0.03, 0.10, 0.1, 1e-4),
        (1, -2e-3, 0.03, 0.10, 0.1, 1e-4),
        (2, 2e-3, 0.03, 0.10, 0.1, 1e-4),
        (3, 0.1, 0.02, 0.15, 0.1, 2e-3),
        (4, 0.2, 0.1, 0.10, 1.0, 1e-2),
        (5, 0.1, 0.03, 0.40, 0.2, 5e-3),
        (6, 2e-3, 0.15, 0.10, 1.0, 1e-4),
    ];
    for (k, step, rise, overshoot, settle, err) in cases {
        let r = step_response(&ws, k, step, 1.2).expect("a step within the limits");
        let name = fulcrum_control::SERVO_JOINTS[k];
        let rt = r.rise_time.unwrap_or_else(|| panic!("{name} never reached 90 % of its step"));
        assert!(rt <= rise, "{name}: rise {rt} s > {rise} s");
        assert!(r.overshoot <= overshoot, "{name}: overshoot {} > {overshoot}", r.overshoot);
        let st = r.settling_time.unwrap_or_else(|| panic!("{name} never settled"));
        assert!(st <= settle, "{name}: settles in {st} s > {settle} s");
        assert!(r.final_error.abs() <= err, "{name}: final error {} > {err}", r.final_error);
    }
}

#[test]
fn the_integral_is_held_while_the_actuator_saturates() {
    // A 40 mm move saturates the lead-screw axis's amplifier for a long time. With the integral
    // clamped (anti-windup) it arrives with little overshoot; with the clamp lifted, the wound-up
    // integral carries it far past.
    let ws = ws();
    let clamped = step_response(&ws, 0, 0.04, 1.5).expect("a step within the limits");
    let mut unclamped_ws = ws.clone();
    for k in 0..3 {
        unclamped_ws.servos.gains[k].integral_limit = 1e9;
    }
    let wound = step_response(&unclamped_ws, 0, 0.04, 1.5).expect("a step within the limits");
    assert!(clamped.overshoot < 0.05, "with anti-windup: overshoot {}", clamped.overshoot);
    assert!(wound.overshoot > 2.0 * clamped.overshoot + 0.02, "without: {} vs {}", wound.overshoot, clamped.overshoot);
}

#[test]
fn a_linear_servo_ignores_errors_inside_its_dead_band() {
    // A setpoint change smaller than the dead-band moves nothing: the servo does not act on an
    // error inside the band (backlash). Without the band the motor follows the same change (its
    // encoder moves; the joint itself may not, the motion being taken up by the backlash).
    let nudge = |ws: &Workstation| {
        let mut s = enabled_and_homed(ws, 3);
        let mut events = Vec::new();
        let input = resting_hand(ws);
        let x0 = s.slave.measured[0];
        let mut sp = s.slave.setpoint;
        sp[0] = s.slave.measured[0] + 0.5 * ws.servos.gains[0].dead_band.max(1e-5);
        ws.servo_jp(&mut s, &sp).unwrap();
        let mut peak_command = 0.0f64;
        for _ in 0..500 {
            ws.cycle(&mut s, &input, &mut events);
            peak_command = peak_command.max(s.slave.command[0].abs());
        }
        (s.slave.measured[0] - x0, peak_command)
    };
    let with = ws();
    assert!(with.servos.gains[0].dead_band > 0.0);
    let mut without = with.clone();
    for k in 0..3 {
        without.servos.gains[k].dead_band = 0.0;
    }
    let (moved, u) = nudge(&with);
    assert_eq!(u, 0.0, "inside the band the command stays zero");
    assert!(moved.abs() < 1e-9, "inside the band the motor stays: moved {moved} m");
    let (moved, u) = nudge(&without);
    assert!(u > 0.0 && moved > 2e-6, "without the band it follows: moved {moved} m, command {u} V");
}

#[test]
fn teleoperation_is_refused_until_enabled_and_homed() {
    let ws = ws();
    let mut s = ws.initial_state(1);
    let mut events = Vec::new();
    let r = ws.command(&mut s, Command::Engage, &mut events).unwrap_err();
    assert_eq!(r.state, OperatingState::Disabled);
    assert!(r.to_string().contains("disabled: enable and home first"), "{r}");
    assert!(
        matches!(&events[0].event, Event::CommandRefused { reason } if reason.contains("DISABLED") || reason.contains("Disabled"))
    );
    assert!(!s.slave.machine.teleop_engaged);
    let sp = s.slave.setpoint;
    assert_eq!(ws.servo_jp(&mut s, &sp), Err(ServoJpRefusal::State(OperatingState::Disabled)));
    // Without power nothing moves and the commands are zero.
    let input = hand_at(ws.handle_home, true);
    for _ in 0..50 {
        ws.cycle(&mut s, &input, &mut events);
    }
    assert_eq!(s.slave.command, [0.0; 7]);
    ws.command(&mut s, Command::Enable, &mut events).unwrap();
    let r = ws.command(&mut s, Command::Engage, &mut events).unwrap_err();
    assert!(r.to_string().contains("not homed"), "{r}");
    ws.command(&mut s, Command::Home, &mut events).unwrap();
    let r = ws.command(&mut s, Command::Engage, &mut events).unwrap_err();
    assert!(r.to_string().contains("busy"), "{r}");
    // A setpoint beyond a limit is refused with the joint and the value.
    let mut s = enabled_and_homed(&ws, 1);
    let mut sp = s.slave.setpoint;
    sp[4] = 1.0;
    let e = ws.servo_jp(&mut s, &sp).unwrap_err();
    assert!(e.to_string().contains("theta1 = 1"), "{e}");
    // A fault latches and cuts power until disabled.
    s.slave.machine.fault();
    assert!(!s.slave.machine.powered());
    assert!(ws.command(&mut s, Command::Enable, &mut events).is_err());
    ws.command(&mut s, Command::Disable, &mut events).unwrap();
    ws.command(&mut s, Command::Enable, &mut events).unwrap();
}

#[test]
fn a_solved_servo_jp_sets_the_pose_it_was_solved_for_and_refuses_as_servo_jp_does() {
    let ws = ws();
    let slave = &ws.robot.slave;
    let mut s = ws.initial_state(1);
    let home = slave.ik(&s.slave.setpoint_cp, None).unwrap();
    let sp = s.slave.setpoint;
    // Refused in the same state as servo_jp, with the same refusal.
    assert_eq!(
        ws.servo_jp_solved(&mut s, &home, sp[6], &ws.home_pose),
        Err(ServoJpRefusal::State(OperatingState::Disabled))
    );
    let s = enabled_and_homed(&ws, 1);
    let sp = s.slave.setpoint;
    // A pose 5 mm and 0.2 rad of roll away: the joints its inverse kinematics give, and the pose.
    let mut target = s.slave.setpoint_cp;
    target.p += Vector3::new(0.005, -0.003, 0.002);
    target.r *= rot_z(0.2);
    let ik = slave.ik(&target, None).unwrap();
    let (mut a, mut b) = (s.clone(), s.clone());
    ws.servo_jp_solved(&mut a, &ik, sp[6], &target).unwrap();
    let mut next = sp;
    next[..6].copy_from_slice(&ik.joints.to_array());
    ws.servo_jp(&mut b, &next).unwrap();
    assert_eq!(a.slave.setpoint, b.slave.setpoint);
    assert_eq!(a.slave.setpoint_cp, target);
    // servo_jp's forward kinematics gives back the same pose to the Newton solve's tolerance.
    let off = (a.slave.setpoint_cp.p - b.slave.setpoint_cp.p).norm();
    let turned = fulcrum_kinematics::se3::log3(&(a.slave.setpoint_cp.r.transpose() * b.slave.setpoint_cp.r)).norm();
    assert!(off < 1e-9 && turned < 1e-9, "{off} m, {turned} rad");
    // Engaged, both refuse.
    a.slave.machine.teleop_engaged = true;
    assert_eq!(ws.servo_jp_solved(&mut a, &ik, sp[6], &target), Err(ServoJpRefusal::Teleoperated));
    assert_eq!(ws.servo_jp(&mut a, &next), Err(ServoJpRefusal::Teleoperated));
    // A solution whose gross stage is past a passive joint's stop (or NaN) is refused, as the
    // forward kinematics' check would refuse it.
    let mut bent = ik;
    bent.theta_f[3] = f64::NAN;
    assert!(matches!(ws.servo_jp_solved(&mut b.clone(), &bent, sp[6], &target), Err(ServoJpRefusal::Pose(_))));
    // A gripper outside its range is refused, naming it.
    let e = ws.servo_jp_solved(&mut b, &ik, 1.0, &target).unwrap_err();
    assert!(e.to_string().contains("gripper = 1"), "{e}");
}

#[test]
fn engaging_needs_the_handle_aligned_with_the_tool() {
    let ws = ws();
    let mut s = enabled_and_homed(&ws, 1);
    let mut events = Vec::new();
    // Turn the handle 30 deg about its stylus before pressing the clutch: refused, with the angle.
    let turned = Se3::new(ws.handle_home.r * fulcrum_kinematics::se3::rot_y(0.52), ws.handle_home.p);
    for _ in 0..600 {
        ws.cycle(&mut s, &hand_at(turned, false), &mut events);
    }
    ws.cycle(&mut s, &hand_at(turned, true), &mut events);
    assert!(!s.slave.machine.teleop_engaged);
    let refused = events.iter().find_map(|e| match &e.event {
        Event::EngageRefused { reason } => Some(reason.clone()),
        _ => None,
    });
    assert!(refused.as_deref().is_some_and(|r| r.contains("align the handle first")), "{refused:?}");
}

#[test]
fn the_clutch_indexes_without_a_jump() {
    let ws = ws();
    let mut s = enabled_and_homed(&ws, 1);
    let mut events = Vec::new();
    let home = ws.handle_home;
    let at = |dx: f64| Se3::new(home.r, home.p + Vector3::new(dx, 0.0, 0.0));
    let run =
        |s: &mut fulcrum_sim::WorkstationState, events: &mut Vec<_>, from: f64, to: f64, engage: bool, n: usize| {
            for i in 0..n {
                let x = from + (to - from) * (i as f64 / n as f64);
                ws.cycle(s, &hand_at(at(x), engage), events);
            }
        };
    run(&mut s, &mut events, 0.0, 0.0, true, 300);
    assert!(s.slave.machine.teleop_engaged);
    run(&mut s, &mut events, 0.0, 0.02, true, 1000);
    run(&mut s, &mut events, 0.02, 0.02, true, 300);
    let before = s.slave.setpoint_cp;
    // Release, bring the handle back, and engage again.
    run(&mut s, &mut events, 0.02, 0.0, false, 1000);
    assert!(!s.slave.machine.teleop_engaged);
    assert!((s.slave.setpoint_cp.p - before.p).norm() < 1e-12, "the slave holds while disengaged");
    let held = s.slave.setpoint;
    ws.cycle(&mut s, &hand_at(at(0.0), true), &mut events);
    assert!(s.slave.machine.teleop_engaged);
    let jump = (0..6).map(|k| (s.slave.setpoint[k] - held[k]).abs()).fold(0.0, f64::max);
    assert!(jump < 2e-4, "re-engaging moved a setpoint by {jump}");
    // Moving on from the new anchor adds to where the slave is: 10 mm of master is 5 mm of slave.
    run(&mut s, &mut events, 0.0, 0.01, true, 800);
    run(&mut s, &mut events, 0.01, 0.01, true, 300);
    let moved = (s.slave.setpoint_cp.p - before.p).norm();
    let expected = 0.01 * ws.teleop.position_scale;
    assert!((moved - expected).abs() < 0.1 * expected, "moved {moved} m, expected about {expected} m");
    assert!(events.iter().any(|e| e.event == Event::Disengaged));
}

#[test]
fn an_unreachable_command_is_clamped_and_reported() {
    let ws = ws();
    let mut s = enabled_and_homed(&ws, 1);
    let mut events = Vec::new();
    let home = ws.handle_home;
    for _ in 0..300 {
        ws.cycle(&mut s, &hand_at(home, true), &mut events);
    }
    // Yaw the handle 80 deg: the wrist's yaw would pass its 60 deg limit.
    for i in 0..2000 {
        let u = (i as f64 / 1500.0).min(1.0);
        let pose = Se3::new(home.r * rot_z(-1.4 * u), home.p);
        ws.cycle(&mut s, &hand_at(pose, true), &mut events);
        assert!(s.slave.setpoint.iter().all(|x| x.is_finite()), "a setpoint went non-finite");
        for k in 0..6 {
            let [lo, hi] = ws.robot.slave.limits[k];
            assert!(
                s.slave.setpoint[k] >= lo - 1e-9 && s.slave.setpoint[k] <= hi + 1e-9,
                "setpoint {k} beyond its limits"
            );
        }
    }
    assert!(s.slave.clamped, "the setpoint should be clamped at the end");
    assert!(s.slave.teleop.clamped > 100);
    let reason = events.iter().find_map(|e| match &e.event {
        Event::ClampStarted { reason } => Some(reason.clone()),
        _ => None,
    });
    assert!(reason.as_deref().is_some_and(|r| r.contains("outside its limits")), "{reason:?}");
}

fn short_run(seed: u64, log: bool) -> (fulcrum_sim::Summary, Vec<u8>, fulcrum_sim::metrics::Trace) {
    let ws = ws();
    let sc = Scenario::built_in("suturing").unwrap();
    let opts = RunOptions { duration: Some(3.0), seed };
    if log {
        let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &Default::default()).unwrap();
        let out = fulcrum_sim::run(&ws, &sc, &opts, &mut rec, |_, _| {}).unwrap();
        (out.summary, rec.finish().unwrap().into_inner(), out.trace)
    } else {
        let out = fulcrum_sim::run(&ws, &sc, &opts, &mut NoRecord, |_, _| {}).unwrap();
        (out.summary, Vec::new(), out.trace)
    }
}

#[test]
fn the_same_inputs_give_the_same_run_and_the_same_log_bytes() {
    let (mut a, log_a, trace_a) = short_run(5, true);
    let (mut b, log_b, _) = short_run(5, true);
    let (mut c, _, _) = short_run(6, false);
    // The real-time factor is wall-clock time: the one field that may differ.
    a.realtime_factor = 0.0;
    b.realtime_factor = 0.0;
    c.realtime_factor = 0.0;
    assert_eq!(a, b);
    assert!(!log_a.is_empty());
    assert!(log_a == log_b, "two runs wrote different logs");
    // Another noise seed changes the roll (its analog sensor), so the runs differ.
    assert_ne!(a.joints["theta1"], c.joints["theta1"]);
    // The log holds the trace.
    let back = read_tracking(&log_a).unwrap();
    assert_eq!(back.len(), trace_a.len());
    for i in (0..back.len()).step_by(97) {
        assert_eq!(back.engaged[i], trace_a.engaged[i]);
        for k in 0..7 {
            assert!(
                (back.setpoint[i][k] - trace_a.setpoint[i][k]).abs() <= 1e-12 * (1.0 + trace_a.setpoint[i][k].abs())
            );
            assert!((back.actual[i][k] - trace_a.actual[i][k]).abs() <= 1e-12 * (1.0 + trace_a.actual[i][k].abs()));
            let m = trace_a.measured[i][k];
            assert!(
                (back.measured[i][k] - m).abs() <= 1e-12 * (1.0 + m.abs())
                    || (m.is_nan() && back.measured[i][k].is_nan())
            );
        }
    }
}

/// Three seconds of the built-in suturing on the 1999 robot with the linear joints' nut backlash
/// set to `backlash` (m).
fn with_nut_backlash(backlash: f64) -> fulcrum_sim::Summary {
    let mut d = fulcrum_kinematics::description::RobotDescription::berkeley_ucsf_1999();
    let plant = d.plant.as_mut().expect("the built-in robot has a plant");
    let t = plant["linear_joint"]["transmission"].as_table_mut().expect("a transmission table");
    t.insert("backlash".into(), toml::Value::Float(backlash));
    let ws = Workstation::new(Robot::new(d)).expect("the robot assembles");
    let sc = Scenario::built_in("suturing").unwrap();
    let opts = RunOptions { duration: Some(3.0), seed: 1 };
    fulcrum_sim::run(&ws, &sc, &opts, &mut NoRecord, |_, _| {}).unwrap().summary
}

#[test]
fn the_sensors_do_not_see_the_backlash_between_motor_and_joint() {
    // The linear joints' encoders are on the motors, the nut's backlash between the screw and the
    // joint: the servo closes its loop on the motor, so the sensors see the motor track the
    // setpoint while the joint trails it across the play. Tracking as the sensors measure it (the
    // paper's way) and against the true joint must then differ by about what the play allows.
    let (tight, loose) = (with_nut_backlash(0.0), with_nut_backlash(1e-3));
    for name in ["l0", "l1", "l2"] {
        let (t, l) = (tight.joints[name], loose.joints[name]);
        // Without play the two measures agree to a few encoder counts (1 um each).
        assert!((t.true_rms_error - t.rms_error).abs() < 0.005, "{name} without backlash: {t:?}");
        // With 1 mm of play the joint trails the motor by up to half of it on every reversal.
        assert!(l.true_rms_error > l.rms_error + 0.1, "{name} with 1 mm of backlash: {l:?}");
        assert!(l.true_rms_error < l.rms_error + 0.5 + 0.01, "{name} with 1 mm of backlash: {l:?}");
        // What the motor encoder sees hardly changes: the servo tracks the motor as before.
        assert!((l.rms_error - t.rms_error).abs() < 0.05, "{name}: sensors {} vs {} mm", l.rms_error, t.rms_error);
    }
}

#[test]
fn the_default_run_shows_the_papers_pattern() {
    let ws = ws();
    let sc = Scenario::built_in(fulcrum_sim::scenario::DEFAULT).unwrap();
    let out = fulcrum_sim::run(&ws, &sc, &RunOptions::default(), &mut NoRecord, |_, _| {}).unwrap();
    let j = &out.summary.joints;
    let roll = j["theta1"];
    assert_eq!(out.summary.clamped_setpoints, 0, "the built-in suturing stays within reach");
    // The hydraulic roll behind its analog sensor is far the worst, with a latency of the order
    // of the paper's 135 ms; every other joint is fast.
    assert!(roll.latency_ms > 60.0 && roll.latency_ms < 200.0, "roll latency {} ms", roll.latency_ms);
    assert!(roll.rms_error > 2.0, "roll RMS {} deg", roll.rms_error);
    for name in ["l0", "l1", "l2"] {
        assert!(j[name].rms_error < 1.0, "{name} RMS {} mm", j[name].rms_error);
        assert!(j[name].latency_ms < 20.0, "{name} latency {} ms", j[name].latency_ms);
    }
    for name in ["theta0", "theta2"] {
        assert!(j[name].rms_error < roll.rms_error / 4.0, "{name} RMS {} deg", j[name].rms_error);
        assert!(j[name].latency_ms < roll.latency_ms / 3.0, "{name} latency {} ms", j[name].latency_ms);
    }
    let events: Vec<_> = out.summary.events.iter().map(|e| &e.event).collect();
    assert!(events.contains(&&Event::Homed) && events.contains(&&Event::Engaged));
}

#[test]
fn a_generated_recording_replays_in_closed_loop() {
    use fulcrum_sim::jigsaws::{self, ArmSample, Frame, Hand, ReplayMapping};
    let frames: Vec<Frame> = (0..90)
        .map(|k| {
            let t = k as f64 / jigsaws::RATE_HZ;
            let arm = ArmSample {
                p: Vector3::new(0.1 + 0.01 * t.sin(), -0.05 + 0.005 * t, 0.3),
                r: rot_z(0.1 * t.sin()),
                v: Vector3::zeros(),
                w: Vector3::zeros(),
                gripper: 0.3 + 0.2 * (2.0 * t).sin(),
            };
            Frame { master: [arm, arm], instrument: [arm, arm] }
        })
        .collect();
    let text = jigsaws::format(&frames);
    let parsed = jigsaws::parse(&text, "generated.txt").unwrap();
    let ws = ws();
    let mapping = ReplayMapping::fit(&parsed, Hand::Right, &ws.robot.master, 0.03);
    let sc = Scenario::from_recording("generated", &parsed, mapping);
    assert!((sc.duration() - 89.0 / 30.0).abs() < 1e-12);
    let out = fulcrum_sim::run(&ws, &sc, &RunOptions::default(), &mut NoRecord, |_, _| {}).unwrap();
    assert!(out.summary.engaged_s > 2.5, "engaged {} s", out.summary.engaged_s);
    assert!(out.summary.joints.values().all(|j| j.rms_error.is_finite()));
    assert!(out.trace.setpoint.iter().flatten().all(|x| x.is_finite()));
}

#[test]
#[ignore = "needs the recorded JIGSAWS trials (FULCRUM_JIGSAWS_DIR or ../shared/data/jigsaws)"]
fn the_recorded_suturing_trial_runs_in_closed_loop() {
    let path = common::recorded("Suturing_D005.txt");
    let ws = ws();
    let sc = Scenario::from_file(&path, fulcrum_sim::jigsaws::Hand::Right, None, &ws.robot.master).unwrap();
    let out =
        fulcrum_sim::run(&ws, &sc, &RunOptions { duration: Some(8.0), seed: 1 }, &mut NoRecord, |_, _| {}).unwrap();
    assert!(out.summary.engaged_s > 7.5);
    assert!(out.trace.setpoint.iter().flatten().all(|x| x.is_finite()));
    // The surgeon's wrist asks for more roll than the 1999 wrist has: some setpoints are clamped,
    // and each clamp is reported.
    let starts = out.summary.events.iter().filter(|e| matches!(e.event, Event::ClampStarted { .. })).count();
    assert!(out.summary.clamped_setpoints == 0 || starts > 0);
}

/// The default suturing run on the 1999 robot with its hydraulic lines simulated by `line_model`.
fn with_line_model(line_model: &str) -> fulcrum_sim::Summary {
    let mut d = fulcrum_kinematics::description::RobotDescription::berkeley_ucsf_1999();
    let plant = d.plant.as_mut().expect("the built-in robot has a plant");
    let h = plant["hydraulic"].as_table_mut().expect("a hydraulic table");
    h.insert("line_model".into(), toml::Value::String(line_model.into()));
    let ws = Workstation::new(Robot::new(d)).expect("the robot assembles");
    let sc = Scenario::built_in(fulcrum_sim::scenario::DEFAULT).unwrap();
    fulcrum_sim::run(&ws, &sc, &RunOptions::default(), &mut NoRecord, |_, _| {}).unwrap().summary
}

#[test]
fn the_transmission_line_model_gives_the_reference_ladder_s_eq_44_table_within_5_percent() {
    let (tlm, ladder) = (with_line_model("tlm"), with_line_model("segmented"));
    assert_eq!(tlm.joints.len(), ladder.joints.len());
    let gripper = (tlm.gripper.expect("a gripper row"), ladder.gripper.expect("a gripper row"));
    let rows = tlm.joints.iter().map(|(k, j)| (k.to_string(), *j, ladder.joints[k])).chain([(
        "gripper".to_string(),
        gripper.0,
        gripper.1,
    )]);
    for (name, a, b) in rows {
        for (what, x, y) in [("rms_error", a.rms_error, b.rms_error), ("latency_ms", a.latency_ms, b.latency_ms)] {
            assert!((x / y - 1.0).abs() < 0.05, "{name}.{what}: TLM {x}, ladder {y}");
        }
    }
    // The hydraulic joints do differ: the lines are not the same model.
    assert_ne!(tlm.joints["theta1"].rms_error, ladder.joints["theta1"].rms_error);
}

#[test]
fn the_log_carries_the_robot_in_3d_at_a_viewer_s_rate_in_frames_that_join_up() {
    use fulcrum_sim::record::{FrameTransforms, JsonDecoder, SCENE_EVERY, SceneUpdate, messages};
    use prost::Message as _;
    let ws = ws();
    let sc = Scenario::built_in("suturing").unwrap();
    let opts = RunOptions { duration: Some(2.0), seed: 1 };
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &Default::default()).unwrap();
    let out = fulcrum_sim::run(&ws, &sc, &opts, &mut rec, |_, _| {}).unwrap();
    let log = rec.finish().unwrap().into_inner();
    let (mut tf, mut scene, mut poses) = (vec![], vec![], std::collections::BTreeMap::new());
    let mut json = JsonDecoder::default();
    for m in messages(&log).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/tf" => tf.push((m.log_time, FrameTransforms::decode(&*m.data).unwrap())),
            "/scene" => scene.push((m.log_time, SceneUpdate::decode(&*m.data).unwrap())),
            "/slave/measured_cp" | "/master/measured_cp" => {
                let v = json.decode(&m).unwrap();
                poses.insert((m.channel.topic.to_string(), m.log_time), v);
            }
            _ => {}
        }
        if m.channel.topic == "/tf" || m.channel.topic == "/scene" {
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!((schema.encoding.as_str(), m.channel.message_encoding.as_str()), ("protobuf", "protobuf"));
            assert_eq!(
                schema.name,
                if m.channel.topic == "/tf" { "foxglove.FrameTransforms" } else { "foxglove.SceneUpdate" }
            );
        }
    }
    let cycles = out.trace.len() as u64;
    assert!(cycles > 1900, "{cycles}");
    assert_eq!(tf.len() as u64, cycles.div_ceil(SCENE_EVERY), "one scene every {SCENE_EVERY} cycles");
    assert_eq!(scene.len(), tf.len());
    // Every frame a message names is joined to the tree /tf builds.
    let mut frames = std::collections::BTreeSet::new();
    for (_, f) in &tf {
        for t in &f.transforms {
            frames.insert(t.parent_frame_id.clone());
            frames.insert(t.child_frame_id.clone());
        }
    }
    let want: std::collections::BTreeSet<String> =
        ["fulcrum", "tool", "setpoint", "master_base", "handle"].iter().map(|s| s.to_string()).collect();
    assert_eq!(frames, want);
    for ((_, _), v) in &poses {
        assert!(frames.contains(v["frame_id"].as_str().unwrap()), "{v}");
    }
    for (t, s) in &scene {
        assert_eq!(s.entities.len(), 1);
        let e = &s.entities[0];
        assert!(frames.contains(&e.frame_id), "{}", e.frame_id);
        // The tool frame is the measured pose of that cycle, and the jaws end at its gripper tip.
        let p = &poses[&("/slave/measured_cp".to_string(), *t)]["pose"];
        let tool = tf
            .iter()
            .find(|(u, _)| u == t)
            .unwrap()
            .1
            .transforms
            .iter()
            .find(|x| x.child_frame_id == "tool")
            .unwrap()
            .clone();
        let (at, rot) = (tool.translation.unwrap(), tool.rotation.unwrap());
        for (a, k) in [(at.x, "x"), (at.y, "y"), (at.z, "z")] {
            assert!((a - p["position"][k].as_f64().unwrap()).abs() < 1e-12);
        }
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(rot.w, rot.x, rot.y, rot.z));
        let g = Se3 { r: *q.to_rotation_matrix().matrix(), p: Vector3::new(at.x, at.y, at.z) };
        let tip = ws.robot.slave.tip(&g);
        let jaws = &e.lines[2].points;
        assert!((Vector3::new(jaws[1].x, jaws[1].y, jaws[1].z) - tip).norm() < 1e-9, "jaws end off the tool's tip");
    }
    // A setup's arms draw in frames under their names.
    let f = fulcrum_sim::record::scene_transforms("arm2/", tf[0].1.transforms[0].timestamp.unwrap(), &out.state, None);
    assert!(
        f.transforms.iter().all(|t| t.parent_frame_id.starts_with("arm2/") && t.child_frame_id.starts_with("arm2/"))
    );
}

#[test]
fn with_marked_goals_the_supervisory_slave_moves_only_to_the_marks_and_a_held_button_marks_once() {
    use fulcrum_control::force_feedback::{Architecture, GoalSource};
    let mut ws = ws();
    ws.control.force_feedback.architecture = Architecture::Supervisory;
    ws.control.force_feedback.supervisory_goals = GoalSource::Marked;
    let mut s = enabled_and_homed(&ws, 1);
    let mut events = Vec::new();
    let home = ws.handle_home;
    let at = |dx: f64| Se3::new(home.r, home.p + Vector3::new(dx, 0.0, 0.0));
    let mut cycle = |s: &mut fulcrum_sim::WorkstationState, x: f64, mark: bool| {
        ws.cycle(s, &OperatorInput { mark_goal: mark, ..hand_at(at(x), true) }, &mut events);
    };
    for _ in 0..300 {
        cycle(&mut s, 0.0, false);
    }
    assert!(s.slave.machine.teleop_engaged);
    assert_eq!(s.master.goals_sent, 1, "the goal of the press");
    let held = s.slave.setpoint_cp;
    // The hand moves 20 mm and rests: no goal follows it, the slave holds.
    for i in 0..1000 {
        cycle(&mut s, 0.02 * (i as f64 / 1000.0), false);
    }
    for _ in 0..500 {
        cycle(&mut s, 0.02, false);
    }
    assert_eq!(s.master.goals_sent, 1);
    assert!((s.slave.setpoint_cp.p - held.p).norm() < 1e-9, "the slave holds without a mark");
    // The button held for 200 cycles marks one goal, and the slave goes to its image.
    for _ in 0..200 {
        cycle(&mut s, 0.02, true);
    }
    for _ in 0..1500 {
        cycle(&mut s, 0.02, false);
    }
    assert_eq!(s.master.goals_sent, 2, "a held button marks once");
    let goal = s.master.goal.expect("a goal while engaged").1;
    assert!((goal.p - at(0.02).p).norm() < 0.01, "the goal is near the handle's pose at the mark");
    let moved = (s.slave.setpoint_cp.p - held.p).norm();
    let expected = 0.02 * ws.teleop.position_scale;
    assert!((moved - expected).abs() < 0.1 * expected, "the slave moved {moved} m to the mark, expected {expected}");
    // Periodic goals (the default) take a goal every period and also at a mark.
    ws.control.force_feedback.supervisory_goals = GoalSource::Periodic;
    let (before, period) = (s.master.goals_sent, ws.control.force_feedback.supervisory_period);
    let n = (0.5 / ws.dt) as usize;
    for k in 0..n {
        ws.cycle(&mut s, &OperatorInput { mark_goal: k == 10, ..hand_at(at(0.02), true) }, &mut events);
    }
    let taken = s.master.goals_sent - before;
    let periodic = (0.5 / period).round() as u64;
    assert!(
        taken == periodic + 1 || taken == periodic + 2,
        "{taken} goals in 0.5 s at a {period} s period with a mark"
    );
}
