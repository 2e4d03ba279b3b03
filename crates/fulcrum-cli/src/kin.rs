//! `fulcrum kin`: the robot description and batch kinematics, one JSON object per line.

use std::io::{BufRead, Write};

use clap::Subcommand;
use fulcrum_kinematics::slave::{Branch, NewtonOptions};
use fulcrum_kinematics::{Robot, Se3, SlaveJoints, description::RIGID_TOL};
use serde::Deserialize;
use serde_json::{Value, json};

#[derive(Subcommand)]
pub enum KinCommand {
    /// Print the loaded robot description (SI units).
    Describe {
        /// One JSON document on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Master forward kinematics, eq. (42): `{"q": [6 numbers]}` -> `{"g": 4x4}` per line; joints
    /// outside the master's limits are refused with the joint, its value and its limits.
    MasterFk,
    /// Slave inverse kinematics (Lemmas 1-2): `{"g_ft": 4x4}` -> `{"joints": {...}, "branch": ...}`.
    ///
    /// Lines are a trajectory: each solution is chosen next to the previous line's (branch,
    /// singularity, angle unwrapping) unless `--independent` is given or the line carries its own
    /// `"previous": {joints}`.
    SlaveIk {
        /// Solve every line on its own.
        #[arg(long)]
        independent: bool,
    },
    /// Slave forward kinematics (eqs. (27)-(39)): `{"joints": {...}}` -> `{"g_ft", "iterations", "residual"}`.
    /// Joints outside their limits, or whose pose puts a passive joint (insertion, universal or
    /// ball joint) past its limit, are refused naming the joint, as `slave-ik` refuses the pose.
    ///
    /// Newton is warm-started from the previous line's solution (and started cold when that does
    /// not converge) unless `--cold` is given.
    SlaveFk {
        /// Start every line from the nominal pose.
        #[arg(long)]
        cold: bool,
    },
}

pub fn run(robot: &Robot, cmd: KinCommand) -> Result<(), String> {
    match cmd {
        KinCommand::Describe { json } => describe(robot, json),
        KinCommand::MasterFk => batch(|line| master_fk(robot, line)),
        KinCommand::SlaveIk { independent } => {
            let mut prev: Option<SlaveJoints> = None;
            batch(|line| {
                let (out, sol) = slave_ik(robot, line, if independent { None } else { prev.as_ref() })?;
                if !independent {
                    prev = Some(sol);
                }
                Ok(out)
            })
        }
        KinCommand::SlaveFk { cold } => {
            let mut warm: Option<[f64; 4]> = None;
            batch(|line| {
                let (out, tf) = slave_fk(robot, line, if cold { None } else { warm.as_ref() })?;
                warm = Some(tf);
                Ok(out)
            })
        }
    }
}

fn describe(robot: &Robot, json: bool) -> Result<(), String> {
    let d = &robot.description;
    if json {
        println!("{}", serde_json::to_string_pretty(d).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!("{}: {}", d.robot.name, d.robot.description);
    println!("\nmaster (eqs. (40)-(42)): h = {} m, w = {} m", d.master.h, d.master.w);
    println!("  {:<10} {:>10} {:>10}  actuated", "joint", "min", "max");
    for (i, r) in d.master.joint_limits.iter().enumerate() {
        println!(
            "  {:<10} {:>10.4} {:>10.4}  {}",
            fulcrum_kinematics::master::MASTER_JOINT_NAMES[i],
            r[0],
            r[1],
            if d.master.actuated[i] { "yes" } else { "no" }
        );
    }
    let s = &d.slave;
    println!(
        "\nslave: L = {} m, p_wy = {} m, wrist to gripper = {} m, diameter = {} m",
        s.L, s.p_wy, s.wrist_to_gripper, s.instrument_diameter
    );
    println!("  g_mf = {:?}", s.g_mf);
    println!("  s1_w = {:?}, s2_w = {:?}", s.s1_w, s.s2_w);
    println!("  p_o1_m = {:?}, p_o2_m = {:?}", s.p_o1_m, s.p_o2_m);
    println!("  {:<8} {:>10} {:>10}", "joint", "min", "max");
    for (i, r) in robot.slave.limits.iter().enumerate() {
        println!("  {:<8} {:>10.4} {:>10.4}", fulcrum_kinematics::slave::SLAVE_JOINT_NAMES[i], r[0], r[1]);
    }
    let p = &s.passive_limits;
    println!(
        "  insertion [{}, {}] m, universal joints +-{} rad, ball joints +-{} rad (about the home pose)",
        p.insertion[0], p.insertion[1], p.u_joint_max, p.ball_joint_max
    );
    Ok(())
}

/// Reads stdin line by line, answers each on its own line; a line that cannot be answered (bad
/// JSON, bad values, invalid UTF-8) gets `{"error": ...}` and the batch goes on. Blank lines are
/// skipped.
fn batch(f: impl FnMut(&str) -> Result<Value, String>) -> Result<(), String> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    batch_io(std::io::stdin().lock(), &mut out, f)?;
    out.flush().map_err(|e| e.to_string())
}

/// [`batch`] on any reader and writer.
pub fn batch_io(
    mut input: impl BufRead,
    out: &mut impl Write,
    mut f: impl FnMut(&str) -> Result<Value, String>,
) -> Result<(), String> {
    let mut buf = Vec::new();
    for n in 1.. {
        buf.clear();
        let read = input.read_until(b'\n', &mut buf).map_err(|e| format!("reading stdin line {n}: {e}"))?;
        if read == 0 {
            break;
        }
        let v = match std::str::from_utf8(&buf) {
            Ok(line) if line.trim().is_empty() => continue,
            Ok(line) => f(line.trim_end_matches(['\n', '\r'])),
            Err(e) => Err(format!("not UTF-8 text: {e}")),
        }
        .unwrap_or_else(|e| json!({ "error": format!("line {n}: {e}") }));
        writeln!(out, "{v}").map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn parse<T: for<'de> Deserialize<'de>>(line: &str) -> Result<T, String> {
    serde_json::from_str(line).map_err(|e| format!("bad input: {e}"))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MasterFkIn {
    q: [f64; 6],
}

fn master_fk(robot: &Robot, line: &str) -> Result<Value, String> {
    let input: MasterFkIn = parse(line)?;
    if let Some(i) = input.q.iter().position(|x| !x.is_finite()) {
        return Err(format!("q[{i}] is not finite"));
    }
    robot.master.check_limits(&input.q).map_err(|e| e.to_string())?;
    Ok(json!({ "g": robot.master.fk(&input.q).to_rows() }))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SlaveIkIn {
    g_ft: [[f64; 4]; 4],
    #[serde(default)]
    previous: Option<SlaveJoints>,
}

fn slave_ik(robot: &Robot, line: &str, prev: Option<&SlaveJoints>) -> Result<(Value, SlaveJoints), String> {
    let input: SlaveIkIn = parse(line)?;
    let g = Se3::from_rows(&input.g_ft, RIGID_TOL).map_err(|e| format!("g_ft is not a rigid transform: {e}"))?;
    let prev = input.previous.as_ref().or(prev);
    let sol = robot.slave.ik(&g, prev).map_err(|e| e.to_string())?;
    let branch = match sol.branch {
        Branch::Positive => "positive",
        Branch::Negative => "negative",
        Branch::Singular => "singular",
    };
    Ok((json!({ "joints": sol.joints, "branch": branch }), sol.joints))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SlaveFkIn {
    joints: SlaveJoints,
}

fn slave_fk(robot: &Robot, line: &str, warm: Option<&[f64; 4]>) -> Result<(Value, [f64; 4]), String> {
    let input: SlaveFkIn = parse(line)?;
    robot.slave.check_limits(&input.joints).map_err(|e| e.to_string())?;
    let fk = robot.slave.fk_retrying(&input.joints, warm, &NewtonOptions::default()).map_err(|e| e.to_string())?;
    // The passive joints too, with the limits IK uses: FK answers exactly the poses IK answers.
    robot.slave.check_passive(&fk.theta_f).map_err(|e| e.to_string())?;
    let tip = robot.slave.tip(&fk.g_ft);
    Ok((
        json!({ "g_ft": fk.g_ft.to_rows(), "tip": [tip.x, tip.y, tip.z], "iterations": fk.iterations, "residual": fk.residual }),
        fk.theta_f,
    ))
}

#[cfg(test)]
mod fuzz {
    //! The batch reader fed generated lines: well-formed requests with random values, malformed
    //! JSON, wrong shapes, absurd numbers and bytes that are not UTF-8. Every line gets one answer
    //! on its own line, a result with finite numbers or an error naming the line; nothing panics.
    //! 100,000 lines a command (`FULCRUM_FUZZ_CASES` for more).

    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn number(rng: &mut Pcg64) -> String {
        const ODD: [&str; 8] = ["1e400", "-1e400", "nan", "null", "\"1\"", "true", "[]", "1e-400"];
        match rng.random_range(0..30) {
            0 => ODD[rng.random_range(0..ODD.len())].to_string(),
            1 => format!("{:e}", 10f64.powf(rng.random_range(-300.0..300.0))),
            _ => format!("{}", rng.random_range(-0.6..0.6)),
        }
    }

    fn array(rng: &mut Pcg64, n: usize) -> String {
        let n = if rng.random_bool(0.9) { n } else { rng.random_range(0..8) };
        format!("[{}]", (0..n).map(|_| number(rng)).collect::<Vec<_>>().join(","))
    }

    fn joints(rng: &mut Pcg64) -> String {
        let mut keys = vec!["l0", "l1", "l2", "theta0", "theta1", "theta2"];
        if rng.random_bool(0.05) {
            keys.pop();
        }
        if rng.random_bool(0.05) {
            keys.push("slop");
        }
        // Leg lengths near their strokes, so that many lines are answered.
        let body: Vec<String> = keys
            .iter()
            .map(|k| {
                let v = if k.starts_with('l') && rng.random_bool(0.8) {
                    format!("{}", rng.random_range(0.34..0.58))
                } else {
                    number(rng)
                };
                format!("\"{k}\": {v}")
            })
            .collect();
        format!("{{{}}}", body.join(", "))
    }

    /// A request for `command` most of the time (with values near the workspace, so that many
    /// are answered), else anything.
    fn line(rng: &mut Pcg64, command: usize) -> Vec<u8> {
        let kind = if rng.random_bool(0.7) { [2, 5, 8][command] } else { rng.random_range(0..10) };
        let text = match kind {
            0 => return (0..rng.random_range(0..40)).map(|_| rng.random::<u8>()).filter(|b| *b != b'\n').collect(),
            1 => "{\"q\": [0, 0".to_string(),
            2..=4 if rng.random_bool(0.7) => {
                let q: Vec<String> = (0..6)
                    .map(|i| format!("{}", rng.random_range(-0.3..0.3) * if i == 2 { 0.1 } else { 1.0 }))
                    .collect();
                format!("{{\"q\": [{}]}}", q.join(","))
            }
            2..=4 => format!("{{\"q\": {}}}", array(rng, 6)),
            5..=7 if rng.random_bool(0.7) => {
                // A rigid pose near the home pose.
                let w = nalgebra::Vector3::new(rng.random(), rng.random(), rng.random::<f64>())
                    - nalgebra::Vector3::repeat(0.5);
                let r = if w.norm() > 1e-9 {
                    fulcrum_kinematics::se3::exp3(&w.normalize(), rng.random_range(-1.0..1.0))
                } else {
                    nalgebra::Matrix3::identity()
                };
                let p = nalgebra::Vector3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(0.05..0.3),
                );
                format!("{{\"g_ft\": {}}}", serde_json::to_string(&Se3::new(r, p).to_rows()).unwrap())
            }
            5..=7 => {
                let rows: Vec<String> = (0..4).map(|_| array(rng, 4)).collect();
                let prev =
                    if rng.random_bool(0.2) { format!(", \"previous\": {}", joints(rng)) } else { String::new() };
                format!("{{\"g_ft\": [{}]{prev}}}", rows.join(","))
            }
            _ => format!("{{\"joints\": {}}}", joints(rng)),
        };
        text.into_bytes()
    }

    #[test]
    fn every_line_gets_one_answer_and_no_line_panics() {
        let robot = Robot::berkeley_ucsf_1999();
        let n: usize = std::env::var("FULCRUM_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000);
        let mut rng = Pcg64::seed_from_u64(7);
        for command in 0..3 {
            let (mut answered, mut done) = (0, 0);
            while done < n {
                let mut input = Vec::new();
                let batch = 1000.min(n - done);
                for _ in 0..batch {
                    input.extend(line(&mut rng, command));
                    input.push(b'\n');
                }
                let mut out = Vec::new();
                let (mut prev, mut warm) = (None, None);
                batch_io(&input[..], &mut out, |l| match command {
                    0 => master_fk(&robot, l),
                    1 => slave_ik(&robot, l, prev.as_ref()).map(|(v, j)| {
                        prev = Some(j);
                        v
                    }),
                    _ => slave_fk(&robot, l, warm.as_ref()).map(|(v, tf)| {
                        warm = Some(tf);
                        v
                    }),
                })
                .unwrap();
                let lines: Vec<&[u8]> = input.split(|b| *b == b'\n').filter(|l| !l.is_empty()).collect();
                let blank = lines.iter().filter(|l| std::str::from_utf8(l).is_ok_and(|s| s.trim().is_empty())).count();
                let answers: Vec<Value> =
                    String::from_utf8(out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
                assert_eq!(answers.len(), lines.len() - blank, "one answer a line");
                for a in &answers {
                    if let Some(e) = a.get("error") {
                        assert!(e.as_str().is_some_and(|e| e.starts_with("line ")), "{a}");
                    } else {
                        answered += 1;
                        // An answer holds finite numbers only (JSON writes NaN as null).
                        assert!(!a.to_string().contains("null"), "{a}");
                    }
                }
                done += batch;
            }
            eprintln!("batch command {command}: {answered} of {n} lines answered, the rest refused by line");
            assert!(answered > n / 20, "the fuzz reaches the kinematics: {answered} of {n}");
        }
    }
}
