//! The messages' encoding, the receiver's checks and the simulated transport's impairment.

use fulcrum_control::OperatingState;
use fulcrum_kinematics::se3::{Se3, exp3};
use fulcrum_link::message::{COMMAND_LEN, FEEDBACK_LEN};
use fulcrum_link::sim::{Impairment, SimLink, SimLinkState, SimTransport};
use fulcrum_link::{DecodeError, Direction, Feedback, Frame, MasterCommand, Message, Receiver, Rejection, Transport};
use nalgebra::Vector3;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn pose(a: f64) -> Se3 {
    Se3::new(exp3(&Vector3::new(0.3, -0.5, 0.8).normalize(), a), Vector3::new(0.01 * a, -0.04, 0.15))
}

fn command(seq: u64, time: f64) -> MasterCommand {
    MasterCommand {
        seq,
        time,
        servo_cp: pose(0.7),
        grip: 0.25,
        engage: true,
        session: 77,
        request: None,
        clock_offset: 0.0,
        wave: None,
        hand_force: None,
        goal: None,
    }
}

fn feedback() -> Feedback {
    Feedback {
        seq: 9,
        time: 1.5,
        acknowledged: 8,
        state: OperatingState::Paused,
        is_homed: true,
        is_busy: false,
        teleop_engaged: false,
        engage_refusals: 3,
        measured_cp: pose(0.1),
        setpoint_cp: pose(-0.2),
        request_applied: 4,
        acknowledged_sent: 1.25,
        acknowledged_received: 1.375,
        measured_cf: [0.5, -0.25, -1.0, 0.0, 0.01, 0.0],
        wave: [0.125, -0.5, 2.0],
        tactile: std::array::from_fn(|k| 1000.0 * k as f64),
        goal_reached: true,
    }
}

#[test]
fn messages_round_trip_bit_for_bit_in_their_documented_sizes() {
    let c = MasterCommand { clock_offset: -0.25, ..command(42, 0.123) };
    let b = c.encode();
    assert_eq!(b.len(), COMMAND_LEN);
    assert_eq!(&b[..4], &[0xF1, 9, 1, 1]);
    assert_eq!(f64::from_le_bytes(b[144..152].try_into().unwrap()), -0.25);
    assert_eq!(&b[152..176], &[0; 24], "no wave but under wave variables");
    assert_eq!(u64::from_le_bytes(b[4..12].try_into().unwrap()), 42);
    assert_eq!(Message::decode(&b), Ok(Message::Command(c)));
    // A master of wave variables says so in flag bit 1, also with a zero wave.
    let w = MasterCommand { wave: Some([0.0; 3]), ..c };
    let bw = w.encode();
    assert_eq!(bw[3], 0b11);
    assert_eq!(Message::decode(&bw), Ok(Message::Command(w)));
    // Without the flag the wave's bytes are reserved: a wave there is malformed.
    let mut bad = b;
    bad[160] = 1;
    assert!(Message::decode(&bad).is_err());
    // A master of four channels sends the hand's force in the same bytes under flag bit 2; the
    // two flags together are refused.
    let h = MasterCommand { hand_force: Some([0.5, -1.25, 2.0]), ..c };
    let bh = h.encode();
    assert_eq!(bh[3], 0b101);
    assert_eq!(f64::from_le_bytes(bh[160..168].try_into().unwrap()), -1.25);
    assert_eq!(Message::decode(&bh), Ok(Message::Command(h)));
    let mut bad = bh;
    bad[3] = 0b111;
    assert_eq!(Message::decode(&bad), Err(DecodeError::Reserved(3)));
    // A supervisory master's goal: its number in the same bytes under flag bit 3, the rest zero;
    // goal 0, a goal with another channel's flag, and bytes past the number are refused.
    let g = MasterCommand { goal: Some(17), ..c };
    let bg = g.encode();
    assert_eq!(bg[3], 0b1001);
    assert_eq!(u64::from_le_bytes(bg[152..160].try_into().unwrap()), 17);
    assert_eq!(Message::decode(&bg), Ok(Message::Command(g)));
    let mut bad = b;
    bad[3] = 0b1001;
    assert_eq!(Message::decode(&bad), Err(DecodeError::Reserved(152)), "goal 0");
    for flags in [0b1011, 0b1101, 0b1_0001] {
        let mut bad = bg;
        bad[3] = flags;
        assert_eq!(Message::decode(&bad), Err(DecodeError::Reserved(3)), "flags {flags:#b}");
    }
    let mut bad = bg;
    bad[170] = 1;
    assert_eq!(Message::decode(&bad), Err(DecodeError::Reserved(160)));
    let f = feedback();
    let b = f.encode();
    assert_eq!(b.len(), FEEDBACK_LEN);
    assert_eq!((b[2], b[3], b[28], b[29]), (2, 0b1001, 2, 3), "homed, the goal reached");
    assert_eq!(f64::from_le_bytes(b[264..272].try_into().unwrap()), -1.0);
    assert_eq!(f64::from_le_bytes(b[304..312].try_into().unwrap()), -0.5);
    // The tactile array from byte 320, taxel by taxel.
    assert_eq!(f64::from_le_bytes(b[440..448].try_into().unwrap()), 15_000.0);
    assert_eq!(Message::decode(&b), Ok(Message::Feedback(f)));
}

/// The slave's four CRTK reports, a failed sensor's NaN among the joints.
fn reports() -> [Message; 4] {
    let mut position = [0.1, 0.2, 0.3, -0.4, 0.5, 0.6, 0.007];
    position[4] = f64::NAN;
    [
        Message::MeasuredJs(fulcrum_link::MeasuredJs {
            seq: 11,
            time: 2.5,
            position,
            velocity: [0.0, -1.0, 2.0, 0.5, 0.0, 1e-3, 0.0],
        }),
        Message::SetpointCp(fulcrum_link::SetpointCp { seq: 12, time: 2.5, setpoint_cp: pose(0.4) }),
        Message::OperatingState(fulcrum_link::OperatingStateReport {
            seq: 13,
            time: 2.5,
            state: OperatingState::Enabled,
            is_homed: true,
            is_busy: false,
            teleop_engaged: true,
        }),
        Message::SetpointJs(fulcrum_link::SetpointJs {
            seq: 14,
            time: 2.5,
            position: [0.11, 0.21, 0.31, -0.41, f64::NAN, 0.61, 0.0],
        }),
    ]
}

#[test]
fn the_slave_s_reports_round_trip_in_their_documented_sizes_and_a_joint_may_read_nan() {
    use fulcrum_link::message::{MEASURED_JS_LEN, OPERATING_STATE_LEN, SETPOINT_CP_LEN, SETPOINT_JS_LEN};
    let r = reports();
    for (m, len, kind) in [
        (&r[0], MEASURED_JS_LEN, 3),
        (&r[1], SETPOINT_CP_LEN, 4),
        (&r[2], OPERATING_STATE_LEN, 5),
        (&r[3], SETPOINT_JS_LEN, 6),
    ] {
        let b = m.encode();
        assert_eq!((b.len(), b[2]), (len, kind));
        let back = Message::decode(&b).unwrap();
        // NaN is not equal to itself: compare the bytes again.
        assert_eq!(back.encode(), b);
        assert_eq!((back.seq(), back.time(), back.direction()), (m.seq(), 2.5, Direction::Feedback));
    }
    let Ok(Message::MeasuredJs(js)) = Message::decode(&r[0].encode()) else { panic!() };
    assert!(js.position[4].is_nan() && js.position[5] == 0.6);
    let Ok(Message::SetpointJs(sp)) = Message::decode(&r[3].encode()) else { panic!() };
    assert!(sp.position[4].is_nan() && sp.position[5] == 0.61);
    let mut b = r[3].encode();
    b[68..76].copy_from_slice(&f64::NEG_INFINITY.to_le_bytes());
    assert_eq!(Message::decode(&b), Err(DecodeError::NonFinite(68)));
    let mut b = r[3].encode();
    b[3] = 1;
    assert_eq!(Message::decode(&b), Err(DecodeError::Reserved(3)));
    assert_eq!(r[2].encode()[3], 0b101);
    // An infinite joint reading is not one; a state code beyond FAULT is refused.
    let mut b = r[0].encode();
    b[20..28].copy_from_slice(&f64::INFINITY.to_le_bytes());
    assert_eq!(Message::decode(&b), Err(DecodeError::NonFinite(20)));
    let mut b = r[2].encode();
    b[20] = 4;
    assert_eq!(Message::decode(&b), Err(DecodeError::Reserved(20)));
    // A report is the slave's: a command receiver refuses it as the wrong kind.
    let mut rx = Receiver::default();
    assert_eq!(rx.accept(&r[2].encode(), Direction::Command, 2.5, 0.1).unwrap_err(), Rejection::Malformed);
}

#[test]
fn a_bad_frame_is_refused_with_its_reason() {
    let b = command(1, 0.0).encode();
    assert_eq!(Message::decode(&b[..10]), Err(DecodeError::Length { kind: "servo_cp", expected: 176, found: 10 }));
    let mut x = b;
    x[0] = 0;
    assert_eq!(Message::decode(&x), Err(DecodeError::Magic(0)));
    // A frame of version 1 (before the clock fields) is refused.
    let mut x = b;
    x[1] = 1;
    assert_eq!(Message::decode(&x), Err(DecodeError::Version(1)));
    let mut x = b;
    x[2] = 9;
    assert_eq!(Message::decode(&x), Err(DecodeError::Kind(9)));
    let mut x = b;
    x[3] = 16;
    assert_eq!(Message::decode(&x), Err(DecodeError::Reserved(3)));
    let mut x = b;
    x[3] = 6;
    assert_eq!(Message::decode(&x), Err(DecodeError::Reserved(3)), "a wave and a hand's force at once");
    let mut x = b;
    x[116..124].copy_from_slice(&f64::NAN.to_le_bytes());
    assert_eq!(Message::decode(&x), Err(DecodeError::NonFinite(116)));
    let mut x = b;
    x[44..52].copy_from_slice(&2.0f64.to_le_bytes());
    assert_eq!(Message::decode(&x), Err(DecodeError::NotRotation(44)));
}

#[test]
fn the_decoder_never_panics_on_a_million_arbitrary_or_corrupted_frames() {
    let mut rng = Pcg64::seed_from_u64(5);
    let valid: Vec<Vec<u8>> = [command(7, 1.0).encode().to_vec(), feedback().encode().to_vec()]
        .into_iter()
        .chain(reports().iter().map(Message::encode))
        .collect();
    let mut decoded = 0;
    for i in 0..1_000_000 {
        let bytes: Vec<u8> = if i % 2 == 0 {
            (0..rng.random_range(0..300)).map(|_| rng.random()).collect()
        } else {
            // A valid frame with a few bytes flipped, cut or extended.
            let mut b = valid[(i / 2) % valid.len()].clone();
            for _ in 0..rng.random_range(1..4) {
                let k = rng.random_range(0..b.len());
                b[k] ^= 1 << rng.random_range(0..8);
            }
            if rng.random_bool(0.1) {
                b.truncate(rng.random_range(0..b.len()));
            }
            b
        };
        if let Ok(m) = Message::decode(&bytes) {
            decoded += 1;
            // What decodes is finite and re-encodes to the same bytes.
            assert_eq!(m.encode(), bytes);
        }
    }
    // Flips in the sequence number or the time leave a valid frame: some decode.
    assert!(decoded > 10_000 && decoded < 500_000, "{decoded}");
}

proptest! {
    #[test]
    fn any_command_round_trips(seq in any::<u64>(), time in -1e9f64..1e9, a in -3.0f64..3.0, grip in 0.0f64..1.0, engage in any::<bool>(), button in 0usize..7, number in 1u64..u64::MAX) {
        use fulcrum_link::{StateCommand as B, StateRequest};
        let buttons = [B::Enable, B::Disable, B::Pause, B::Resume, B::Home, B::Unhome];
        let request = buttons.get(button).map(|&command| StateRequest { command, number });
        let c = MasterCommand { seq, time, servo_cp: pose(a), grip, engage, session: seq ^ 5, request, clock_offset: a, wave: engage.then_some([a, -a, 2.0 * a]), hand_force: (!engage).then_some([2.0 * a, a, -a]), goal: None };
        prop_assert_eq!(Message::decode(&c.encode()), Ok(Message::Command(c)));
    }
}

#[test]
fn the_receiver_drops_repeats_older_frames_stale_ones_and_the_wrong_kind_and_never_rolls_back() {
    let mut r = Receiver::default();
    let staleness = 0.1;
    let f = |seq, time| command(seq, time).encode();
    assert!(r.accept(&f(5, 1.0), Direction::Command, 1.0, staleness).is_ok());
    assert_eq!(r.accept(&f(5, 1.0), Direction::Command, 1.001, staleness), Err(Rejection::Replayed));
    assert_eq!(r.accept(&f(3, 1.0), Direction::Command, 1.002, staleness), Err(Rejection::Reordered));
    assert_eq!(r.accept(&f(6, 0.8), Direction::Command, 1.003, staleness), Err(Rejection::Stale));
    assert_eq!(r.accept(&f(7, 1.5), Direction::Command, 1.004, staleness), Err(Rejection::Stale), "from the future");
    assert_eq!(r.accept(&feedback().encode(), Direction::Command, 1.005, staleness), Err(Rejection::Malformed));
    assert_eq!(r.accept(&[0xF1, 1, 1], Direction::Command, 1.006, staleness), Err(Rejection::Malformed));
    // None of those moved the sequence: the next frame after 5 is still accepted.
    assert_eq!(r.last_seq, Some(5));
    assert!(r.accept(&f(6, 1.01), Direction::Command, 1.01, staleness).is_ok());
    assert_eq!((r.received, r.accepted), (8, 2));
    let c = r.rejected;
    assert_eq!((c.replayed, c.reordered, c.stale, c.malformed), (1, 1, 2, 2));
    assert!((r.longest_gap - 0.01).abs() < 1e-12);
    // A command is aged on the receiver's clock: its send time plus the master's measure of the
    // clocks' offset. Sent at 0.52 on a clock 0.5 s behind, it is fresh at 1.02.
    let behind = MasterCommand { clock_offset: 0.5, ..command(7, 0.52) }.encode();
    assert!(r.accept(&behind, Direction::Command, 1.02, staleness).is_ok());
    assert_eq!(r.accept(&f(8, 0.52), Direction::Command, 1.03, staleness), Err(Rejection::Stale), "without it, stale");
}

/// Sends one command a millisecond for `n` ms through `link`, receiving at every millisecond;
/// returns the transport's state and the (send time, arrival time) of every frame received.
fn traffic(link: &SimLink, n: usize, seed: u64) -> (SimLinkState, Vec<(f64, f64)>) {
    let mut state = SimLinkState::new(seed);
    let mut got = Vec::new();
    for k in 0..n + 2000 {
        let t = k as f64 * 1e-3;
        let mut tr = SimTransport { link, state: &mut state };
        if k < n {
            tr.send(Direction::Command, &Frame::new(&command(k as u64 + 1, t).encode()).unwrap(), t);
        }
        while let Some(f) = tr.receive(Direction::Command, t) {
            got.push((Message::decode(f.as_bytes()).unwrap().time(), t));
        }
    }
    (state, got)
}

#[test]
fn an_unimpaired_link_delivers_every_frame_at_once_and_in_order() {
    let (state, got) = traffic(&SimLink::default(), 1000, 1);
    assert_eq!(got.len(), 1000);
    assert!(got.iter().all(|(s, a)| s == a));
    assert_eq!(state.stats[0].delivered, 1000);
}

#[test]
fn impairment_statistics_match_their_settings_and_repeat_with_the_seed() {
    let imp = Impairment { delay: 0.05, jitter: 0.01, loss: 0.1, reorder: 0.05, reorder_by: 0.005, duplicate: 0.02 };
    let link = SimLink { command: imp, feedback: Impairment::default() };
    let n = 20_000;
    let (state, got) = traffic(&link, n, 3);
    let st = state.stats[0];
    let frac = |x: u64| x as f64 / n as f64;
    assert!((frac(st.lost) - 0.1).abs() < 0.01, "loss {}", frac(st.lost));
    assert!((frac(st.duplicated) - 0.02 * 0.9).abs() < 0.005, "duplication {}", frac(st.duplicated));
    assert!((frac(st.reordered) - 0.05 * 0.9).abs() < 0.006, "reordering {}", frac(st.reordered));
    assert_eq!(st.delivered, st.sent - st.lost + st.duplicated);
    // The delay: 50 ms plus a uniform 0-10 ms (plus 5 ms for the held-back frames), received at
    // the next millisecond.
    let delays: Vec<f64> = got.iter().map(|(s, a)| a - s).collect();
    let mean = delays.iter().sum::<f64>() / delays.len() as f64;
    assert!(
        delays.iter().all(|d| *d >= 0.05 - 1e-12 && *d <= 0.0651),
        "{:?}",
        delays.iter().cloned().fold(0.0, f64::max)
    );
    assert!((mean - (0.05 + 0.005 + 0.0005 + 0.045 * 0.005)).abs() < 0.0008, "mean delay {mean}");
    // Frames overtake each other: some arrive after a later one.
    let out_of_order = got.windows(2).filter(|w| w[1].0 < w[0].0).count();
    assert!(out_of_order > 100, "{out_of_order}");
    // The same seed gives the same traffic; another seed another.
    assert_eq!(traffic(&link, n, 3).1, got);
    assert_ne!(traffic(&link, n, 4).1, got);
}

#[test]
fn a_new_session_starts_only_while_allowed_and_a_retired_one_never_returns() {
    let mut r = Receiver::default();
    let f = |session, seq, time| MasterCommand { session, ..command(seq, time) }.encode();
    let st = 0.1;
    r.new_session_allowed = true;
    for k in 1..=3 {
        assert!(r.accept(&f(1, k, 0.0), Direction::Command, 0.0, st).is_ok());
    }
    // The master restarts (session 2, its sequence from 1) while teleoperation is engaged.
    r.new_session_allowed = false;
    assert_eq!(r.accept(&f(2, 1, 0.0), Direction::Command, 0.0, st), Err(Rejection::Session));
    assert_eq!(r.last_seq, Some(3));
    // Disengaged: the new session starts, its sequence from 1.
    r.new_session_allowed = true;
    assert!(r.accept(&f(2, 1, 0.0), Direction::Command, 0.0, st).is_ok());
    assert_eq!((r.session, r.retired, r.last_seq), (Some(2), Some(1), Some(1)));
    // The old session's frames, late or replayed, never switch it back.
    assert_eq!(r.accept(&f(1, 4, 0.0), Direction::Command, 0.0, st), Err(Rejection::Session));
    assert_eq!(r.accept(&f(2, 1, 0.0), Direction::Command, 0.0, st), Err(Rejection::Replayed));
    assert!(r.accept(&f(2, 2, 0.0), Direction::Command, 0.0, st).is_ok());
    assert_eq!(r.rejected.session, 2);
}

/// One exchange between clocks `theta` apart (slave less master): the command leaves at `t1`
/// (master clock), takes `d1` to arrive, is held `hold`, and the feedback takes `d2` back.
fn exchange(c: &mut fulcrum_link::clock::ClockSync, theta: f64, t1: f64, d1: f64, hold: f64, d2: f64) {
    let t2 = t1 + d1 + theta;
    let t3 = t2 + hold;
    let t4 = t3 + d2 - theta;
    c.sample(t1, t2, t3, t4);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]
    /// Whatever the delays, the bounds hold the true offset and the estimate is within the
    /// fastest exchange's delays (its round trip less the slave's hold) of it.
    #[test]
    fn the_measured_offset_is_within_the_fastest_exchange_of_the_truth(
        theta in -100.0f64..100.0,
        delays in proptest::collection::vec((0.0f64..0.05, 0.0f64..0.002, 0.0f64..0.05), 1..200),
    ) {
        let mut c = fulcrum_link::clock::ClockSync::default();
        let mut t1 = 1.0e9;
        let mut fastest = f64::INFINITY;
        for &(d1, hold, d2) in &delays {
            exchange(&mut c, theta, t1, d1, hold, d2);
            fastest = fastest.min(d1 + d2);
            t1 += 1e-3;
        }
        let (lo, hi) = c.bounds().expect("an exchange was measured");
        // The arithmetic of times near 1e9 s rounds to about 1e-7 s.
        prop_assert!(lo <= theta + 1e-6 && theta - 1e-6 <= hi, "{theta} outside [{lo}, {hi}]");
        prop_assert!((c.offset() - theta).abs() <= fastest + 1e-6, "{} for {theta}, fastest {fastest}", c.offset());
    }
}

#[test]
fn one_clock_measures_no_offset_and_drift_is_followed() {
    use fulcrum_link::clock::ClockSync;
    // One clock (one machine, or the in-process link): exactly zero, so nothing is corrected.
    let mut c = ClockSync::default();
    assert_eq!(c.offset(), 0.0, "before any exchange");
    let mut rng = Pcg64::seed_from_u64(3);
    for k in 0..5000 {
        exchange(
            &mut c,
            0.0,
            10.0 + 1e-3 * f64::from(k),
            rng.random_range(0.0..0.01),
            5e-4,
            rng.random_range(0.0..0.01),
        );
    }
    assert_eq!(c.offset(), 0.0);
    assert_eq!(c.samples, 5000);
    // Not an exchange: the feedback before the command, or not finite.
    let before = c;
    c.sample(5.0, 5.1, 5.2, 4.0);
    c.sample(f64::NAN, 5.1, 5.2, 6.0);
    assert_eq!(c, before);
    // Clocks 2 s apart that drift 100 ppm for 100 s: the estimate follows within the window's
    // drift (two windows of 10 s, 2 ms) and the exchanges' delays (1 ms here).
    let mut c = ClockSync::default();
    for k in 0..100_000 {
        let t1 = 1.0e6 + 1e-3 * f64::from(k);
        let theta = 2.0 + 1e-4 * (t1 - 1.0e6);
        exchange(&mut c, theta, t1, 5e-4, 2e-4, 5e-4);
        if k % 1000 == 999 {
            let err = (c.offset() - theta).abs();
            assert!(err <= 3.1e-3, "at {k}: offset {} for {theta}", c.offset());
        }
    }
}
