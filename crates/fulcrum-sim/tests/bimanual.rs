//! The bimanual workstation: two arms in one loop, as alone where they keep apart, and the guard
//! between them where their motions would collide.

mod common;

use fulcrum_safety::{Check, Response};
use fulcrum_sim::bimanual::{self, Bimanual};
use fulcrum_sim::jigsaws::{self, ArmSample, Frame};
use fulcrum_sim::record::NoRecord;
use fulcrum_sim::run::{RunOptions, SessionOptions, run_safe};
use fulcrum_sim::safety::SafeWorkstation;
use fulcrum_sim::scenario::Scenario;
use fulcrum_sim::setup::Setup;

/// A script of one hand: after the grasp, the hand moves `dx_mm` along the console's x (toward
/// the other hand when the two are of opposite sign), and holds there.
fn sideways(name: &str, dx_mm: f64) -> Scenario {
    let text = format!(
        r#"
[scenario]
name = "{name}"
description = "a hand moving {dx_mm} mm sideways"

[[phases]]
name = "grasp"
what = "close the jaws"
duration = 0.3
position_mm = [0.0, 0.0, 0.0]
rotation_deg = [0.0, 0.0, 0.0]
grip = 1.0

[[phases]]
name = "across"
what = "toward the other instrument"
duration = 1.5
position_mm = [{dx_mm}, 0.0, 0.0]
rotation_deg = [0.0, 0.0, 0.0]
grip = 1.0

[[phases]]
name = "hold"
what = "push on"
duration = 1.0
position_mm = [{dx_mm}, 0.0, 0.0]
rotation_deg = [0.0, 0.0, 0.0]
grip = 1.0
"#
    );
    Scenario::from_script_str(&text, name).unwrap()
}

fn arms() -> Bimanual {
    Bimanual::new(Setup::resolve("bimanual").unwrap(), &SessionOptions::default()).unwrap()
}

/// Where the arms keep apart, a two-arm run is two one-arm runs: every number of each arm's
/// summary is the one the arm gives alone, but the real-time factor.
#[test]
fn a_two_arm_run_apart_is_two_one_arm_runs() {
    let b = arms();
    let scenarios = [Scenario::built_in("suturing").unwrap(), Scenario::built_in("suturing").unwrap()];
    let opts = RunOptions { duration: Some(2.5), seed: 3 };
    let out = bimanual::run(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}).unwrap();
    let s = &out.summary;
    assert!(s.collision_events.is_empty(), "{:?}", s.collision_events);
    assert!(
        s.min_instrument_distance_mm > b.setup.safety.warning_distance * 1e3 + 5.0,
        "{}",
        s.min_instrument_distance_mm
    );
    assert!(s.min_stage_distance_mm > s.min_instrument_distance_mm.min(100.0), "{}", s.min_stage_distance_mm);
    for (k, arm) in b.setup.arms.iter().enumerate() {
        let sw: &SafeWorkstation = &b.arms[k];
        let alone_opts = RunOptions { seed: Bimanual::arm_seed(opts.seed, k), ..opts };
        let alone = run_safe(sw, &scenarios[k], &alone_opts, None, &mut NoRecord, |_, _| {}).unwrap();
        let mut together = s.arms[&arm.name].clone();
        together.realtime_factor = alone.summary.realtime_factor;
        assert_eq!(together, alone.summary, "{}", arm.name);
        assert!(together.engaged_s > 1.5, "{}: engaged {} s", arm.name, together.engaged_s);
    }
    // The two arms are not one run twice: their noise differs.
    let (a, c) = (&s.arms["arm1"], &s.arms["arm2"]);
    assert_ne!(a.joints["theta1"].rms_error, c.joints["theta1"].rms_error);
}

/// Hands that would carry the two instruments through each other: the guard holds each arm's
/// setpoint at the warning distance, the instruments never come within the pause distance, and
/// the events name the parts.
#[test]
fn motions_that_would_collide_are_clamped_at_the_warning_distance() {
    let b = arms();
    let scenarios = [sideways("left across", 80.0), sideways("right across", -80.0)];
    let opts = RunOptions { duration: None, seed: 1 };
    let out = bimanual::run(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}).unwrap();
    let s = &out.summary;
    let sf = b.setup.safety;
    // Unguarded, each tip would move 40 mm toward the other: the 42 mm between them at home would
    // close and cross.
    assert!(!s.collision_events.is_empty());
    let first = &s.collision_events[0];
    assert_eq!((first.check, first.response), (Check::SetpointProximity, Response::Clamp), "{first:?}");
    assert!(first.what.contains("arm1") && first.what.contains("arm2"), "{}", first.what);
    assert!(first.what.contains("jaws"), "{}", first.what);
    assert!(
        s.collision_events.iter().all(|e| e.check == Check::SetpointProximity),
        "no pause: {:?}",
        s.collision_events
    );
    // Held at the warning distance, less what the measured pose trails or overshoots.
    assert!(s.min_instrument_distance_mm > sf.pause_distance * 1e3, "{}", s.min_instrument_distance_mm);
    assert!(s.min_instrument_distance_mm < sf.warning_distance * 1e3 + 2.0, "{}", s.min_instrument_distance_mm);
    for name in ["arm1", "arm2"] {
        assert!(s.proximity_clamped_cycles[name] > 500, "{name}: {:?}", s.proximity_clamped_cycles);
        let arm = &s.arms[name];
        // Still engaged and enabled: a clamp is not a pause.
        assert!(arm.engaged_s > 2.5, "{name}: {}", arm.engaged_s);
    }
    for st in &out.states {
        assert_eq!(st.safe.ws.slave.machine.state, fulcrum_control::OperatingState::Enabled);
    }
}

/// The arms of a cycle run at once on as many threads as there are arms, or on one: the same
/// run, bit for bit, where the guard works hardest (the colliding hands: ways computed, setpoints
/// held), and on more threads than arms.
#[test]
fn a_run_on_several_threads_is_the_run_on_one() {
    let b = arms();
    let scenarios = [sideways("left across", 80.0), sideways("right across", -80.0)];
    let opts = RunOptions { duration: Some(2.0), seed: 5 };
    let on =
        |threads| bimanual::run_on_threads(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}, Some(threads)).unwrap();
    let one = on(1);
    assert!(
        one.summary.proximity_clamped_cycles.values().all(|c| *c > 100),
        "{:?}",
        one.summary.proximity_clamped_cycles
    );
    for threads in [2, 3] {
        let mut many = on(threads);
        many.summary.realtime_factor = one.summary.realtime_factor;
        for (arm, summary) in &mut many.summary.arms {
            summary.realtime_factor = one.summary.arms[arm].realtime_factor;
        }
        assert_eq!(many.summary, one.summary, "{threads} threads");
        assert_eq!(many.traces, one.traces, "{threads} threads");
        // The final states, as far as they print (every field is in the Debug form).
        assert_eq!(format!("{:?}", many.states), format!("{:?}", one.states), "{threads} threads");
    }
}

/// What the setpoints do not predict (here the patient shifts and a port with it, the arms
/// engaged and near): measured within the pause distance, both arms pause, and the event names
/// the two parts.
#[test]
fn bodies_within_the_pause_distance_pause_both_arms() {
    let mut b = arms();
    let scenarios = [sideways("left across", 80.0), sideways("right across", -80.0)];
    let opts = RunOptions { duration: Some(1.5), seed: 1 };
    let out = bimanual::run(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}).unwrap();
    let mut states = out.states;
    assert!(out.summary.collision_events.iter().all(|e| e.check == Check::SetpointProximity));
    // The second port slides 6 mm toward the first.
    b.setup.arms[1].port.p.x -= 0.006;
    let mut events = vec![Vec::new(), Vec::new()];
    for _ in 0..3 {
        let inputs: Vec<_> = b
            .arms
            .iter()
            .zip(&scenarios)
            .zip(&states)
            .map(|((sw, sc), s)| fulcrum_sim::run::operator_input(&sw.ws, sc, sw.ws.time(&s.safe.ws)))
            .collect();
        b.cycle(&mut states, &inputs, &mut events);
    }
    for (k, st) in states.iter().enumerate() {
        assert_eq!(st.safe.ws.slave.machine.state, fulcrum_control::OperatingState::Paused, "arm {k}");
        let e = st.safe.events.iter().find(|e| e.check == Check::Proximity).expect("a proximity event");
        assert_eq!(e.response, Response::Pause);
        assert!(e.value < b.setup.safety.pause_distance, "{e:?}");
        assert!(e.what.contains("arm1") && e.what.contains("arm2"), "{}", e.what);
    }
}

/// The built-in two-handed scenarios run on the built-in setup with every arm engaged, each
/// hand on its own master, and the guard never acting (their motions keep the instruments
/// apart: the distances the scenarios' comments give).
#[test]
fn the_two_handed_scenarios_run_and_keep_apart() {
    let b = arms();
    let identity = nalgebra::Matrix3::identity();
    for (name, _) in fulcrum_sim::scenario::BUILT_IN_TWO_HANDED {
        let hands = Scenario::hands(name, &b.setup.arms[0].robot.master, [identity; 2]).unwrap();
        assert_eq!(hands[0].name, format!("{name} (left)"));
        assert_eq!(hands[1].name, format!("{name} (right)"));
        assert_eq!(hands[0].duration(), hands[1].duration());
        // The left master (arm1's) plays the left hand.
        assert_eq!(b.setup.arms[0].hand, fulcrum_sim::setup::HandName::Left);
        let out = bimanual::run(&b, &hands, &RunOptions { duration: None, seed: 1 }, &mut NoRecord, |_, _| {}).unwrap();
        let s = &out.summary;
        assert!(s.collision_events.is_empty(), "{name}: {:?}", s.collision_events);
        assert!(
            s.min_instrument_distance_mm > b.setup.safety.warning_distance * 1e3 + 2.0,
            "{name}: {}",
            s.min_instrument_distance_mm
        );
        for (arm, summary) in &s.arms {
            assert!(summary.engaged_s > hands[0].duration() - 0.1, "{name} {arm}: engaged {} s", summary.engaged_s);
            // The monitor may clamp a fast setpoint for a cycle (the right's suturing through the
            // second port's mapping turns the tool faster than its spike bound); nothing pauses.
            let se = summary.safety_events.as_ref().unwrap();
            assert!(
                se.iter().all(|e| e.response == Response::Clamp && e.check == Check::SetpointSpike),
                "{name} {arm}: {se:?}"
            );
        }
        // The one-arm form refuses a two-handed scenario, naming what to do.
        let e = Scenario::resolve(name, jigsaws::Hand::Right, None, &b.setup.arms[0].robot.master).unwrap_err();
        assert!(e.to_string().contains("--setup"), "{e}");
    }
}

/// A recording's two hands, mapped by one fit: one scale and one rotation for both, so that the
/// hands' relative motion is the recorded one, scaled; each hand's mean at its master's home.
#[test]
fn a_recordings_two_hands_share_one_mapping() {
    let frames: Vec<Frame> = (0..300)
        .map(|k| {
            let t = k as f64 / jigsaws::RATE_HZ;
            let arm = |x0: f64, amp: f64| ArmSample {
                p: nalgebra::Vector3::new(x0 + amp * t.sin(), 0.02 * (2.0 * t).sin(), 0.3 + 0.01 * t.cos()),
                r: fulcrum_kinematics::se3::rot_z(0.2 * t),
                v: nalgebra::Vector3::zeros(),
                w: nalgebra::Vector3::zeros(),
                gripper: 0.3 + 0.2 * (3.0 * t).sin(),
            };
            Frame { master: [arm(-0.08, 0.03), arm(0.08, 0.015)], instrument: [arm(0.0, 0.0), arm(0.0, 0.0)] }
        })
        .collect();
    let dir = std::env::temp_dir().join(format!("fulcrum-bimanual-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("two-hands.txt");
    std::fs::write(&path, jigsaws::format(&frames)).unwrap();
    let b = arms();
    let master = &b.setup.arms[0].robot.master;
    let identity = nalgebra::Matrix3::identity();
    let hands = Scenario::hands(path.to_str().unwrap(), master, [identity; 2]).unwrap();
    let maps = hands.clone().map(|h| match h.motion {
        fulcrum_sim::scenario::Motion::Replay { mapping, .. } => mapping,
        _ => panic!("a replay"),
    });
    assert_eq!((maps[0].hand, maps[1].hand), (jigsaws::Hand::Left, jigsaws::Hand::Right));
    assert_eq!(maps[0].scale, maps[1].scale);
    // The larger hand's excursion fills the reach: the left's (3 cm against 1.5 cm).
    let one = jigsaws::ReplayMapping::fit(&frames, jigsaws::Hand::Left, master, 0.05);
    let both = jigsaws::ReplayMapping::fit_hands(&frames, master, 0.05, [identity; 2]);
    assert_eq!(both[0].scale, one.scale);
    // The hands' relative displacement is the recorded one, scaled.
    let (f0, f1) = (&frames[0], &frames[150]);
    let rel = |f: &Frame| both[1].handle_pose(f).p - both[0].handle_pose(f).p;
    let recorded = (f1.master[1].p - f1.master[0].p) - (f0.master[1].p - f0.master[0].p);
    assert!(((rel(f1) - rel(f0)) - recorded * both[0].scale).norm() < 1e-12);
    // And it runs on the two arms.
    let out =
        bimanual::run(&b, &hands, &RunOptions { duration: Some(3.0), seed: 1 }, &mut NoRecord, |_, _| {}).unwrap();
    for (arm, summary) in &out.summary.arms {
        assert!(summary.engaged_s > 2.5, "{arm}: {}", summary.engaged_s);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The shared recorded trials, both hands replayed on the two arms.
#[test]
#[ignore = "needs the recorded JIGSAWS trials (FULCRUM_JIGSAWS_DIR or ../shared/data/jigsaws)"]
fn the_recorded_trials_replay_with_both_hands() {
    let b = arms();
    let identity = nalgebra::Matrix3::identity();
    for file in ["Suturing_D005.txt", "Knot_Tying_D004.txt"] {
        let path = common::recorded(file);
        let hands = Scenario::hands(path.to_str().unwrap(), &b.setup.arms[0].robot.master, [identity; 2]).unwrap();
        let out =
            bimanual::run(&b, &hands, &RunOptions { duration: Some(20.0), seed: 1 }, &mut NoRecord, |_, _| {}).unwrap();
        let s = &out.summary;
        eprintln!(
            "{file}: instruments {:.1} mm apart at the least ({}), {} guard events",
            s.min_instrument_distance_mm,
            s.closest_parts,
            s.collision_events.len()
        );
        // The recorded hands bring the instruments together (the knot's throws): the guard holds
        // them apart; where the slow joints carry them on (docs/bimanual.md), both arms pause
        // before the instruments touch.
        assert!(s.min_instrument_distance_mm > 0.0, "{file}: {}", s.min_instrument_distance_mm);
        let paused = s.collision_events.iter().any(|e| e.check == Check::Proximity);
        for (arm, summary) in &s.arms {
            assert!(summary.joints["l0"].motion_rms > 0.5, "{file} {arm}: the arm barely moved");
            if paused {
                let se = summary.safety_events.as_ref().unwrap();
                assert!(
                    se.iter()
                        .any(|e| e.check == Check::Proximity && e.what.contains("arm1") && e.what.contains("arm2")),
                    "{file} {arm}"
                );
            } else {
                assert!(summary.engaged_s > 19.0, "{file} {arm}: engaged {} s", summary.engaged_s);
                assert!(
                    s.min_instrument_distance_mm > b.setup.safety.pause_distance * 1e3,
                    "{file}: {}",
                    s.min_instrument_distance_mm
                );
            }
        }
    }
}

#[test]
fn a_setup_s_log_draws_both_arms_in_the_patient_s_frame_through_their_ports() {
    use fulcrum_sim::record::{FrameTransforms, messages};
    let b = arms();
    let sc = Scenario::built_in("suturing").unwrap();
    let opts = RunOptions { duration: Some(0.5), seed: 1 };
    let path = std::env::temp_dir().join(format!("fulcrum-bimanual-3d-{}.mcap", std::process::id()));
    let file = std::fs::File::create(&path).unwrap();
    let out = bimanual::run_logged(&b, &[sc.clone(), sc], &opts, std::io::BufWriter::new(file), |_, _| {}).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(out.summary.cycles > 400);
    for (k, arm) in b.setup.arms.iter().enumerate() {
        let topic = format!("/{}/tf", arm.name);
        let first = messages(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .find(|m| m.channel.topic == topic)
            .unwrap_or_else(|| panic!("no {topic}"));
        let tf = <FrameTransforms as prost::Message>::decode(&*first.data).unwrap();
        let fulcrum = format!("{}/fulcrum", arm.name);
        let port =
            tf.transforms.iter().find(|t| t.parent_frame_id == "patient" && t.child_frame_id == fulcrum).unwrap();
        let p = arm.port.p;
        let at = port.translation.unwrap();
        assert!((at.x - p.x).abs() < 1e-12 && (at.z - p.z).abs() < 1e-12, "arm {k}");
        assert!(
            tf.transforms
                .iter()
                .any(|t| t.parent_frame_id == "console" && t.child_frame_id == format!("{}/master_base", arm.name))
        );
        assert!(
            tf.transforms
                .iter()
                .any(|t| t.parent_frame_id == fulcrum && t.child_frame_id == format!("{}/tool", arm.name))
        );
    }
}

/// Each arm as in its own process (`fulcrum slave --setup --arm`): its guard knows the other arm
/// only by the reports of the other's slave, encoded and decoded as on the network, heard `late`
/// cycles after the cycle that made them (a network's delay), the second arm's until cycle `cut`
/// (its process killed there). Returns every arm's state and guard at the end.
fn arms_apart(
    b: &Bimanual,
    scenarios: &[Scenario; 2],
    seed: u64,
    cycles: u64,
    cut: u64,
    late: u64,
) -> (Vec<bimanual::ArmState>, Vec<bimanual::ArmGuard>) {
    use fulcrum_link::Message;
    use fulcrum_sim::remote::Reporter;
    let mut guards: Vec<bimanual::ArmGuard> =
        (0..2).map(|k| bimanual::ArmGuard::new(b.setup.clone(), k).unwrap()).collect();
    let mut states: Vec<bimanual::ArmState> = b
        .arms
        .iter()
        .enumerate()
        .map(|(k, sw)| bimanual::ArmState {
            safe: sw.initial_state(Bimanual::arm_seed(seed, k), None),
            guard: Default::default(),
        })
        .collect();
    for (sw, s) in b.arms.iter().zip(&mut states) {
        fulcrum_sim::run::power_up(&sw.ws, &mut s.safe.ws);
    }
    let mut reporters = [Reporter::default(), Reporter::default()];
    let mut events = [Vec::new(), Vec::new()];
    // The reports on their way: the cycle before which each arrives, its arm, the report.
    let mut on_the_way: std::collections::VecDeque<(u64, usize, Message)> = Default::default();
    // Each slave reports from its start, before its first cycle: what the loop's first snapshot
    // reads; then after every cycle, the state it ended with.
    for cycle in 0..=cycles {
        if cycle > 0 {
            for k in 0..2 {
                let sw = &b.arms[k];
                let t = sw.ws.time(&states[k].safe.ws);
                guards[k].prepare(&states[k], t);
                let input = fulcrum_sim::run::operator_input(&sw.ws, &scenarios[k], t);
                sw.ws.cycle_with(&guards[k].stage(sw), &mut states[k], &input, &mut events[k]);
            }
        }
        if cycle == cycles {
            break;
        }
        for k in 0..2 {
            let ws = &b.arms[k].ws;
            let t = ws.time(&states[k].safe.ws);
            let mut made = Vec::new();
            reporters[k].reports(ws, &mut states[k].safe.ws, t, &mut |_, f| {
                made.push(Message::decode(f.as_bytes()).expect("a report decodes"));
            });
            // The first reports, of the arms at rest, were heard before the arms were enabled.
            let at = if cycle == 0 { 0 } else { cycle + late };
            if k == 0 || cycle < cut {
                on_the_way.extend(made.into_iter().map(|m| (at, k, m)));
            }
        }
        while on_the_way.front().is_some_and(|(at, ..)| *at <= cycle) {
            let (_, k, m) = on_the_way.pop_front().unwrap();
            guards[1 - k].hear(k, &m);
        }
    }
    (states, guards)
}

/// An arm that knows the other only by its slave's reports (`measured_js`, `setpoint_js`) is
/// guarded as in one loop: on motions that would collide, the same clamps at the same cycles,
/// and the same joints to a part in a million of a millimetre.
#[test]
fn an_arm_in_its_own_process_is_guarded_by_the_other_s_reports_as_in_one_loop() {
    let b = arms();
    let scenarios = [sideways("left across", 80.0), sideways("right across", -80.0)];
    let opts = RunOptions { duration: None, seed: 1 };
    let one_loop = bimanual::run_on_threads(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}, Some(1)).unwrap();
    let cycles = one_loop.summary.cycles;
    let (states, guards) = arms_apart(&b, &scenarios, opts.seed, cycles, u64::MAX, 0);
    for k in 0..2 {
        let (loop_s, apart) = (&one_loop.states[k], &states[k]);
        let key = |e: &fulcrum_safety::SafetyEvent| (e.check, e.what.clone(), e.response, (e.time_s * 1e6).round());
        let (a, c): (Vec<_>, Vec<_>) =
            (loop_s.safe.events.iter().map(key).collect(), apart.safe.events.iter().map(key).collect());
        assert!(a.iter().any(|e| e.0 == Check::SetpointProximity), "the motions collide: {a:?}");
        assert_eq!(a, c, "arm {k}: the events");
        assert_eq!(loop_s.guard.clamped_cycles, apart.guard.clamped_cycles, "arm {k}");
        for j in 0..7 {
            let (x, y) = (loop_s.safe.ws.slave.measured[j], apart.safe.ws.slave.measured[j]);
            assert!((x - y).abs() < 1e-9, "arm {k} joint {j}: {x} in one loop, {y} apart");
        }
        assert!(guards[k].silent().is_none());
        let (d, parts) = guards[k].closest();
        assert!(
            (d * 1e3 - one_loop.summary.min_instrument_distance_mm).abs() < 1e-6,
            "arm {k}: {} mm ({parts}) against the loop's {} mm",
            d * 1e3,
            one_loop.summary.min_instrument_distance_mm
        );
    }
}

/// An arm whose neighbour falls silent (its slave's process killed) pauses within the link's
/// `pause_after` of its last report: the neighbour's bodies grow with the report's age, so near
/// arms are clamped and paused by that first (the event says how late the neighbour is known),
/// and past `pause_after` it is not known at all (`arm_silent`). An arm that never heard its
/// neighbour pauses as soon as it is enabled. The neighbour, which still hears, runs on.
#[test]
fn an_arm_whose_neighbour_falls_silent_pauses_within_the_link_s_bound() {
    use fulcrum_control::OperatingState;
    let b = arms();
    let scenarios = [sideways("left still", 0.0), sideways("right still", 0.0)];
    let dt = b.arms[0].ws.dt;
    let pause_after = b.arms[0].ws.link_description.pause_after;
    let cut = (2.0 / dt) as u64;
    let (states, guards) = arms_apart(&b, &scenarios, 1, (2.5 / dt) as u64, cut, 0);
    let arm1 = &states[0].safe;
    assert_eq!(arm1.ws.slave.machine.state, OperatingState::Paused);
    // Nothing before the cut; after it, a pause within the bound, every event saying why.
    let last = cut as f64 * dt;
    assert!(arm1.events.iter().all(|e| e.time_s > last), "{:?}", arm1.events);
    let pause = arm1.events.iter().find(|e| e.response == Response::Pause).expect("a pause");
    assert!(pause.time_s <= last + pause_after + 1.5 * dt, "{pause:?}");
    // (The monitor's spike check may clamp the guard's stop, a step back to the measured joints.)
    for e in arm1.events.iter().filter(|e| e.check != Check::SetpointSpike) {
        assert!(e.check == Check::ArmSilent || (e.what.contains("arm2 known") && e.what.contains("ms late")), "{e:?}");
    }
    assert_eq!(guards[0].silent().map(|(a, _)| a), Some("arm2"));
    let arm2 = &states[1].safe;
    assert_eq!(arm2.ws.slave.machine.state, OperatingState::Enabled);
    assert!(arm2.ws.slave.machine.teleop_engaged);
    assert!(arm2.events.is_empty(), "{:?}", arm2.events);
    // Never heard: paused at once, one event for the spell, the silence infinite.
    let (states, _) = arms_apart(&b, &scenarios, 1, (0.5 / dt) as u64, 0, 0);
    let arm1 = &states[0].safe;
    assert_eq!(arm1.ws.slave.machine.state, OperatingState::Paused);
    assert_eq!(arm1.events.len(), 1, "{:?}", arm1.events);
    let e = &arm1.events[0];
    assert_eq!(
        (e.check, e.what.as_str(), e.response, e.limit),
        (Check::ArmSilent, "arm2", Response::Pause, pause_after)
    );
    assert!(e.value.is_infinite() && e.time_s < 0.01, "{e:?}");
}

/// Reports that arrive late (a network's delay of a few servo periods) make the other arm's bodies
/// grow by what its setpoints can move meanwhile: on motions that would collide, the arms are
/// held apart farther than in one loop, and they still never pause.
#[test]
fn a_neighbour_heard_late_is_kept_farther_away() {
    let b = arms();
    let scenarios = [sideways("left across", 80.0), sideways("right across", -80.0)];
    let opts = RunOptions { duration: None, seed: 1 };
    let one_loop = bimanual::run_on_threads(&b, &scenarios, &opts, &mut NoRecord, |_, _| {}, Some(1)).unwrap();
    let cycles = one_loop.summary.cycles;
    let first_clamp = |events: &[fulcrum_safety::SafetyEvent]| {
        events.iter().find(|e| e.check == Check::SetpointProximity).map(|e| e.time_s).expect("a clamp")
    };
    let mut previous = one_loop.summary.min_instrument_distance_mm;
    for late in [2, 4] {
        let (states, guards) = arms_apart(&b, &scenarios, opts.seed, cycles, u64::MAX, late);
        let d = guards[0].closest().0 * 1e3;
        assert!(d > previous + 0.5, "{late} cycles late: {d} mm, against {previous} mm");
        previous = d;
        for (k, s) in states.iter().enumerate() {
            assert!(first_clamp(&s.safe.events) <= first_clamp(&one_loop.states[k].safe.events), "arm {k}");
            assert!(s.safe.events.iter().all(|e| e.response != Response::Pause), "arm {k}: {:?}", s.safe.events);
        }
    }
}

/// The guard's pause holds each arm where it is measured, the trailing hydraulic roll too: the
/// monitor takes the hold as its safe setpoint instead of rate-limiting it, as a spike, back
/// toward the setpoint the roll was trailing (which carried the recorded suturing's arms from the
/// pause's 2.9 mm on to 2.2 mm).
#[test]
fn the_guard_s_pause_holds_a_trailing_roll_where_it_is() {
    use fulcrum_control::OperatingState;
    use fulcrum_sim::workstation::Workstation;
    let b = arms();
    let id = nalgebra::Matrix3::identity();
    let hands = Scenario::hands("bimanual-knot-tying", &b.setup.arms[0].robot.master, [id; 2]).unwrap();
    let mut states: Vec<bimanual::ArmState> = b
        .arms
        .iter()
        .enumerate()
        .map(|(k, sw)| bimanual::ArmState {
            safe: sw.initial_state(Bimanual::arm_seed(1, k), None),
            guard: Default::default(),
        })
        .collect();
    for (sw, s) in b.arms.iter().zip(&mut states) {
        fulcrum_sim::run::power_up(&sw.ws, &mut s.safe.ws);
    }
    let mut events = vec![Vec::new(), Vec::new()];
    let step = |b: &Bimanual, states: &mut Vec<bimanual::ArmState>, events: &mut Vec<Vec<_>>| {
        let inputs: Vec<_> = b
            .arms
            .iter()
            .zip(&hands)
            .zip(states.iter())
            .map(|((sw, sc), s)| fulcrum_sim::run::operator_input(&sw.ws, sc, sw.ws.time(&s.safe.ws)))
            .collect();
        b.cycle(states, &inputs, events);
    };
    let lag = |s: &bimanual::ArmState| s.safe.ws.slave.setpoint[4] - s.safe.ws.slave.measured[4];
    while !(states[0].safe.ws.slave.machine.teleop_engaged && lag(&states[0]).abs() > 0.04) {
        assert!(b.arms[0].ws.time(&states[0].safe.ws) < 10.0, "the roll never trailed by 0.04 rad");
        step(&b, &mut states, &mut events);
    }
    let trailing = lag(&states[0]);
    // A pause distance beyond where the arms are: the guard pauses both at once.
    let mut near = b.clone();
    near.setup.safety.pause_distance = 0.2;
    near.setup.safety.warning_distance = 0.25;
    let at_pause = Workstation::actual(&states[0].safe.ws)[4];
    step(&near, &mut states, &mut events);
    let s = &states[0].safe;
    let measured = s.ws.slave.measured;
    assert_eq!(s.ws.slave.machine.state, OperatingState::Paused);
    let e = s.events.last().unwrap();
    assert_eq!((e.check, e.response), (Check::Proximity, Response::Pause), "{:?}", s.events);
    // Held at the joints measured in the pause's cycle, and there it stays.
    assert_eq!(s.ws.slave.setpoint[..6], measured[..6]);
    for _ in 0..300 {
        step(&near, &mut states, &mut events);
    }
    let s = &states[0].safe;
    assert_eq!(s.ws.slave.setpoint[..6], measured[..6]);
    let moved = Workstation::actual(&s.ws)[4] - at_pause;
    assert!(moved.abs() < 0.5 * trailing.abs(), "the roll ran on {moved} rad after the pause, trailing {trailing}");
}
