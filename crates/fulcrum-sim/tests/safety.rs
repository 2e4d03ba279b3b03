//! The workstation with its safety system: the force limiter against each tissue model, faults
//! in closed loop, and fault-free runs without alarms.

mod common;

use fulcrum_kinematics::Robot;
use fulcrum_plant::tissue::ContactKind;
use fulcrum_safety::{Check, Response};
use fulcrum_sim::Scenario;
use fulcrum_sim::campaign::{fault_free, judge, press, tissue_below};
use fulcrum_sim::safety::{Fault, FaultKind, SafeWorkstation};

fn sw() -> SafeWorkstation {
    SafeWorkstation::new(Robot::berkeley_ucsf_1999(), None)
        .expect("the built-in robot assembles with its safety system")
}

#[test]
fn the_force_limiter_holds_each_tissue_model_under_its_bound() {
    let sw = sw();
    let bound = sw.ws.control.force_limit.tissue_bound;
    // Both laws, computed from the robot's cited tissue (human liver in vivo).
    let tissue = sw.ws.plant.description.environment.tissue.contact.material.expect("a cited tissue");
    for model in [tissue.law(ContactKind::KelvinVoigt), tissue.law(ContactKind::HuntCrossley)] {
        let free = press(&sw, model, false);
        let limited = press(&sw, model, true);
        assert!(free.peak_force > 1.5 * bound, "{model:?}: the unlimited press reaches {} N", free.peak_force);
        assert!(limited.peak_force <= 1.1 * bound, "{model:?}: limited to {} N (bound {bound} N)", limited.peak_force);
        assert!(
            limited.peak_force > 0.9 * bound,
            "{model:?}: regulates at the bound, not below: {} N",
            limited.peak_force
        );
        // Back to position control: the force follows the command down as it withdraws.
        let end = limited.force.len() - 1;
        assert!(limited.force[end] < 0.05 && limited.commanded_force[end] < 0.05);
        assert!(limited.events.is_empty(), "{:?}", limited.events);
    }
}

#[test]
fn a_lost_heartbeat_cuts_power_within_two_servo_periods_of_the_timeout() {
    let sw = sw();
    let sc = Scenario::built_in("suturing").unwrap();
    for kind in [FaultKind::HeartbeatLoss, FaultKind::ControllerHang] {
        let r = judge(&sw, &sc, Fault { kind, at: 3.0 }, 1);
        assert!(r.detected, "{kind:?} not detected");
        assert_eq!(r.response, Some(Response::Stop));
        if kind == FaultKind::HeartbeatLoss {
            let after = r.cut_after_timeout_ms.expect("the watchdog tripped");
            assert!((0.0..=2.0).contains(&after), "cut {after} ms after the timeout");
            assert_eq!(r.first_event.as_ref().unwrap().check, Check::Heartbeat);
        }
        assert!(r.excursion_mm <= 2.0);
    }
}

#[test]
fn sensor_and_actuator_faults_stop_the_slave_and_command_faults_are_clamped() {
    let mut sw = sw();
    let sc = Scenario::built_in("knot-tying").unwrap();
    sw.tissue = Some(tissue_below(&sw, &sc, 3e-3));
    for (kind, response) in [
        (FaultKind::EncoderJump, Response::Stop),
        (FaultKind::ActuatorRunaway, Response::Stop),
        (FaultKind::TendonSlip, Response::Stop),
        (FaultKind::SensorDropout, Response::Stop),
        (FaultKind::CommandSpike, Response::Clamp),
        (FaultKind::OutOfRangeSetpoint, Response::Clamp),
    ] {
        let r = judge(&sw, &sc, Fault { kind, at: 5.0 }, 2);
        assert!(r.detected, "{kind:?} not detected");
        assert_eq!(r.response, Some(response), "{kind:?}: {:?}", r.first_event);
        assert!(r.detection_ms.unwrap() < 200.0, "{kind:?} detected after {:?} ms", r.detection_ms);
        assert!(r.excursion_mm <= 2.0, "{kind:?}: {} mm past the boundary", r.excursion_mm);
        assert!(r.contact_force_n <= 1.1 * sw.ws.control.force_limit.tissue_bound, "{kind:?}: {} N", r.contact_force_n);
    }
}

#[test]
fn the_built_in_scenarios_raise_no_alarm() {
    for (name, _) in fulcrum_sim::scenario::BUILT_IN {
        let sc = Scenario::built_in(name).unwrap();
        // Palpation on its own tissue, pressing on it.
        let mut sw = sw();
        sw.place(sc.tissue());
        let run = fault_free(&sw, &sc, 1);
        assert!(run.alarms.is_empty(), "{name}: {:?}", run.alarms);
        assert!(run.duration_s > sc.duration(), "{name}: ran {} s", run.duration_s);
    }
}

#[test]
#[ignore = "needs the recorded JIGSAWS trials (FULCRUM_JIGSAWS_DIR or ../shared/data/jigsaws)"]
fn the_recorded_trials_raise_no_alarm() {
    let sw = sw();
    for trial in ["Suturing_D005.txt", "Knot_Tying_D004.txt"] {
        let path = common::recorded(trial);
        let sc = Scenario::from_file(&path, fulcrum_sim::jigsaws::Hand::Right, None, &sw.ws.robot.master).unwrap();
        let run = fault_free(&sw, &sc, 1);
        assert!(run.alarms.is_empty(), "{trial}: {:?}", run.alarms);
    }
}

#[test]
fn every_cited_tissue_is_pressed_stably_and_held_at_the_bound() {
    // The contact is explicit at the plant's 10 kHz: each cited material, from the softest
    // (stomach) to the stiffest (diseased liver in vivo), through both laws at the robot's tip.
    let sw = sw();
    let bound = sw.ws.control.force_limit.tissue_bound;
    let mut at = sw.ws.plant.description.environment.tissue.contact.material.expect("a cited tissue");
    for material in fulcrum_plant::literature::MATERIALS {
        at.material = material;
        for kind in [ContactKind::KelvinVoigt, ContactKind::HuntCrossley] {
            let r = press(&sw, at.law(kind), true);
            assert!(r.force.iter().all(|f| f.is_finite()), "{} {kind:?}", material.name);
            assert!(r.peak_force <= 1.1 * bound, "{} {kind:?}: {} N", material.name, r.peak_force);
            // A tissue stiff enough to reach the bound within the press is held there.
            if r.peak_commanded_force > 2.0 * bound {
                assert!(r.peak_force > 0.9 * bound, "{} {kind:?}: {} N", material.name, r.peak_force);
            }
            assert!(r.events.is_empty(), "{} {kind:?}: {:?}", material.name, r.events);
        }
    }
}

#[test]
fn a_nan_reading_stops_the_slave_keeps_its_setpoints_finite_and_leaves_a_readable_log() {
    use fulcrum_sim::record::{McapRecorder, read_tracking};
    let sw = sw();
    let sc = Scenario::built_in("suturing").unwrap();
    let fault = Fault { kind: FaultKind::NanReading, at: 1.0 };
    let opts = fulcrum_sim::RunOptions { duration: Some(1.5), seed: 1 };
    let mut rec = McapRecorder::new(std::io::Cursor::new(Vec::new()), &Default::default()).unwrap();
    let out = fulcrum_sim::run::run_safe(&sw, &sc, &opts, Some(fault), &mut rec, |_, _| {}).unwrap();
    let log = rec.finish().unwrap().into_inner();
    let se = out.summary.safety_events.as_ref().unwrap();
    assert!(se.iter().any(|e| e.check == Check::SensorNan && e.response == Response::Stop), "{se:?}");
    // Unpowered, the setpoints follow the readings, but never a reading that is not finite.
    assert!(out.trace.setpoint.iter().flatten().all(|x| x.is_finite()));
    // The measured gripper is NaN in the log (written as null) and reads back as NaN.
    assert!(out.state.slave.measured[6].is_nan());
    let back = read_tracking(&log).expect("a log written after a NaN fault reads back");
    assert_eq!(back.len(), out.trace.len());
    // A stop is logged through the one state path: FAULT, then disengaged.
    let ev: Vec<_> = out.summary.events.iter().map(|e| serde_json::to_string(&e.event).unwrap()).collect();
    let i = ev.iter().position(|e| e.contains("\"to\":\"FAULT\"")).unwrap_or_else(|| panic!("{ev:?}"));
    assert!(ev[i + 1].contains("disengaged"), "{ev:?}");
}

#[test]
fn a_fault_the_monitor_cannot_see_is_reported_missed_and_detections_are_the_faults_own() {
    let sw = sw();
    let sc = Scenario::built_in("suturing").unwrap();
    // The roll's analog sensor drifts slowly: no redundant sensor, the servo follows the reading.
    let r = judge(&sw, &sc, Fault { kind: FaultKind::RollSensorDrift, at: 3.0 }, 1);
    assert!(!r.detected, "{:?}", r.first_event);
    assert_eq!(r.response, None);
    let summary = fulcrum_sim::campaign::campaign(
        &sw,
        std::slice::from_ref(&sc),
        &[],
        &[FaultKind::RollSensorDrift],
        1,
        1,
        |_, _| {},
    );
    assert_eq!((summary.injected, summary.missed), (1, 1));
    // An event on another part is no answer: a stuck l1 encoder is not detected by a trip on l0.
    let stuck = judge(&sw, &sc, Fault { kind: FaultKind::StuckSensor, at: 3.0 }, 1);
    let e = stuck.first_event.expect("detected");
    assert!(e.what.starts_with("l1"), "{e:?}");
    let other = fulcrum_safety::SafetyEvent { what: "l0".into(), ..e.clone() };
    assert!(!FaultKind::StuckSensor.explains(&other));
    assert!(FaultKind::StuckSensor.explains(&e));
}

#[test]
fn the_campaign_in_parallel_is_the_campaign_run_serially() {
    let sw = sw();
    let sc = [Scenario::built_in("suturing").unwrap()];
    let classes = [FaultKind::StuckSensor, FaultKind::CommandSpike, FaultKind::LinkLoss];
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let run = |jobs| {
        fulcrum_sim::on_threads(Some(jobs), || {
            fulcrum_sim::campaign::campaign(&sw, &sc, &[], &classes, 5, 7, |d, t| {
                assert!(d <= t, "{d} of {t}");
                calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
        })
        .unwrap()
    };
    let serial = run(1);
    let parallel = run(3);
    // As written: a NaN reading (JSON's null) equals itself there.
    assert_eq!(serde_json::to_value(&serial).unwrap(), serde_json::to_value(&parallel).unwrap());
    // Five faults, the scenario's tissue, its fault-free run: seven runs, each reported once.
    assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), 2 * 7);
    assert_eq!(serial.injected, 5);
    assert!(fulcrum_sim::on_threads(Some(0), || ()).unwrap_err().contains("--jobs 0"));
}

#[test]
fn a_cut_or_congested_link_pauses_the_slave_within_its_timeout() {
    let sw = sw();
    let sc = Scenario::built_in("suturing").unwrap();
    let pause_after = sw.ws.link_description.pause_after;
    for kind in [FaultKind::LinkLoss, FaultKind::DelaySpike] {
        let r = judge(&sw, &sc, Fault { kind, at: 3.0 }, 1);
        let e = r.first_event.as_ref().unwrap_or_else(|| panic!("{kind:?} not detected"));
        assert_eq!((e.check, e.response), (Check::LinkSilent, Response::Pause), "{kind:?}");
        let ms = r.detection_ms.unwrap();
        assert!(ms > pause_after * 1e3 && ms <= pause_after * 1e3 + 2.0, "{kind:?}: {ms} ms");
        assert_eq!(r.response, Some(Response::Pause));
    }
}

#[test]
fn attacks_on_the_link_are_refused_and_move_nothing_but_on_an_unsealed_link_a_forgery_moves_the_slave() {
    use fulcrum_sim::campaign::{SafetyTrace, run_one};
    let sw = sw();
    let sc = Scenario::built_in("suturing").unwrap();
    for (kind, reason) in [
        (FaultKind::ForgedCommands, "link: authentication"),
        (FaultKind::TamperedCommands, "link: authentication"),
        (FaultKind::ReplayedCommands, "link: reordered"),
        (FaultKind::CommandFlood, "link: authentication"),
    ] {
        let r = judge(&sw, &sc, Fault { kind, at: 4.0 }, 1);
        let e = r.first_event.as_ref().unwrap_or_else(|| panic!("{kind:?} not refused"));
        assert_eq!((e.check, e.what.as_str(), e.response), (Check::LinkRefused, reason, Response::None), "{kind:?}");
        assert_eq!(r.detection_ms, Some(0.0), "{kind:?}: refused in the cycle the frames arrive");
        assert_eq!(r.deviation_mm, Some(0.0), "{kind:?} moved the slave");
        assert_eq!(r.unexplained_events, 0, "{kind:?}");
    }
    // The same forgery on a link without a pairing secret: its unsealed frames are taken, and the
    // measure of the campaign sees the slave leave the surgeon's path (and the console's forged
    // disable press applied).
    assert!(sw.ws.link_key.is_none());
    let at = 4.0;
    let (mut clean, mut attacked) = (SafetyTrace::default(), SafetyTrace::default());
    run_one(&sw, &sc, None, Some(at + 0.5), 1, Some(&mut clean));
    let run =
        run_one(&sw, &sc, Some(Fault { kind: FaultKind::ForgedCommands, at }), Some(at + 0.5), 1, Some(&mut attacked));
    let moved = attacked.farthest_from(&clean, at);
    // The measure fails closed: a tip that could not be computed, or a run cut short, is as far
    // as can be.
    let mut lost = clean.clone();
    lost.tip.last_mut().unwrap()[0] = f64::NAN;
    assert_eq!(lost.farthest_from(&clean, at), f64::INFINITY);
    let mut short = clean.clone();
    short.time.pop();
    short.tip.pop();
    assert_eq!(short.farthest_from(&clean, at), f64::INFINITY);
    assert!(moved > 1e-3, "the forged commands moved the tip {moved} m");
    assert_eq!(run.state.ws.slave.machine.state, fulcrum_control::OperatingState::Disabled, "the forged press applied");
}

#[test]
fn the_tip_advanced_by_its_jacobian_over_a_servo_cycle_stays_far_inside_the_tissues_contact_scale() {
    use fulcrum_sim::safety::ContactFrame;
    use rand::{Rng, SeedableRng};
    let sw = sw();
    let ws = &sw.ws;
    let slave = &ws.robot.slave;
    let fast =
        fulcrum_safety::SafetyDescription::from_table(ws.robot.description.safety.as_ref()).unwrap().velocity_max;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(13);
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    for _ in 0..400 {
        // A configuration near home, and the joints moving at the safety monitor's bounds on speed
        // (the fastest the monitor lets any joint move), each in a random direction.
        let h = ws.home.to_array();
        let q: [f64; 6] =
            std::array::from_fn(|i| h[i] + rng.random_range(-1.0..1.0) * [0.03, 0.03, 0.03, 1.0, 0.6, 0.6][i]);
        let Some(frame) = ContactFrame::at(slave, &ws.newton, &q, &ws.initial_state(1).slave.theta_f, true) else {
            continue;
        };
        let qd: [f64; 6] = std::array::from_fn(|i| fast[i] * if rng.random::<bool>() { 1.0 } else { -1.0 });
        for step in 1..=9 {
            let t = step as f64 * 1e-4;
            let q1: [f64; 6] = std::array::from_fn(|i| q[i] + qd[i] * t);
            let j = fulcrum_kinematics::SlaveJoints::from_array(q1);
            let Ok(exact) = slave.fk_retrying(&j, None, &ws.newton) else { continue };
            worst = worst.max((frame.tip_at(&q1) - slave.tip(&exact.g_ft)).norm());
            checked += 1;
        }
    }
    assert!(checked > 2000, "{checked}");
    // The tissue's contact scale: the depth at which it pushes back with the force limiter's bound.
    let tissue = ws.plant.description.environment.tissue;
    let bound = ws.control.force_limit.tissue_bound;
    let (mut lo, mut hi) = (0.0, 0.05);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if tissue.contact.force(mid, 0.0) < bound { lo = mid } else { hi = mid }
    }
    assert!(lo > 1e-4, "the tissue reaches {bound} N at {lo} m");
    assert!(
        worst < 0.02 * lo,
        "the Jacobian's tip is {:.2} um off; the tissue's scale is {:.2} mm",
        worst * 1e6,
        lo * 1e3
    );
    assert!(worst > 0.0);
    eprintln!(
        "tip advanced by the Jacobian: worst {:.3} um over a cycle at the speed bounds; bound force at {:.2} mm",
        worst * 1e6,
        lo * 1e3
    );
}

/// The operator's input of a console whose hand rests on the handle at its home pose.
fn resting(sw: &SafeWorkstation, engage: bool) -> fulcrum_sim::workstation::OperatorInput {
    use fulcrum_plant::master_device::HandIntent;
    use nalgebra::Vector3;
    fulcrum_sim::workstation::OperatorInput {
        hand: HandIntent { pose: sw.ws.handle_home, velocity: Vector3::zeros(), angular_velocity: Vector3::zeros() },
        grip: 0.0,
        engage,
        mark_goal: false,
    }
}

/// Powers and homes the slave, then engages, by the console's presses.
fn engaged(sw: &SafeWorkstation) -> (fulcrum_sim::safety::SafeState, Vec<fulcrum_sim::workstation::TimedEvent>) {
    let mut s = sw.initial_state(7, None);
    let mut events = Vec::new();
    fulcrum_sim::run::power_up(&sw.ws, &mut s.ws);
    let homing = (sw.ws.control.homing_duration / sw.ws.dt) as usize + 200;
    for _ in 0..homing {
        sw.cycle(&mut s, &resting(sw, false), &mut events);
    }
    for _ in 0..100 {
        sw.cycle(&mut s, &resting(sw, true), &mut events);
    }
    assert!(s.ws.slave.machine.is_homed && s.ws.slave.machine.teleop_engaged, "{events:?}");
    (s, events)
}

#[test]
fn the_emergency_stop_cuts_the_power_at_the_next_plant_step_and_keeps_it_cut() {
    use fulcrum_control::OperatingState;
    let sw = sw();
    let (mut s, mut events) = engaged(&sw);
    assert!(s.powered);
    sw.emergency_stop(&mut s, "console", &mut events);
    assert_eq!(s.ws.slave.machine.state, OperatingState::Fault);
    assert!(!s.ws.slave.machine.teleop_engaged);
    let e = s.events.last().expect("the press is a safety event");
    assert_eq!((e.check, e.response, e.what.as_str()), (Check::EmergencyStop, Response::Stop, "console"));
    // The very next servo cycle runs unpowered, and so does every later one, whatever is pressed.
    sw.cycle(&mut s, &resting(&sw, true), &mut events);
    assert!(!s.powered);
    sw.ws.request(&mut s.ws, fulcrum_link::StateCommand::Disable);
    sw.ws.request(&mut s.ws, fulcrum_link::StateCommand::Enable);
    for _ in 0..200 {
        sw.cycle(&mut s, &resting(&sw, true), &mut events);
        assert!(!s.powered);
    }
}

#[test]
fn a_lost_console_pauses_the_slave_where_it_is() {
    use fulcrum_control::OperatingState;
    let sw = sw();
    let (mut s, mut events) = engaged(&sw);
    let held = s.ws.slave.setpoint;
    sw.operator_lost(&mut s, "console", &mut events);
    assert_eq!(s.ws.slave.machine.state, OperatingState::Paused);
    assert!(!s.ws.slave.machine.teleop_engaged);
    let e = s.events.last().expect("the loss is a safety event");
    assert_eq!((e.check, e.response), (Check::LinkSilent, Response::Pause));
    for _ in 0..100 {
        sw.cycle(&mut s, &resting(&sw, true), &mut events);
    }
    assert!(s.powered, "a pause holds under power");
    let moved = held.iter().zip(&s.ws.slave.setpoint).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved < 1e-3, "the setpoint moved {moved} while paused");
}

#[test]
fn the_emergency_stop_over_the_link_goes_ahead_of_waiting_presses_and_cuts_the_power_on_arrival() {
    use fulcrum_control::OperatingState;
    use fulcrum_link::StateCommand;
    let sw = sw();
    let (mut s, mut events) = engaged(&sw);
    // Presses queued behind one another, then the stop: it replaces them all.
    for c in [StateCommand::Pause, StateCommand::Resume, StateCommand::Home] {
        sw.ws.request(&mut s.ws, c);
    }
    sw.ws.request(&mut s.ws, StateCommand::EmergencyStop);
    assert!(s.ws.master.requests.is_empty());
    let sent = s.ws.cycle;
    let mut arrived = None;
    for _ in 0..20 {
        sw.cycle(&mut s, &resting(&sw, true), &mut events);
        if s.ws.slave.machine.state == OperatingState::Fault {
            arrived = Some(s.ws.cycle - sent);
            break;
        }
    }
    // In process the link delivers a command in the cycle it is sent.
    assert_eq!(arrived, Some(1), "{events:?}");
    assert!(events.iter().any(|e| e.event == fulcrum_sim::workstation::Event::EmergencyStop));
    let e = s.events.iter().find(|e| e.check == Check::EmergencyStop).expect("a safety event");
    assert_eq!((e.what.as_str(), e.response), ("link", Response::Stop));
    sw.cycle(&mut s, &resting(&sw, true), &mut events);
    assert!(!s.powered);
    assert_eq!(s.ws.slave.machine.state, OperatingState::Fault);
}

#[test]
fn the_campaign_places_each_scenario_s_own_contact_and_its_bound() {
    use fulcrum_sim::campaign::placed_for;
    let base = sw();
    let fl = base.ws.control.force_limit;
    // The needle scenario drives its needle, under the limiter's needle bound.
    let needle = placed_for(&base, &Scenario::built_in("needle").unwrap());
    assert!(needle.tissue.is_some() && needle.needle.is_some());
    assert_eq!(needle.limiter.map(|l| l.bound), Some(fl.needle_bound));
    // Palpation presses on its block; suturing gets a block under its deepest reach; neither
    // holds a needle, and both are limited at the tissue bound.
    for name in ["palpation", "suturing"] {
        let w = placed_for(&base, &Scenario::built_in(name).unwrap());
        assert!(w.tissue.is_some() && w.needle.is_none(), "{name}");
        assert_eq!(w.limiter.map(|l| l.bound), Some(fl.tissue_bound), "{name}");
    }
}

/// A pause of the monitor's holds the arm where it is, the trailing hydraulic roll too: the hold
/// at the measured joints is the monitor's new safe setpoint, not a spike that its rate limit
/// walks back toward the setpoint the roll was trailing.
#[test]
fn a_pause_of_the_monitor_holds_a_trailing_roll_where_it_is() {
    use fulcrum_control::OperatingState;
    use fulcrum_sim::workstation::Workstation;
    let mut sw = sw();
    let sc = Scenario::built_in("suturing").unwrap();
    let mut s = sw.initial_state(1, None);
    let mut events = Vec::new();
    fulcrum_sim::run::power_up(&sw.ws, &mut s.ws);
    let input = |sw: &SafeWorkstation, s: &fulcrum_sim::safety::SafeState| {
        fulcrum_sim::run::operator_input(&sw.ws, &sc, sw.ws.time(&s.ws))
    };
    // Into the task until the roll trails its setpoint by 0.05 rad (its 0.1 s lag, Sec. V).
    let lag = |s: &fulcrum_sim::safety::SafeState| s.ws.slave.setpoint[4] - Workstation::actual(&s.ws)[4];
    while !(s.ws.slave.machine.teleop_engaged && lag(&s).abs() > 0.05) {
        assert!(sw.ws.time(&s.ws) < 15.0, "the roll never trailed by 0.05 rad");
        let i = input(&sw, &s);
        sw.cycle(&mut s, &i, &mut events);
    }
    let trailing = lag(&s);
    // The tracking bound tightened under it: the monitor pauses on the roll's tracking error.
    sw.monitor.d.tracking_error_max[4] = 0.01;
    while s.ws.slave.machine.state != OperatingState::Paused {
        let i = input(&sw, &s);
        sw.cycle(&mut s, &i, &mut events);
    }
    assert!(s.events.iter().any(|e| e.check == Check::TrackingError && e.response == Response::Pause));
    let held = s.ws.slave.setpoint;
    let at_pause = Workstation::actual(&s.ws)[4];
    for _ in 0..300 {
        let i = input(&sw, &s);
        sw.cycle(&mut s, &i, &mut events);
    }
    assert_eq!(s.ws.slave.setpoint[..6], held[..6], "the hold stays where the pause put it");
    let moved = Workstation::actual(&s.ws)[4] - at_pause;
    assert!(moved.abs() < 0.25 * trailing.abs(), "the roll ran on {moved} rad after the pause, trailing {trailing}");
}
