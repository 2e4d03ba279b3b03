//! The two sides as two real processes (`fulcrum slave`, `fulcrum master`) over a real Zenoh
//! session on loopback, with a third process (this test) on the network where an attack needs
//! one.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

/// The tests of this file one at a time: each runs real-time processes whose timing the others
/// would disturb on a small machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// A folder of its own for a test, with a pairing secret in it.
struct Dir(PathBuf);

impl Dir {
    fn new(name: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "fulcrum-remote-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args(["link", "pair", "--out"])
            .arg(d.join("secret"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        Self(d)
    }

    fn secret(&self) -> PathBuf {
        self.0.join("secret")
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A free TCP port on loopback.
fn port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A running side, its standard error read line by line as it comes.
struct Side {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

fn start(args: &[&str], secret: &Path) -> Side {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(args)
        .arg("--secret")
        .arg(secret)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    Side { child, lines, seen: Vec::new() }
}

impl Side {
    /// Waits for a line of standard error containing `text`.
    fn wait_for(&mut self, text: &str, within: Duration) {
        let end = Instant::now() + within;
        while !self.seen.iter().any(|l| l.contains(text)) {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => self.seen.push(l),
                Err(_) => panic!("no `{text}` within {within:?}; saw {:?}", self.seen),
            }
        }
    }

    fn signal(&self, s: Signal) {
        kill(Pid::from_raw(self.child.id() as i32), s).unwrap();
    }

    /// Its JSON report, once it has ended, and every line of its standard error.
    fn report(mut self) -> (Value, Vec<String>) {
        let mut out = String::new();
        std::io::Read::read_to_string(self.child.stdout.as_mut().unwrap(), &mut out).unwrap();
        let status = self.child.wait().unwrap();
        // The reader thread ends with the process's standard error.
        self.seen.extend(self.lines.iter());
        assert!(status.success(), "{status}: {:?}", self.seen);
        (serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out:?}")), self.seen)
    }
}

fn slave(endpoint: &str, dir: &Dir, extra: &[&str]) -> Side {
    let mut args = vec!["slave", "--listen", endpoint];
    args.extend_from_slice(extra);
    let mut s = start(&args, &dir.secret());
    s.wait_for("waiting for the master", Duration::from_secs(20));
    s
}

fn master(endpoint: &str, dir: &Dir, extra: &[&str]) -> Side {
    let mut args = vec!["master", "--connect", endpoint];
    args.extend_from_slice(extra);
    start(&args, &dir.secret())
}

fn n(v: &Value, path: &str) -> f64 {
    path.split('.').fold(v, |v, k| &v[k]).as_f64().unwrap_or_else(|| panic!("{path} in {v}"))
}

/// The slave received the `sent` commands but for a few: the link drops a frame Zenoh cannot
/// send at once rather than queue it behind newer ones (congestion control `Drop`), so a loaded
/// machine may lose some, and none arrived that was not sent.
fn arrived(sent: f64, slave_report: &Value) {
    let lost = sent - n(slave_report, "commands.received");
    assert!((0.0..=0.005 * sent).contains(&lost), "{lost} of {sent} commands lost: {slave_report}");
}

#[test]
fn commands_and_feedback_flow_and_the_master_shows_the_slave_s_state() {
    let _one = one_at_a_time();
    let dir = Dir::new("flow");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let log = dir.0.join("slave.mcap");
    let s = slave(&ep, &dir, &["--duration", "6", "--log", log.to_str().unwrap()]);
    let mut m = master(&ep, &dir, &["--duration", "4"]);
    m.wait_for("slave Enabled, homed, teleoperation engaged", Duration::from_secs(10));
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    // The master sent a command every cycle and heard the slave's feedback as often.
    let cycles = n(&mr, "cycles");
    assert!(cycles >= 3900.0, "{mr}");
    assert_eq!(n(&mr, "sent"), cycles);
    assert!(n(&mr, "feedback_received") >= 0.95 * cycles, "{mr}");
    assert_eq!(mr["state"], "ENABLED");
    assert!(n(&mr, "round_trip_ms.p50") < 5.0, "{mr}");
    // One machine, one clock: the exchanges prove no offset, and none is corrected for.
    assert_eq!(n(&mr, "clock.offset_ms"), 0.0, "{mr}");
    assert!(n(&mr, "clock.samples") >= 0.9 * cycles, "{mr}");
    // The commands arrived, and every one the slave received was authentic, in order and fresh.
    arrived(n(&mr, "sent"), &sr);
    assert_eq!(n(&sr, "commands.accepted"), n(&sr, "commands.received"), "{sr}");
    // The master left: the clutch released, then the link fell silent, paused and faulted. (A
    // loaded machine can hold a process back past the pause bound once more on the way.)
    assert!((1.0..=2.0).contains(&n(&sr, "link.pauses")), "{sr}");
    assert_eq!(n(&sr, "link.faults"), 1.0, "{sr}");
    assert_eq!(sr["state"], "FAULT");
    assert!(n(&sr, "max_tip_motion_while_disengaged_mm") < 1.0, "{sr}");
    // The log's writer thread kept up, or the report counts what it dropped: a cycle's joint
    // state is in the log unless its batch was dropped.
    let bytes = std::fs::read(&log).unwrap();
    assert!(fulcrum_sim::record::is_complete(&bytes));
    let logged = fulcrum_sim::record::read_topics(&bytes).unwrap()["/slave/measured_js"].log_time.len() as f64;
    let dropped = n(&sr, "log_dropped_messages");
    if dropped == 0.0 {
        assert_eq!(logged, n(&sr, "cycles"), "{sr}");
    } else {
        assert!(logged < n(&sr, "cycles"), "{sr}");
    }
}

#[test]
fn wave_variables_cross_between_the_two_processes_and_move_the_slave() {
    let _one = one_at_a_time();
    let dir = Dir::new("wave");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "5", "--architecture", "wave"]);
    let mut m = master(&ep, &dir, &["--duration", "3", "--architecture", "wave"]);
    m.wait_for("slave Enabled, homed, teleoperation engaged", Duration::from_secs(10));
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    assert_eq!(mr["state"], "ENABLED");
    arrived(n(&mr, "sent"), &sr);
    assert_eq!(n(&sr, "commands.accepted"), n(&sr, "commands.received"), "{sr}");
    // Under wave variables the slave moves only by the waves the commands carry: it moved.
    assert!(n(&sr, "max_setpoint_step_mm") > 0.005, "{sr}");
    assert_eq!(n(&mr, "engage_refusals"), 0.0, "{mr}");
    // A master of wave variables and a slave of another architecture: the slave refuses to
    // engage and says why; the master hears of the refusal.
    let s = slave(&ep, &dir, &["--duration", "4", "--architecture", "pf"]);
    let mut m = master(&ep, &dir, &["--duration", "2", "--architecture", "wave"]);
    m.wait_for("the slave refused to engage", Duration::from_secs(10));
    let (mr, _) = m.report();
    let (_, lines) = s.report();
    assert!(mr["teleop_engaged"] == false && n(&mr, "engage_refusals") >= 1.0, "{mr}");
    assert!(
        lines.iter().any(|l| l.contains("engagement refused") && l.contains("the master runs wave variables")),
        "{lines:?}"
    );
    // A name that is not an architecture is refused by name.
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["slave", "--listen", &ep, "--architecture", "telepathy", "--secret"])
        .arg(dir.secret())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("telepathy"));
}

#[test]
fn a_slave_with_the_palpation_tissue_is_pressed_on_and_the_master_feels_it() {
    let _one = one_at_a_time();
    let dir = Dir::new("tissue");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "7", "--tissue", "palpation", "--architecture", "pf"]);
    let m = master(&ep, &dir, &["--duration", "4", "--scenario", "palpation", "--architecture", "pf"]);
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    assert_eq!(n(&mr, "engage_refusals"), 0.0, "{mr}");
    // The press reached the tissue through the link: the tool met the block.
    assert!(n(&sr, "max_contact_force_n") > 0.05, "{sr}");
    // And the hand felt it: position-force renders the tool's sensor, twice over.
    assert!(n(&mr, "max_hand_force_n") > 0.05, "{mr}");
    // A scenario that places no tissue is refused by name; without --tissue there is none.
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["slave", "--listen", &ep, "--tissue", "suturing", "--secret"])
        .arg(dir.secret())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--tissue suturing") && err.contains("no tissue"), "{err}");
}

#[test]
fn a_master_whose_clock_is_seconds_off_measures_the_offset_and_its_commands_are_fresh() {
    let _one = one_at_a_time();
    let dir = Dir::new("clock");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "5"]);
    // Three seconds ahead: six times the robot file's staleness bound, so every command would be
    // stale on the master's own clock.
    let mut m = master(&ep, &dir, &["--duration", "3", "--clock-offset-ms", "3000"]);
    m.wait_for("slave Enabled, homed, teleoperation engaged", Duration::from_secs(10));
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    let offset = n(&mr, "clock.offset_ms");
    let (lo, hi) = (mr["clock"]["bounds_ms"][0].as_f64().unwrap(), mr["clock"]["bounds_ms"][1].as_f64().unwrap());
    assert!(lo <= -2999.99 && -3000.01 <= hi, "the bounds hold the truth: {mr}");
    assert!((offset + 3000.0).abs() <= n(&mr, "round_trip_ms.p50"), "within a round trip: {mr}");
    // Only the commands sent before the first exchange came back were stale.
    let stale = n(&sr, "commands.rejected.stale");
    assert!((1.0..=50.0).contains(&stale), "{sr}");
    assert!(n(&sr, "commands.accepted") >= 0.95 * n(&sr, "commands.received"), "{sr}");
}

/// `fulcrum link echo` on one of the arm's key expressions: its JSON lines and its standard error.
fn echo(ep: &str, secret: &Path, extra: &[&str]) -> (Vec<Value>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["link", "echo", "--connect", ep, "--secret"])
        .arg(secret)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    (lines, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn another_tool_watches_the_slave_s_crtk_reports_with_the_secret_and_sees_nothing_without_it() {
    let _one = one_at_a_time();
    let dir = Dir::new("echo");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "10"]);
    let mut m = master(&ep, &dir, &["--duration", "8"]);
    m.wait_for("slave Enabled, homed, teleoperation engaged", Duration::from_secs(10));
    let secret = dir.secret();
    // measured_js every cycle: seven joints, numbered in order, the linear joints at their
    // lengths (m).
    let (js, _) = echo(&ep, &secret, &["--topic", "measured_js", "--count", "200"]);
    assert_eq!(js.len(), 200);
    for w in js.windows(2) {
        assert!(n(&w[1], "seq") > n(&w[0], "seq"), "{} then {}", w[0], w[1]);
        assert!(n(&w[1], "time") - n(&w[0], "time") < 0.05, "{} then {}", w[0], w[1]);
    }
    for l in &js {
        assert_eq!(l["topic"], "measured_js");
        let p: Vec<f64> = l["position"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!((p.len(), l["velocity"].as_array().unwrap().len()), (7, 7), "{l}");
        assert!(p[..3].iter().all(|x| (0.2..0.8).contains(x)), "{l}");
        assert!(n(l, "age_ms").abs() < 100.0, "{l}");
    }
    // setpoint_cp: a pose, its rotation a rotation.
    let (sp, _) = echo(&ep, &secret, &["--topic", "setpoint_cp", "--count", "20"]);
    assert_eq!(sp.len(), 20);
    for l in &sp {
        let g: Vec<Vec<f64>> = serde_json::from_value(l["setpoint_cp"].clone()).unwrap();
        assert_eq!(g[3], [0.0, 0.0, 0.0, 1.0], "{l}");
        let r = &g[..3];
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-6, "{l}");
            }
        }
    }
    // setpoint_js every cycle: the seven setpoints the servos hold, numbered in order.
    let (sj, _) = echo(&ep, &secret, &["--topic", "setpoint_js", "--count", "20"]);
    assert_eq!(sj.len(), 20);
    for w in sj.windows(2) {
        assert!(n(&w[1], "seq") > n(&w[0], "seq"), "{} then {}", w[0], w[1]);
    }
    for l in &sj {
        let p: Vec<f64> = l["position"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(p.len(), 7, "{l}");
        assert!(p[..3].iter().all(|x| (0.2..0.8).contains(x)), "{l}");
    }
    // operating_state: the slave's heartbeat, every 100 ms while nothing changes.
    let (st, _) = echo(&ep, &secret, &["--topic", "operating_state", "--duration", "1.5"]);
    assert!((10..=18).contains(&st.len()), "{} reports in 1.5 s: {st:?}", st.len());
    // Engaged, homed and enabled; a loaded machine can hold the master back past the link's
    // pause bound (50 ms) for a moment, and the slave pauses until the console resumes it: the
    // reports say so as it happens (a CI run saw it once).
    assert!(st.iter().any(|l| l["operating_state"] == "ENABLED" && l["teleop_engaged"] == true), "{st:?}");
    let live =
        |l: &Value| (l["operating_state"] == "ENABLED" || l["operating_state"] == "PAUSED") && l["is_homed"] == true;
    assert!(st.iter().all(live), "{st:?}");
    // Under another secret nothing opens: every frame is counted refused, none printed.
    let other = dir.0.join("other");
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum")).args(["link", "pair", "--out"]).arg(&other).output().unwrap();
    assert!(out.status.success());
    let (none, err) = echo(&ep, &other, &["--topic", "measured_js", "--duration", "0.5"]);
    assert!(none.is_empty(), "{none:?}");
    let refused: u64 = err
        .split("printed, ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!(refused > 100, "{err}");
    // A topic the slave does not publish is refused by name.
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["link", "echo", "--connect", &ep, "--topic", "measured_jp", "--secret"])
        .arg(&secret)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--topic measured_jp"));
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    assert_eq!(mr["state"], "ENABLED");
    assert_eq!(n(&sr, "commands.accepted"), n(&sr, "commands.received"), "{sr}");
}

#[test]
fn a_master_killed_mid_run_leaves_the_slave_holding_still_then_in_fault() {
    let _one = one_at_a_time();
    let dir = Dir::new("kill");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &[]);
    let mut m = master(&ep, &dir, &[]);
    m.wait_for("teleoperation engaged", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1500));
    m.child.kill().unwrap();
    m.child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    s.signal(Signal::SIGTERM);
    let (sr, _) = s.report();
    // Paused when the link fell silent, in FAULT a second later (a loaded machine can hold a
    // process back past the pause bound once more before).
    assert!((1.0..=2.0).contains(&n(&sr, "link.pauses")), "{sr}");
    assert_eq!(n(&sr, "link.faults"), 1.0, "{sr}");
    assert_eq!(sr["state"], "FAULT");
    // Held where it was, then unpowered: the tip moved less than a millimetre.
    assert!(n(&sr, "max_tip_motion_while_disengaged_mm") < 1.0, "{sr}");
}

#[test]
fn a_link_cut_and_restored_pauses_the_slave_and_the_console_resumes_and_re_engages() {
    let _one = one_at_a_time();
    let dir = Dir::new("cut");
    let ep = format!("tcp/127.0.0.1:{}", port());
    // Seconds to spare after the resume: on a loaded machine re-engaging (resume, release and
    // press the clutch again) took more than the 3.5 s the slave had left at 6 s.
    let s = slave(&ep, &dir, &["--duration", "8"]);
    let mut m = master(&ep, &dir, &["--duration", "10"]);
    m.wait_for("teleoperation engaged", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1000));
    // The console's computer stops sending for 0.4 s: past the pause bound, short of the fault's.
    m.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(400));
    m.signal(Signal::SIGCONT);
    m.wait_for("slave Paused", Duration::from_secs(5));
    let (sr, said) = s.report();
    // One pause for the stop (a loaded machine can hold a process back past the pause bound once
    // more, as in the flow test), and never a fault.
    assert!((1.0..=2.0).contains(&n(&sr, "link.pauses")), "{sr}");
    assert_eq!(n(&sr, "link.faults"), 0.0, "{sr}");
    assert!(n(&sr, "link.longest_gap_ms") >= 300.0, "{sr}");
    // Resumed and engaged again by its end; while off, the slave held still.
    assert_eq!(sr["state"], "ENABLED", "{sr}");
    assert!(n(&sr, "max_tip_motion_while_disengaged_mm") < 1.0, "{sr}");
    let paused = said.iter().position(|l| l.ends_with(": Paused")).expect("paused");
    assert!(said[paused..].iter().any(|l| l.ends_with("Enabled, teleoperation engaged")), "{said:?}");
    let (mr, _) = m.report();
    assert!(n(&mr, "overruns") >= 1.0, "the stop is an overrun: {mr}");
}

/// A peer on the network that is not one of the two sides: it hears the master's commands and
/// writes its own on the same key expression.
struct Attacker {
    link: fulcrum_link::net::NetLink,
    /// The frames it wrote or has already heard, by their first 25 bytes (the sealed frame's
    /// nonce): it hears its own frames too.
    known: std::collections::HashSet<Vec<u8>>,
}

impl Attacker {
    fn join(endpoint: &str) -> Self {
        use zenoh::Wait;
        let opts = fulcrum_link::net::NetOptions { connect: vec![endpoint.to_string()], ..Default::default() };
        let session = zenoh::open(fulcrum_link::net::config(&opts).unwrap()).wait().unwrap();
        let key = fulcrum_link::net::key_of("arm1", fulcrum_link::Direction::Command);
        Self { link: fulcrum_link::net::NetLink::on(session, &key, &key).unwrap(), known: Default::default() }
    }

    fn id(f: &fulcrum_link::Frame) -> Vec<u8> {
        f.as_bytes()[..25.min(f.as_bytes().len())].to_vec()
    }

    fn send(&mut self, f: &fulcrum_link::Frame) {
        self.known.insert(Self::id(f));
        self.link.send(f);
    }

    /// The next sealed frame of someone else's it heard.
    fn overheard(&mut self) -> Option<fulcrum_link::Frame> {
        while let Some(a) = self.link.try_receive() {
            let f = a.frame;
            if f.as_bytes().first() == Some(&fulcrum_link::auth::SEALED_MAGIC) && self.known.insert(Self::id(&f)) {
                return Some(f);
            }
        }
        None
    }
}

fn forged(seq: u64, time: f64) -> fulcrum_link::Frame {
    use fulcrum_kinematics::se3::Se3;
    let c = fulcrum_link::MasterCommand {
        seq,
        time,
        // Far from where the surgeon's hand is.
        servo_cp: Se3::from_translation(nalgebra::Vector3::new(0.05, -0.04, 0.2)),
        grip: 1.0,
        engage: true,
        session: 666,
        request: Some(fulcrum_link::StateRequest { command: fulcrum_link::StateCommand::Disable, number: 99 }),
        clock_offset: 0.0,
        wave: None,
        hand_force: None,
        goal: None,
    };
    fulcrum_link::Frame::new(&c.encode()).unwrap()
}

#[test]
fn attacks_from_a_third_process_never_move_the_slave() {
    let _one = one_at_a_time();
    use fulcrum_link::net::wall_clock;
    let dir = Dir::new("attack");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "9"]);
    let mut m = master(&ep, &dir, &["--duration", "11"]);
    m.wait_for("teleoperation engaged", Duration::from_secs(10));
    let mut attacker = Attacker::join(&ep);
    let theirs = fulcrum_link::auth::Key::from_bytes(&[7; 32]);
    let ours = fulcrum_link::auth::Key::load(&dir.secret()).unwrap();
    let mut captured = std::collections::VecDeque::new();
    let mut overheard = 0;
    let start = Instant::now();
    // 3 s of eavesdropping, replaying, modifying, reordering, forging and holding back.
    while start.elapsed() < Duration::from_secs(3) {
        while let Some(f) = attacker.overheard() {
            overheard += 1;
            // Replayed at once (the slave has just taken the original), and modified: a bit of
            // the ciphertext flipped (and one of the nonce, to tell it from the original).
            attacker.send(&f);
            let mut b = f.as_bytes().to_vec();
            let k = b.len() / 2;
            b[k] ^= 0x10;
            b[1] ^= 0x01;
            attacker.send(&fulcrum_link::Frame::new(&b).unwrap());
            captured.push_back(f);
        }
        // Reordered: a command from 100 captures ago.
        if captured.len() > 100 {
            let old = captured.pop_front().unwrap();
            attacker.send(&old);
        }
        // Forged under another key, and not sealed at all.
        attacker.send(&theirs.seal(&forged(u64::MAX / 2, wall_clock())));
        attacker.send(&forged(u64::MAX / 2, wall_clock()));
        // Held back: the master's next command, arriving a second late, as when an attacker
        // blocks a route and lets a command through later. On a peer link the attacker cannot
        // also stop the original, so the test makes that late command with the link's key.
        let last = captured.back().and_then(|f| ours.open(f.as_bytes()).ok());
        if let Some(Ok(fulcrum_link::Message::Command(c))) = last.map(|p| fulcrum_link::Message::decode(p.as_bytes())) {
            let late = fulcrum_link::MasterCommand { seq: c.seq + 1_000, time: c.time - 1.0, ..c };
            attacker.send(&ours.seal(&fulcrum_link::Frame::new(&late.encode()).unwrap()));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(overheard > 1000, "the attacker heard {overheard} of the master's commands");
    // A master restarted while teleoperation is engaged: its new session is refused.
    let (second, _) = master(&ep, &dir, &["--duration", "1"]).report();
    assert!(n(&second, "sent") > 900.0, "{second}");
    // A flood: 0.3 s of forged frames as fast as they go.
    let flood = Instant::now();
    while flood.elapsed() < Duration::from_millis(300) {
        attacker.link.send(&theirs.seal(&forged(u64::MAX / 2, wall_clock())));
    }
    let (sr, said) = s.report();
    let _ = m.report();
    let r = |k: &str| n(&sr, &format!("commands.rejected.{k}"));
    assert!(r("authentication") > 1000.0, "{sr}");
    assert!(r("replayed") > 100.0, "{sr}");
    assert!(r("reordered") > 100.0, "{sr}");
    assert!(r("stale") > 100.0, "{sr}");
    assert!(r("session") > 900.0, "{sr}");
    // Nothing moved the slave: no fault, no forged pose (5 cm away) taken, no forged request.
    assert_eq!(n(&sr, "link.faults"), 0.0, "{sr}");
    assert!(n(&sr, "link.pauses") <= 1.0, "a flood at worst pauses the slave: {sr}");
    assert_ne!(sr["state"], "FAULT", "{sr} {said:?}");
    assert_ne!(sr["state"], "DISABLED", "{sr} {said:?}");
    assert!(n(&sr, "max_setpoint_step_mm") < 1.0, "{sr}");
}

#[test]
fn a_secret_readable_by_others_is_refused_with_its_path() {
    let _one = one_at_a_time();
    use std::os::unix::fs::PermissionsExt;
    let dir = Dir::new("perm");
    std::fs::set_permissions(dir.secret(), std::fs::Permissions::from_mode(0o644)).unwrap();
    for side in ["slave", "master"] {
        let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
            .args([side, "--listen", "tcp/127.0.0.1:1", "--secret"])
            .arg(dir.secret())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{side}");
        assert!(err.contains(&dir.secret().display().to_string()) && err.contains("group or others"), "{side}: {err}");
    }
}

#[test]
fn impairment_on_each_side_matches_its_settings() {
    let _one = one_at_a_time();
    let dir = Dir::new("impair");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "5", "--delay-ms", "15"]);
    let (mr, _) =
        master(&ep, &dir, &["--duration", "4", "--loss", "0.1", "--duplicate", "0.1", "--delay-ms", "10"]).report();
    let (sr, _) = s.report();
    // The master's own direction: a tenth lost before it reached the network, a tenth of the
    // rest sent twice (the slave drops the second copy as a replay).
    let (cycles, sent) = (n(&mr, "cycles"), n(&mr, "sent"));
    let kept = 0.9 * 1.1;
    assert!((sent / cycles - kept).abs() < 0.04, "{sent} of {cycles}");
    arrived(sent, &sr);
    let replayed = n(&sr, "commands.rejected.replayed");
    assert!((replayed / sent - 0.1 / 1.1).abs() < 0.03, "{replayed} of {sent}");
    // Both delays in the round trip: 25 ms and up to two servo periods of waiting.
    let rtt = n(&mr, "round_trip_ms.p50");
    assert!((25.0..30.0).contains(&rtt), "{mr}");
}

/// A certificate authority and a certificate for `localhost` signed by it, written as PEM files.
fn certificates(dir: &Path) {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca = CertifiedIssuer::self_signed(ca, KeyPair::generate().unwrap()).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["localhost".to_string()]).unwrap().signed_by(&key, &ca).unwrap();
    std::fs::write(dir.join("ca.pem"), ca.pem()).unwrap();
    std::fs::write(dir.join("cert.pem"), cert.pem()).unwrap();
    std::fs::write(dir.join("key.pem"), key.serialize_pem()).unwrap();
}

#[test]
fn the_link_runs_over_zenoh_s_tls_in_quic_with_certificates_the_test_makes() {
    let _one = one_at_a_time();
    let dir = Dir::new("tls");
    certificates(&dir.0);
    let port = port();
    let file = |name: &str, endpoints: &str, tls: &str| {
        let p = dir.0.join(name);
        std::fs::write(
            &p,
            format!(
                r#"{{
  mode: "peer",
  {endpoints},
  scouting: {{ multicast: {{ enabled: false }} }},
  transport: {{
    link: {{ tls: {{ {tls} }} }},
  }},
}}"#
            ),
        )
        .unwrap();
        p
    };
    let d = dir.0.display();
    let slave_cfg = file(
        "slave.json5",
        &format!(r#"listen: {{ endpoints: ["quic/localhost:{port}"] }}"#),
        &format!(r#"listen_certificate: "{d}/cert.pem", listen_private_key: "{d}/key.pem""#),
    );
    let master_cfg = file(
        "master.json5",
        &format!(r#"connect: {{ endpoints: ["quic/localhost:{port}"] }}"#),
        &format!(r#"root_ca_certificate: "{d}/ca.pem""#),
    );
    let mut s = start(&["slave", "--duration", "6", "--link", slave_cfg.to_str().unwrap()], &dir.secret());
    s.wait_for("waiting for the master", Duration::from_secs(20));
    let mut m = start(&["master", "--duration", "3", "--link", master_cfg.to_str().unwrap()], &dir.secret());
    m.wait_for("teleoperation engaged", Duration::from_secs(10));
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    assert!(n(&mr, "feedback_received") > 2500.0, "{mr}");
    // The first commands go out while the TLS handshake is still on: Zenoh drops what has no
    // route yet, and, by the link's congestion control, what a loaded machine's late cycles
    // bunch up behind a frame still in flight (on a loaded 2-core machine, half the master's
    // cycles overran and 5-10 % of the commands were dropped). Everything that arrived was
    // authentic and in order.
    assert!(n(&sr, "commands.received") > 0.85 * n(&mr, "sent"), "{sr} {mr}");
    assert_eq!(n(&sr, "commands.accepted"), n(&sr, "commands.received"), "{sr}");
    // A `tls/` endpoint (Zenoh's TCP-TLS link, unsound: eclipse-zenoh/zenoh#2557) is refused,
    // with the way out.
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["slave", "--listen", "tls/localhost:7447", "--secret"])
        .arg(dir.secret())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("tls/") && err.contains("quic/"), "{err}");
}

#[test]
fn link_bench_measures_both_transports_each_way_and_reports_the_ratio() {
    let _one = one_at_a_time();
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["link", "bench", "--count", "300", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    for t in ["zenoh", "udp"] {
        for k in ["p50_us", "p99_us", "p999_us"] {
            assert!(n(&v, &format!("{t}.{k}")) > 0.0, "{v}");
        }
        // Nothing is lost on loopback at 1 kHz; each direction measured its 300 frames.
        assert_eq!(n(&v, &format!("{t}.lost")), 0.0, "{v}");
        assert_eq!(n(&v, &format!("{t}.commands.received")), 300.0, "{v}");
        assert_eq!(n(&v, &format!("{t}.feedback.received")), 300.0, "{v}");
    }
    let ratio = n(&v, "zenoh.p99_us") / n(&v, "udp.p99_us");
    assert!((n(&v, "p99_ratio") - ratio).abs() < 1e-9, "{v}");
}

/// An arm of a setup whose neighbour's slave is not running fails closed: its guard does not know
/// where the other arm is, so it pauses as soon as it is enabled (one `arm_silent` event for the
/// spell, however often the operator resumes) and never engages; a slave without `--setup`
/// reports no guard.
#[test]
fn an_arm_of_a_setup_that_does_not_hear_its_neighbour_pauses() {
    let _one = one_at_a_time();
    let dir = Dir::new("silent");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "4", "--setup", "bimanual", "--arm", "arm1"]);
    let m = master(&ep, &dir, &["--duration", "2.5"]);
    let (mr, _) = m.report();
    let (sr, _) = s.report();
    assert_eq!(n(&sr, "guard.events.arm_silent"), 1.0, "{sr}");
    assert_eq!(n(&sr, "guard.heard.arm2.measured_js.accepted"), 0.0, "{sr}");
    assert!(sr["guard"]["min_distance_mm"].is_null(), "{sr}");
    // The master saw it paused to its end (the slave, left alone, then lost the link).
    assert_eq!(mr["state"], "PAUSED", "{mr}");
    // Held where it was: it never moved.
    assert!(n(&sr, "max_setpoint_step_mm") < 0.05, "{sr}");
    let ep = format!("tcp/127.0.0.1:{}", port());
    let s = slave(&ep, &dir, &["--duration", "0.5"]);
    let (sr, _) = s.report();
    assert!(sr["guard"].is_null(), "{sr}");
}

/// A setup of two arms across processes: a slave per arm (`--setup bimanual --arm NAME`), each on
/// its own key expressions, the second connected to the first so that each hears the other's
/// reports for the guard between the arms, and one master process driving both hands.
#[test]
fn one_master_process_drives_the_two_arms_of_a_setup() {
    let _one = one_at_a_time();
    let dir = Dir::new("setup");
    let (ep1, ep2) = (format!("tcp/127.0.0.1:{}", port()), format!("tcp/127.0.0.1:{}", port()));
    let s1 = slave(&ep1, &dir, &["--duration", "7", "--setup", "bimanual", "--arm", "arm1"]);
    let s2 = slave(&ep2, &dir, &["--duration", "7", "--setup", "bimanual", "--arm", "arm2", "--connect", &ep1]);
    let mut m = start(
        &[
            "master",
            "--connect",
            &ep1,
            "--connect",
            &ep2,
            "--setup",
            "bimanual",
            "--scenario",
            "bimanual-knot-tying",
            "--duration",
            "3",
        ],
        &dir.secret(),
    );
    m.wait_for("master arm2: slave Enabled, homed, teleoperation engaged", Duration::from_secs(15));
    let (mr, _) = m.report();
    assert_eq!(mr["setup"], "bimanual");
    for (arm, s) in [("arm1", s1), ("arm2", s2)] {
        let r = &mr["arms"][arm];
        let cycles = n(r, "cycles");
        assert!(cycles >= 2900.0, "{arm}: {r}");
        assert_eq!(n(r, "sent"), cycles, "{arm}");
        assert_eq!(r["state"], "ENABLED", "{arm}: {r}");
        assert_eq!(n(r, "engage_refusals"), 0.0, "{arm}");
        let (sr, _) = s.report();
        // Each slave heard its own master side, and only that: what it received was sent to it,
        // sealed, in order, fresh.
        arrived(n(r, "sent"), &sr);
        assert_eq!(n(&sr, "commands.accepted"), n(&sr, "commands.received"), "{arm}: {sr}");
        assert!(n(&sr, "max_setpoint_step_mm") > 0.001, "{arm}: the arm did not move: {sr}");
        // Each slave's guard heard the other arm's two reports a cycle, authentic, in order and
        // fresh, from before the master came until the other stopped: never silent while engaged.
        let other = if arm == "arm1" { "arm2" } else { "arm1" };
        for report in ["measured_js", "setpoint_js"] {
            let h = &sr["guard"]["heard"][other][report];
            assert!(n(h, "accepted") > 0.9 * cycles, "{arm} {report}: {sr}");
            for (why, k) in h["rejected"].as_object().unwrap() {
                assert_eq!(k.as_f64(), Some(0.0), "{arm} {report}: {why} in {sr}");
            }
        }
        assert_eq!(n(&sr, "guard.events.arm_silent"), 0.0, "{arm}: {sr}");
        // The knot tying keeps the instruments apart by more than the pause distance.
        let d = n(&sr, "guard.min_distance_mm");
        assert!(d > 1.0 && d < 200.0, "{arm}: {sr}");
        assert!(sr["guard"]["closest_parts"].as_str().unwrap().contains(other), "{arm}: {sr}");
    }
    // An arm the setup does not have is refused, naming the arms; so is --robot with --setup.
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["slave", "--listen", &ep1, "--setup", "bimanual", "--arm", "arm3", "--secret"])
        .arg(dir.secret())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--arm arm3") && err.contains("arm1, arm2"), "{err}");
    let robot = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/berkeley-ucsf-1999.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_fulcrum"))
        .args(["--robot", robot, "master", "--connect", &ep1, "--setup", "bimanual", "--secret"])
        .arg(dir.secret())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("the setup names each arm's robot"), "{err}");
}
