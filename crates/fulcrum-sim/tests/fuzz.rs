//! A fuzz of the files the program reads: robot descriptions, scenario scripts and JIGSAWS
//! recordings. Each case mutates a valid input (a number made absurd, NaN or infinite, a key
//! removed, added or of the wrong type) or generates one; the reader must never panic, and every
//! refusal must name the input: the key that was changed (or the table it is in), or the file and
//! line (`file:line:column`). By default 20,000 robot descriptions (each is built into a whole
//! plant, about 3 ms), 50,000 scenario scripts and 100,000 recordings; `FULCRUM_FUZZ_CASES=10000000
//! cargo test --release --test fuzz` runs a longer fuzz of each, and `FULCRUM_FUZZ_SEED` another
//! stream. A failing case prints its input.

use fulcrum_kinematics::RobotDescription;
use fulcrum_kinematics::description::BERKELEY_UCSF_1999;
use fulcrum_sim::Scenario;
use fulcrum_sim::jigsaws;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use toml::{Table, Value};

/// `FULCRUM_FUZZ_CASES` if set, else the reader's default.
fn cases(default: usize) -> usize {
    std::env::var("FULCRUM_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn rng(stream: u64) -> Pcg64 {
    let seed = std::env::var("FULCRUM_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(1u64);
    Pcg64::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream)
}

/// A number a typing slip or an attacker could write in place of `x`.
fn nasty(rng: &mut Pcg64, x: f64) -> f64 {
    const SPECIAL: [f64; 14] = [
        0.0,
        -0.0,
        -1.0,
        1.0,
        1e308,
        -1e308,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e-300,
        5e-324,
        1e9,
        -1e9,
        0.5,
    ];
    match rng.random_range(0..4) {
        0 => SPECIAL[rng.random_range(0..SPECIAL.len())],
        1 => x * 10f64.powf(rng.random_range(-12.0..12.0)),
        2 => -x,
        _ => x * rng.random_range(0.0..2.0),
    }
}

/// One step of a path into a TOML document.
#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Index(usize),
}

/// Every numeric leaf of a TOML value, with its path.
fn numbers(v: &Value, path: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    match v {
        Value::Float(_) | Value::Integer(_) => out.push(path.clone()),
        Value::Table(t) => {
            for (k, x) in t {
                path.push(Seg::Key(k.clone()));
                numbers(x, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(Seg::Index(i));
                numbers(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn at<'a>(v: &'a mut Value, path: &[Seg]) -> &'a mut Value {
    path.iter().fold(v, |v, s| match s {
        Seg::Key(k) => &mut v.as_table_mut().expect("a table")[k.as_str()],
        Seg::Index(i) => &mut v.as_array_mut().expect("an array")[*i],
    })
}

/// The names a refusal may use for the input changed at `path`: its keys, from the leaf up.
fn names(path: &[Seg]) -> Vec<String> {
    path.iter()
        .filter_map(|s| match s {
            Seg::Key(k) => Some(k.clone()),
            Seg::Index(_) => None,
        })
        .rev()
        .collect()
}

/// A mutation of `doc`: what it did, the names a refusal may give, and the mutated text.
fn mutate(rng: &mut Pcg64, doc: &Value, leaves: &[Vec<Seg>]) -> (String, Vec<String>, String) {
    let mut v = doc.clone();
    let path = &leaves[rng.random_range(0..leaves.len())];
    let what = rng.random_range(0..100);
    let (label, names) = if what < 80 {
        let x = at(&mut v, path);
        let old = x.as_float().or_else(|| x.as_integer().map(|i| i as f64)).unwrap_or(1.0);
        let new = nasty(rng, old);
        *x = if matches!(x, Value::Integer(_)) && new.is_finite() && new.abs() < 9e18 && rng.random_bool(0.5) {
            Value::Integer(new as i64)
        } else {
            Value::Float(new)
        };
        (format!("{path:?} = {new}"), names(path))
    } else if what < 88 {
        // A key removed (the key of the table holding the leaf, or the leaf itself).
        let cut = path.iter().rposition(|s| matches!(s, Seg::Key(_))).expect("a key");
        let Seg::Key(k) = &path[cut] else { unreachable!() };
        at(&mut v, &path[..cut]).as_table_mut().expect("a table").remove(k.as_str());
        (format!("{:?} removed", &path[..=cut]), names(&path[..=cut]))
    } else if what < 94 {
        // An unknown key beside it.
        let cut = path.iter().rposition(|s| matches!(s, Seg::Key(_))).expect("a key");
        at(&mut v, &path[..cut]).as_table_mut().expect("a table").insert("slop".into(), Value::Float(1.0));
        ("slop added".into(), vec!["slop".into()])
    } else {
        *at(&mut v, path) = if rng.random_bool(0.5) { Value::String("1.0".into()) } else { Value::Boolean(true) };
        (format!("{path:?} of the wrong type"), names(path))
    };
    (label, names, toml::to_string(&v).expect("a table serializes"))
}

fn document(text: &str) -> (Value, Vec<Vec<Seg>>) {
    let doc = Value::Table(text.parse::<Table>().expect("valid TOML"));
    let mut leaves = Vec::new();
    numbers(&doc, &mut Vec::new(), &mut leaves);
    (doc, leaves)
}

#[test]
fn robot_descriptions_never_panic_and_every_refusal_names_its_key() {
    let (doc, leaves) = document(BERKELEY_UCSF_1999);
    let mut rng = rng(1);
    let (mut refused, n) = (0, cases(20_000));
    for _ in 0..n {
        let (label, names, text) = mutate(&mut rng, &doc, &leaves);
        let result = RobotDescription::from_toml_str(&text, "fuzz.toml")
            .map_err(|e| e.to_string())
            .and_then(fulcrum_sim::checked_robot);
        if let Err(e) = result {
            refused += 1;
            assert!(names.iter().any(|k| e.contains(k.as_str())), "{label}: the refusal names none of {names:?}: {e}");
        }
    }
    eprintln!("robot descriptions: {refused} of {n} mutations refused, each naming its key");
    // Most mutations are absurd: the fuzz reaches the checks rather than passing everything.
    assert!(refused * 2 > n, "{refused} of {n}");
}

#[test]
fn scenario_scripts_never_panic_and_every_refusal_names_its_key() {
    let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
    let home = robot.master.fk(&[0.0; 6]);
    let texts: Vec<String> = fulcrum_sim::scenario::BUILT_IN.iter().map(|(_, t)| t.to_string()).collect();
    let docs: Vec<_> = texts.iter().map(|t| document(t)).collect();
    let mut rng = rng(2);
    let (mut refused, n) = (0, cases(50_000));
    for _ in 0..n {
        let (doc, leaves) = &docs[rng.random_range(0..docs.len())];
        let (label, names, text) = mutate(&mut rng, doc, leaves);
        match Scenario::from_script_str(&text, "fuzz.toml") {
            Ok(sc) => {
                // An accepted script moves the hand somewhere finite, at any time.
                let d = sc.duration();
                assert!(d.is_finite() && d > 0.0, "{label}: duration {d}");
                for t in [0.0, 0.5 * d, d] {
                    let h = sc.sample(&home, t);
                    assert!(h.pose.p.iter().chain(h.velocity.iter()).all(|x| x.is_finite()), "{label}: at {t} s");
                }
            }
            Err(e) => {
                refused += 1;
                let e = e.to_string();
                assert!(e.contains("fuzz.toml"), "{label}: the refusal does not name the file: {e}");
                assert!(names.iter().any(|k| e.contains(k.as_str())), "{label}: names none of {names:?}: {e}");
            }
        }
    }
    eprintln!("scenario scripts: {refused} of {n} mutations refused, each naming its file and key");
    assert!(refused * 4 > n, "{refused} of {n}");
}

/// A token of a recording line: usually a number, sometimes what a broken export writes.
fn token(rng: &mut Pcg64) -> String {
    const ODD: [&str; 10] = ["nan", "inf", "-inf", "1e999", "abc", "--1", "0x10", "1,5", "1.2.3", "\u{feff}1"];
    // About one line in three has a bad token: both paths of the reader are exercised.
    match rng.random_range(0..400) {
        0 => ODD[rng.random_range(0..ODD.len())].to_string(),
        1..=2 => format!("{:e}", 10f64.powf(rng.random_range(-320.0..320.0))),
        _ => format!("{:.6}", rng.random_range(-1.0..1.0)),
    }
}

#[test]
fn jigsaws_recordings_never_panic_and_every_refusal_names_file_and_line() {
    let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
    let mut rng = rng(3);
    let (mut refused, n) = (0, cases(100_000));
    for case in 0..n {
        let lines = rng.random_range(1..4);
        let mut text = String::new();
        for _ in 0..lines {
            let count = if rng.random_bool(0.8) { jigsaws::FIELDS } else { rng.random_range(0..90) };
            let line: Vec<String> = (0..count).map(|_| token(&mut rng)).collect();
            text += &line.join(if rng.random_bool(0.9) { "   " } else { "\t" });
            text.push('\n');
        }
        match jigsaws::parse(&text, "fuzz.txt") {
            Ok(frames) => {
                for f in &frames {
                    assert!(f.master.iter().chain(&f.instrument).all(|a| a.p.iter().all(|x| x.is_finite())));
                }
                // Now and then the whole replay: the mapping fitted to the frames, and the master's IK.
                if case % 500 == 0 && !frames.is_empty() {
                    let map = jigsaws::ReplayMapping::fit(&frames, jigsaws::Hand::Right, &robot.master, 0.03);
                    for (q, _) in jigsaws::replay(&frames, &map, &robot.master) {
                        assert!(q.iter().all(|x| x.is_finite()), "{text}");
                    }
                }
            }
            Err(e) => {
                refused += 1;
                let e = e.to_string();
                // `fuzz.txt:LINE:COLUMN: ...`
                let line =
                    e.strip_prefix("fuzz.txt:").and_then(|r| r.split(':').next()).and_then(|l| l.parse::<usize>().ok());
                let blank = text.trim().is_empty() && e == "fuzz.txt: no samples";
                assert!(blank || line.is_some_and(|l| l >= 1 && l <= lines), "names no file and line: {e}\n{text}");
            }
        }
    }
    eprintln!("JIGSAWS recordings: {refused} of {n} refused, each naming its file and line");
    assert!(refused > n / 10 && refused < n * 9 / 10, "{refused} of {n}");
}
