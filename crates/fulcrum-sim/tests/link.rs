//! The workstation split at the link: the master side and the slave side meet only through it.
//! Supervision (a silent link pauses, then faults, the slave), a cut and restored link, and runs
//! through an impaired link.

use fulcrum_control::OperatingState;
use fulcrum_kinematics::Robot;
use fulcrum_link::sim::{Impairment, SimLink};
use fulcrum_sim::experiments::{enabled_and_homed, resting_hand};
use fulcrum_sim::record::NoRecord;
use fulcrum_sim::workstation::Event;
use fulcrum_sim::{RunOptions, Scenario, Workstation};

fn ws() -> Workstation {
    Workstation::new(Robot::berkeley_ucsf_1999()).expect("the built-in robot assembles")
}

/// The workstation enabled, homed and teleoperated for 50 ms, the hand resting on the handle with
/// the clutch held.
fn engaged() -> (
    Workstation,
    fulcrum_sim::WorkstationState,
    Vec<fulcrum_sim::workstation::TimedEvent>,
    fulcrum_sim::workstation::OperatorInput,
) {
    let ws = ws();
    let mut s = enabled_and_homed(&ws, 1);
    let mut events = Vec::new();
    let mut input = resting_hand(&ws);
    input.engage = true;
    for _ in 0..50 {
        ws.cycle(&mut s, &input, &mut events);
    }
    (ws, s, events, input)
}

fn cut() -> SimLink {
    let dead = Impairment { loss: 1.0, ..Default::default() };
    SimLink { command: dead, feedback: dead }
}

#[test]
fn a_silent_link_pauses_the_slave_then_faults_it_and_the_slave_holds_still() {
    let (ws, mut s, mut events, mut input) = engaged();
    assert!(s.slave.machine.teleop_engaged);
    // The console sees the slave engaged through the feedback.
    assert!(s.master.feedback.is_some_and(|f| f.teleop_engaged && f.state == OperatingState::Enabled));
    // The link is cut: the same state, driven by a model whose link loses everything.
    let dead = Workstation { link: cut(), ..ws.clone() };
    let tip = dead.robot.slave.tip(&s.slave.measured_cp);
    let d = dead.link_description;
    let cut_at = dead.time(&s);
    let (mut paused_at, mut faulted_at, mut moved) = (None, None, 0.0f64);
    for _ in 0..1200 {
        // The hand goes on moving the handle: nothing of it reaches the slave.
        input.hand.pose.p.x += 1e-5;
        dead.cycle(&mut s, &input, &mut events);
        let t = dead.time(&s);
        if s.slave.machine.state == OperatingState::Paused {
            paused_at.get_or_insert(t);
        }
        if s.slave.machine.state == OperatingState::Fault {
            faulted_at.get_or_insert(t);
        }
        moved = moved.max((dead.robot.slave.tip(&s.slave.measured_cp) - tip).norm());
    }
    let paused_at = paused_at.expect("paused") - cut_at;
    let faulted_at = faulted_at.expect("faulted") - cut_at;
    assert!(
        paused_at > d.pause_after && paused_at <= d.pause_after + 2.5 * dead.dt,
        "paused {paused_at} s after the cut"
    );
    assert!(faulted_at > d.fault_after && faulted_at <= d.fault_after + 2.5 * dead.dt, "faulted {faulted_at} s after");
    assert!(!s.slave.machine.teleop_engaged);
    assert!(moved < 0.5e-3, "the tip moved {moved} m after the cut");
    assert_eq!((s.slave.link_pauses, s.slave.link_faults), (1, 1));
    let lost: Vec<_> = events.iter().filter(|e| matches!(e.event, Event::LinkLost { .. })).collect();
    assert_eq!(lost.len(), 2, "{lost:?}");
}

#[test]
fn when_the_link_returns_nothing_jumps_and_engaging_is_as_after_a_clutch() {
    let (ws, mut s, mut events, mut input) = engaged();
    let dead = Workstation { link: cut(), ..ws.clone() };
    for _ in 0..100 {
        dead.cycle(&mut s, &input, &mut events);
    }
    assert_eq!(s.slave.machine.state, OperatingState::Paused);
    let held = s.slave.setpoint;
    // The link is back, the surgeon still holds the clutch with the handle moved away: the slave
    // stays paused and holds where it was.
    input.hand.pose.p.x += 0.01;
    for _ in 0..200 {
        ws.cycle(&mut s, &input, &mut events);
    }
    assert_eq!(s.slave.machine.state, OperatingState::Paused);
    assert!(held.iter().zip(s.slave.setpoint).all(|(a, b)| (a - b).abs() < 1e-3), "{held:?} {:?}", s.slave.setpoint);
    // The operator resumes; the clutch is still pressed, so nothing engages until it is
    // released and pressed again, as after a clutch.
    ws.command(&mut s, fulcrum_control::Command::Resume, &mut events).unwrap();
    for _ in 0..20 {
        ws.cycle(&mut s, &input, &mut events);
    }
    assert!(!s.slave.machine.teleop_engaged);
    input.engage = false;
    for _ in 0..20 {
        ws.cycle(&mut s, &input, &mut events);
    }
    input.engage = true;
    for _ in 0..20 {
        ws.cycle(&mut s, &input, &mut events);
    }
    assert!(s.slave.machine.teleop_engaged, "re-engaged after a fresh press: {:?}", &events[events.len() - 5..]);
}

#[test]
fn a_delayed_link_delays_the_slave_by_its_delay_and_runs_repeat_with_the_seed() {
    let sc = Scenario::built_in("suturing").unwrap();
    let opts = RunOptions { duration: Some(3.0), seed: 2 };
    let run = |ws: &Workstation| fulcrum_sim::run(ws, &sc, &opts, &mut NoRecord, |_, _| {}).unwrap();
    let direct = run(&ws());
    let delay = Impairment { delay: 0.05, ..Default::default() };
    let delayed_ws = Workstation { link: SimLink { command: delay, feedback: delay }, ..ws() };
    let delayed = run(&delayed_ws);
    // The slave engages four delays later: the prelude waits for enable, its acknowledgement and
    // home to cross (three), then the clutch crosses (one); it tracks the delayed commands as well
    // as the direct ones (tracking is judged at the slave).
    let engaged = |o: &fulcrum_sim::RunOutput| {
        o.summary.events.iter().find(|e| matches!(e.event, Event::Engaged)).map(|e| e.time_s).unwrap()
    };
    assert!((engaged(&delayed) - engaged(&direct) - 0.2).abs() < 1.5e-3, "{} {}", engaged(&delayed), engaged(&direct));
    for (k, j) in &direct.summary.joints {
        let dj = delayed.summary.joints[k];
        assert!((dj.rms_error - j.rms_error).abs() <= 0.1 * j.rms_error, "{k}: {} vs {}", dj.rms_error, j.rms_error);
    }
    // The run is longer by the prelude's 150 ms, and its last 50 ms of commands are in flight.
    assert_eq!(delayed.summary.link.commands_accepted, direct.summary.link.commands_accepted + 150 - 50);
    // An impaired link is repeatable: the same seed, the same run.
    let lossy = Impairment { delay: 0.02, jitter: 0.005, loss: 0.2, reorder: 0.05, reorder_by: 0.005, duplicate: 0.05 };
    let lossy_ws = Workstation { link: SimLink { command: lossy, feedback: lossy }, ..ws() };
    let (a, b) = (run(&lossy_ws), run(&lossy_ws));
    assert_eq!(a.state, b.state);
    assert_eq!(a.summary.link, b.summary.link);
    let r = a.summary.link.commands_rejected;
    assert!(r.replayed > 0 && r.reordered > 0 && r.stale == 0 && r.malformed == 0, "{r:?}");
    assert_eq!(a.summary.link.pauses, 0, "a lossy link is not a silent one");
}

#[test]
fn forged_tampered_replayed_and_flooding_frames_never_move_the_slave() {
    use fulcrum_kinematics::se3::Se3;
    use fulcrum_link::auth::Key;
    use fulcrum_link::{Direction, Frame, MasterCommand};
    let ws = Workstation { link_key: Some(Key::from_bytes(&[3; 32])), ..ws() };
    let attacker = Key::from_bytes(&[4; 32]);
    let sc = Scenario::built_in("suturing").unwrap();
    let run = |attack: bool| {
        let mut s = ws.initial_state(1);
        let mut events = Vec::new();
        fulcrum_sim::run::power_up(&ws, &mut s);
        let mut captured: Vec<Frame> = Vec::new();
        for k in 0..3000u64 {
            let t = ws.time(&s);
            let input = fulcrum_sim::run::operator_input(&ws, &sc, t);
            if attack && k >= 1000 {
                // Every cycle from 1 s on, frames that arrive with the master's command.
                let far = MasterCommand {
                    seq: 1_000_000 + k,
                    time: t,
                    servo_cp: Se3::from_translation(nalgebra::Vector3::new(0.05, -0.04, 0.2)),
                    grip: 1.0,
                    engage: true,
                    session: 666,
                    // A forged press of the console's buttons as well.
                    request: Some(fulcrum_link::StateRequest {
                        command: fulcrum_link::StateCommand::Disable,
                        number: 1_000,
                    }),
                    clock_offset: 0.0,
                    wave: None,
                    hand_force: None,
                    goal: None,
                };
                let plain = Frame::new(&far.encode()).unwrap();
                let inject = |s: &mut fulcrum_sim::WorkstationState, f: &Frame| s.link.inject(Direction::Command, t, f);
                inject(&mut s, &attacker.seal(&plain)); // forged under another key
                inject(&mut s, &plain); // not sealed at all
                if let Some(old) = captured.get(captured.len().saturating_sub(300)) {
                    inject(&mut s, old); // replayed, 0.3 s old
                    let mut b = old.as_bytes().to_vec();
                    let n = b.len();
                    b[n / 2] ^= 0x10;
                    inject(&mut s, &Frame::new(&b).unwrap()); // tampered
                }
                for _ in 0..50 {
                    inject(&mut s, &attacker.seal(&plain)); // a flood
                }
            }
            ws.cycle(&mut s, &input, &mut events);
            // What went by on the command direction this cycle, as an eavesdropper records it (the
            // slave took it within the cycle): the same authentic command, sealed under the link's
            // key as the master sealed it.
            captured.push(
                ws.link_key.as_ref().unwrap().seal(
                    &Frame::new(
                        &MasterCommand {
                            seq: s.master.seq,
                            time: t,
                            servo_cp: s.master.master_cp,
                            grip: input.grip,
                            engage: input.engage,
                            session: s.master.session,
                            request: s.master.request,
                            clock_offset: s.master.clock.offset(),
                            wave: None,
                            hand_force: None,
                            goal: None,
                        }
                        .encode(),
                    )
                    .unwrap(),
                ),
            );
        }
        (s, events)
    };
    let ((quiet, _), (attacked, events)) = (run(false), run(true));
    // The slave did exactly what it did without the attacker.
    assert_eq!(attacked.slave.plant, quiet.slave.plant);
    assert_eq!(attacked.slave.setpoint, quiet.slave.setpoint);
    assert_eq!(attacked.slave.machine, quiet.slave.machine);
    assert!(attacked.slave.machine.teleop_engaged);
    let r = attacked.slave.receiver.rejected;
    assert_eq!(r.authentication, 2000 * 53, "forged, unsealed, tampered, flooded: {r:?}");
    assert_eq!(r.reordered, 2000, "the replays: {r:?}");
    assert_eq!(attacked.slave.receiver.accepted, quiet.slave.receiver.accepted);
    // Logged once each, where the refusals began (the attack lasts to the end of the run).
    let logged: Vec<_> = events
        .iter()
        .filter_map(|e| match e.event {
            Event::FramesRejected { reason, ended, .. } => Some((e.time_s, reason, ended)),
            _ => None,
        })
        .collect();
    assert_eq!(logged, [(1.0, "authentication", false), (1.0, "reordered", false)], "{logged:?}");
}

#[test]
fn a_restarted_master_is_accepted_only_once_teleoperation_is_disengaged() {
    let (ws, mut s, mut events, mut input) = engaged();
    assert!(s.slave.machine.teleop_engaged);
    // The console restarts: a new session, its sequence from the start, the handle moved.
    s.master.session ^= 0xDEAD;
    s.master.seq = 0;
    input.hand.pose.p.x += 0.01;
    let held = s.slave.setpoint;
    for _ in 0..200 {
        ws.cycle(&mut s, &input, &mut events);
    }
    let r = s.slave.receiver;
    // Engaged, its commands were refused until the silence paused the slave; then, disengaged,
    // the new session was accepted, and nothing moved.
    // (51 refused: the silence passes `pause_after` = 50 ms at the 51st cycle.)
    assert_eq!(r.rejected.session, 51, "{:?}", r.rejected);
    assert_eq!(r.session, Some(s.master.session));
    assert_eq!(s.slave.machine.state, OperatingState::Paused);
    assert!(!s.slave.machine.teleop_engaged);
    assert!(held.iter().zip(s.slave.setpoint).all(|(a, b)| (a - b).abs() < 1e-3));
    // The spell of refused sessions is logged where it began and, a second after it ended, with
    // its count.
    for _ in 0..1100 {
        ws.cycle(&mut s, &input, &mut events);
    }
    let spells: Vec<_> = events
        .iter()
        .filter_map(|e| match e.event {
            Event::FramesRejected { reason: "session", count, ended } => Some((count, ended)),
            _ => None,
        })
        .collect();
    assert_eq!(spells, [(1, false), (51, true)], "{spells:?}");
}

#[test]
fn a_slave_refuses_to_engage_with_a_master_of_the_other_kind_of_waves() {
    use fulcrum_control::Command;
    use fulcrum_control::force_feedback::Architecture;
    for (slave, master, refused) in [
        (Architecture::PositionForce, true, Some("the master runs wave variables")),
        (Architecture::Wave, false, Some("the slave runs wave variables")),
        (Architecture::Wave, true, None),
        (Architecture::PositionForce, false, None),
    ] {
        let mut ws = ws();
        ws.control.force_feedback.architecture = slave;
        let mut s = enabled_and_homed(&ws, 1);
        s.slave.master_waves = Some(master);
        let mut events = Vec::new();
        ws.command(&mut s, Command::Engage, &mut events).unwrap();
        let reason = events.iter().find_map(|e| match &e.event {
            Event::EngageRefused { reason } => Some(reason.clone()),
            _ => None,
        });
        match refused {
            Some(why) => {
                assert!(reason.as_ref().is_some_and(|r| r.contains(why)), "{slave:?} {master}: {reason:?}");
                assert!(!s.slave.machine.teleop_engaged && s.slave.engage_refusals == 1);
            }
            None => assert!(reason.is_none() && s.slave.machine.teleop_engaged, "{slave:?} {master}: {reason:?}"),
        }
    }
}
