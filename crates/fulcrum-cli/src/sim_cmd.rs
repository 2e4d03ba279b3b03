//! `fulcrum sim`: the main job. The workstation in closed loop on a scenario, measured as the paper
//! measured it (Sec. V): a summary, a report with eq. (44) beside, the Fig. 13 tracking plots and an
//! MCAP log of every servo cycle. `fulcrum plot LOG.mcap` redraws the plots from a log.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use fulcrum_control::SERVO_JOINTS;
use fulcrum_control::force_feedback::Architecture;
use fulcrum_kinematics::Robot;
use fulcrum_link::sim::{Impairment, SimLink};
use fulcrum_sim::jigsaws::{Hand, ReplayMapping};
use fulcrum_sim::metrics::Trace;
use fulcrum_sim::record;
use fulcrum_sim::record::{McapRecorder, NoRecord};
use fulcrum_sim::run::{RunOptions, SessionOptions, Summary, simulate};
use fulcrum_sim::scenario::{self, Motion, Scenario};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot;

#[derive(Clone, Copy, ValueEnum)]
pub enum HandArg {
    Left,
    Right,
}

#[derive(Args)]
pub struct SimArgs {
    /// A built-in scenario (suturing, knot-tying, palpation, needle; with --setup also the two-handed
    /// bimanual-suturing and bimanual-knot-tying), a script (.toml) or a JIGSAWS recording
    /// (.txt; with --setup, both of its hands).
    #[arg(long, default_value = scenario::DEFAULT, value_name = "NAME|FILE")]
    scenario: String,
    /// Run a setup of several arms in one patient (a built-in one, `bimanual`, or a file,
    /// `setups/*.toml`): every arm in one loop with the guard between them, a two-handed
    /// scenario's hands on their masters (a one-handed one on every master). docs/bimanual.md.
    #[arg(long, value_name = "NAME|FILE", conflicts_with_all = ["fault", "no_safety", "hand", "replay_scale", "replay_offset_mm", "replay_align_deg"])]
    setup: Option<String>,
    /// Force feedback to the master, in place of the robot file's
    /// (`control.force_feedback.architecture`): none, position-error (the slave's position error,
    /// Fig. 11), pp (position-position: the slave's pose against the master's now), pf
    /// (position-force: the tool's force sensor), tdpa (pf with the time-domain
    /// passivity observer and controller at the hand's port), wave (wave variables) or
    /// four-channel (Lawrence's: pf and pp to the master, the hand's force to the slave), or
    /// supervisory (the supervisory mode for long delays: goals to the slave, the slave's pose
    /// predicted at the console, nothing rendered). docs/teleoperation.md.
    #[arg(long, value_name = "NAME", value_parser = parse_architecture)]
    architecture: Option<Architecture>,
    /// Length of the motion (s); default: the scenario's own.
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    duration: Option<f64>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1, value_name = "N", allow_hyphen_values = true)]
    seed: u64,
    /// Output folder: summary.json, report.md, tracking.png/.svg, run.mcap.
    #[arg(long, default_value = "out/sim", value_name = "DIR")]
    out: PathBuf,
    /// Print the summary as one JSON document.
    #[arg(long)]
    json: bool,
    /// Do not write the MCAP log.
    #[arg(long)]
    no_log: bool,
    /// Run without the safety system (heartbeat watchdog, safety monitor, force limiter), as the
    /// paper's Fig. 12 was built. By default it runs, and its events go to the log
    /// (`/safety/events`) and the summary.
    #[arg(long, conflicts_with = "fault")]
    no_safety: bool,
    /// Inject a fault at a time of the run (s), e.g. `encoder_jump@6.5`. Kinds:
    /// heartbeat_loss, controller_hang, sensor_dropout, stuck_sensor, noise_burst, nan_reading,
    /// drift, redundant_disagreement, encoder_jump, actuator_runaway, actuator_saturation,
    /// hydraulic_leak, tendon_slip, command_spike, out_of_range_setpoint, link_loss, delay_spike,
    /// forged_commands, tampered_commands, replayed_commands, command_flood, roll_sensor_drift.
    /// An attack on the link (forged_commands, tampered_commands, replayed_commands,
    /// command_flood) seals the in-process link under a pairing secret drawn from --seed, as
    /// between the two processes.
    #[arg(long, value_name = "KIND@SECONDS", allow_hyphen_values = true)]
    fault: Option<String>,
    /// The link between the master side and the slave side, impaired on simulated time (both
    /// directions, deterministic from --seed).
    #[command(flatten)]
    impairment: ImpairmentArgs,
    /// Link: round-trip delay (ms), split evenly between the two directions, in place of
    /// --delay-ms (each direction's): the delay force feedback is judged against
    /// (`experiment delay-sweep`).
    #[arg(long, value_name = "MS", allow_hyphen_values = true, conflicts_with = "delay_ms")]
    round_trip_ms: Option<f64>,
    /// Replay: which hand of the recording.
    #[arg(long, value_enum, default_value = "right")]
    hand: HandArg,
    /// Replay: recorded-to-master scale (default: fitted so the motion spans the master's reach).
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    replay_scale: Option<f64>,
    /// Replay: where the recording's mean position lands, mm in the master's base frame from the
    /// handle's home position, `x,y,z` (default 0,0,0).
    #[arg(long, value_name = "X,Y,Z", value_delimiter = ',', allow_hyphen_values = true)]
    replay_offset_mm: Option<Vec<f64>>,
    /// Replay: rotation from the recording's frame to the master's base frame, X-Y-Z Euler angles
    /// in degrees (default 0,0,0: directions kept).
    #[arg(long, value_name = "A,B,C", value_delimiter = ',', allow_hyphen_values = true)]
    replay_align_deg: Option<Vec<f64>>,
}

fn scenario_for(robot: &Robot, a: &SimArgs) -> Result<Scenario, String> {
    let hand = match a.hand {
        HandArg::Left => Hand::Left,
        HandArg::Right => Hand::Right,
    };
    let mut sc = Scenario::resolve(&a.scenario, hand, None, &robot.master).map_err(|e| e.to_string())?;
    if let Motion::Replay { mapping, .. } = &sc.motion
        && (a.replay_scale.is_some() || a.replay_offset_mm.is_some() || a.replay_align_deg.is_some())
    {
        let mut m: ReplayMapping = *mapping;
        if let Some(s) = a.replay_scale {
            if !(s.is_finite() && s > 0.0) {
                return Err(format!("--replay-scale {s}: must be finite and positive"));
            }
            m.scale = s;
        }
        if let Some(o) = &a.replay_offset_mm {
            if o.len() != 3 || o.iter().any(|v| !v.is_finite()) {
                return Err(format!("--replay-offset-mm {o:?}: three finite numbers x,y,z"));
            }
            m.offset = robot.master.fk(&[0.0; 6]).p + Vector3::new(o[0], o[1], o[2]) * 1e-3;
        }
        if let Some(r) = &a.replay_align_deg {
            if r.len() != 3 || r.iter().any(|v| !v.is_finite()) {
                return Err(format!("--replay-align-deg {r:?}: three finite angles a,b,c"));
            }
            use fulcrum_kinematics::se3::{rot_x, rot_y, rot_z};
            let r_align = rot_x(r[0].to_radians()) * rot_y(r[1].to_radians()) * rot_z(r[2].to_radians());
            // Keep the first frame's orientation on the handle's home orientation.
            let home = robot.master.fk(&[0.0; 6]).r;
            m.r_tool = m.r_tool * home.transpose() * m.r_align * r_align.transpose() * home;
            m.r_align = r_align;
        }
        sc = Scenario::resolve(&a.scenario, hand, Some(m), &robot.master).map_err(|e| e.to_string())?;
    }
    Ok(sc)
}

/// A link's impairment, for experiments: the flags of `fulcrum sim` (both directions, on simulated
/// time) and of `fulcrum master` and `fulcrum slave` (each on what it sends, on the wall clock).
#[derive(Args, Clone, Debug)]
pub struct ImpairmentArgs {
    /// Link: one-way delay (ms).
    #[arg(long, value_name = "MS", default_value_t = 0.0, allow_hyphen_values = true)]
    pub delay_ms: f64,
    /// Link: extra one-way delay, uniform in [0, JITTER] (ms).
    #[arg(long, value_name = "MS", default_value_t = 0.0, allow_hyphen_values = true)]
    pub jitter_ms: f64,
    /// Link: probability that a frame is lost.
    #[arg(long, value_name = "P", default_value_t = 0.0, allow_hyphen_values = true)]
    pub loss: f64,
    /// Link: probability that a frame is held back 5 ms, so that later frames overtake it.
    #[arg(long, value_name = "P", default_value_t = 0.0, allow_hyphen_values = true)]
    pub reorder: f64,
    /// Link: probability that a frame arrives twice.
    #[arg(long, value_name = "P", default_value_t = 0.0, allow_hyphen_values = true)]
    pub duplicate: f64,
}

impl ImpairmentArgs {
    /// The impairment the flags ask for; the refusal names the flag.
    pub fn impairment(&self) -> Result<Impairment, String> {
        for (flag, v, hi) in [
            ("--delay-ms", self.delay_ms, 10_000.0),
            ("--jitter-ms", self.jitter_ms, 10_000.0),
            ("--loss", self.loss, 1.0),
            ("--reorder", self.reorder, 1.0),
            ("--duplicate", self.duplicate, 1.0),
        ] {
            if !(v >= 0.0 && v <= hi) {
                return Err(format!("{flag} {v}: must be within [0, {hi}]"));
            }
        }
        Ok(Impairment {
            delay: self.delay_ms * 1e-3,
            jitter: self.jitter_ms * 1e-3,
            loss: self.loss,
            reorder: self.reorder,
            reorder_by: fulcrum_link::sim::REORDER_BY_S,
            duplicate: self.duplicate,
        })
    }

    /// Refuses a delay that makes every frame older than the robot file's staleness bound: the
    /// receiving side would wait for a frame it never accepts. A `[link]` section that does not
    /// read is refused too: the bound cannot be checked.
    pub fn check_staleness(&self, robot: &Robot, imp: &Impairment) -> Result<(), String> {
        let d =
            fulcrum_link::LinkDescription::from_table(robot.description.link.as_ref()).map_err(|e| e.to_string())?;
        refuse_stale(
            &format!("--delay-ms {} (one way) with --jitter-ms {}", imp.delay * 1e3, self.jitter_ms),
            imp.delay + imp.jitter,
            d.staleness,
        )
    }
}

/// Refuses a link on which a frame can arrive `worst_s` old, at or past the robot file's
/// staleness bound: the receiving side would drop it. `what` names the flags that ask for it.
pub fn refuse_stale(what: &str, worst_s: f64, staleness: f64) -> Result<(), String> {
    if worst_s >= staleness {
        return Err(format!(
            "{what}: a frame can arrive {:.0} ms old, past the robot file's link.staleness of {:.0} ms, and would be dropped; raise link.staleness (and link.fault_after) in the robot file for such a link",
            worst_s * 1e3,
            staleness * 1e3
        ));
    }
    Ok(())
}

/// The in-process link the flags ask for (`--delay-ms` and the others, or `--round-trip-ms`),
/// both directions alike, checked against every robot's staleness bound.
fn sim_link(robots: &[Robot], a: &SimArgs) -> Result<SimLink, String> {
    let mut imp = a.impairment.impairment()?;
    if let Some(rt) = a.round_trip_ms {
        if !(0.0..=20_000.0).contains(&rt) {
            return Err(format!("--round-trip-ms {rt}: must be within [0, 20000]"));
        }
        imp.delay = rt * 0.5e-3;
    }
    for robot in robots {
        a.impairment.check_staleness(robot, &imp)?;
    }
    Ok(SimLink { command: imp, feedback: imp })
}

/// The checks of a run's arguments, before anything is built: the fault, the link's impairment,
/// the scenario (and a replay's mapping), the motion's length. Every refusal names the flag.
pub fn checked(
    robot: &Robot,
    a: &SimArgs,
) -> Result<(Option<fulcrum_sim::safety::Fault>, SimLink, Scenario, RunOptions), String> {
    let fault = a.fault.as_deref().map(parse_fault).transpose()?;
    let link = sim_link(std::slice::from_ref(robot), a)?;
    let sc = scenario_for(robot, a)?;
    let opts = RunOptions { duration: a.duration, seed: a.seed };
    fulcrum_sim::run::motion_duration(&sc, &opts)?;
    Ok((fault, link, sc, opts))
}

pub fn run(robot: &Robot, robot_given: bool, a: &SimArgs) -> Result<(), String> {
    if let Some(spec) = &a.setup {
        if robot_given {
            return Err(format!("--robot with --setup {spec}: the setup names each arm's robot (its arm[k].robot)"));
        }
        return run_setup(spec, a);
    }
    let (fault, link, sc, opts) = checked(robot, a)?;
    let session = SessionOptions { safety: !a.no_safety, fault, link, architecture: a.architecture };
    let ws = fulcrum_sim::run::session_workstation(robot, &session)?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let total = fulcrum_sim::run::total_cycles(&ws, &sc, &opts);
    let bar = progress_bar(total, format!("{} on {}", sc.name, robot.description.robot.name))?;
    let progress = |done: u64, _| bar.set_position(done);
    let log_path = a.out.join("run.mcap");
    let start = Instant::now();
    let out = if a.no_log {
        simulate(robot, &sc, &opts, &session, &mut NoRecord, progress)?
    } else {
        let file = File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?;
        let meta = record::sim_metadata(robot, &sc, a.seed);
        let mut rec = McapRecorder::new(BufWriter::new(file), &meta).map_err(|e| e.to_string())?;
        let out = simulate(robot, &sc, &opts, &session, &mut rec, progress)?;
        rec.finish().map_err(|e| e.to_string())?;
        out
    };
    let wall = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let summary = out.summary;
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(a.out.join("summary.json"), format!("{json}\n")).map_err(|e| e.to_string())?;
    let report = report(&summary, &sc, if a.no_log { None } else { Some(&log_path) });
    std::fs::write(a.out.join("report.md"), report).map_err(|e| e.to_string())?;
    // The summary, the report and the log are written before the plots: a plot that cannot be
    // drawn costs only itself.
    let plots = plot::png_and_svg(
        &a.out.join("tracking"),
        (1400, 1400),
        &TrackingFigure { trace: &out.trace, title: &sc.name },
    )
    .map_err(|e| format!("{e} (summary.json, report.md and the log were written to {})", a.out.display()))?;
    if let (Some(ports), Some(ff)) = (&out.trace.ports, &summary.force_feedback) {
        plot::png_and_svg(
            &a.out.join("forces"),
            (1400, 900),
            &ForceFigure { time: &out.trace.time, ports, title: &format!("{}, {}", sc.name, ff.architecture) },
        )
        .map_err(|e| format!("{e} (summary.json, report.md and the log were written to {})", a.out.display()))?;
    }
    if let Some(prediction) = &out.trace.prediction {
        plot::png_and_svg(
            &a.out.join("supervisory"),
            (1400, 1200),
            &PredictionFigure { time: &out.trace.time, prediction, title: &sc.name },
        )
        .map_err(|e| format!("{e} (summary.json, report.md and the log were written to {})", a.out.display()))?;
    }
    if a.json {
        println!("{json}");
        return Ok(());
    }
    println!("{}", table(&summary));
    println!(
        "\n{:.1} s simulated in {:.2} s (real-time factor of the loop {:.0}); {} clamped setpoints; {} events",
        summary.duration_s,
        wall,
        summary.realtime_factor,
        summary.clamped_setpoints,
        summary.events.len()
    );
    println!("wrote {}/summary.json, report.md, {}, {}", a.out.display(), plots[0].display(), plots[1].display());
    if let Some(se) = &summary.safety_events {
        println!(
            "safety: {} events{}",
            se.len(),
            se.first().map_or(String::new(), |e| format!(
                ", first: {:?} on {} at {:.3} s -> {:?}",
                e.check, e.what, e.time_s, e.response
            ))
        );
    }
    if !a.no_log {
        println!("log: {} (fulcrum plot {} redraws the plots)", log_path.display(), log_path.display());
    }
    Ok(())
}

/// The progress bar of a run.
fn progress_bar(total: u64, message: String) -> Result<ProgressBar, String> {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% simulated {pos}/{len} ms, eta {eta}")
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
    );
    bar.set_message(message);
    Ok(bar)
}

/// `fulcrum sim --setup`: every arm of the setup in one loop; a summary with each arm's one-arm
/// summary and the distances between the arms, a report and plots per arm, one log with each
/// arm's topics under its name.
fn run_setup(spec: &str, a: &SimArgs) -> Result<(), String> {
    use fulcrum_sim::bimanual;
    let setup = fulcrum_sim::setup::Setup::resolve(spec).map_err(|e| format!("--setup {spec}: {e}"))?;
    let robots: Vec<Robot> = setup.arms.iter().map(|arm| arm.robot.clone()).collect();
    let link = sim_link(&robots, a)?;
    let opts = RunOptions { duration: a.duration, seed: a.seed };
    let session = SessionOptions { safety: true, fault: None, link, architecture: a.architecture };
    // Each arm plays its master's hand of the scenario.
    let (b, scenarios) = bimanual::prepare(setup, &a.scenario, &opts, &session)?;
    let names: Vec<String> = b.setup.arms.iter().map(|arm| arm.name.clone()).collect();
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let total = b
        .arms
        .iter()
        .zip(&scenarios)
        .map(|(sw, sc)| fulcrum_sim::run::total_cycles(&sw.ws, sc, &opts))
        .max()
        .unwrap_or(0);
    let bar = progress_bar(total, format!("{} on {} ({} arms)", a.scenario, b.setup.name, names.len()))?;
    let progress = |done: u64, _| bar.set_position(done);
    let log_path = a.out.join("run.mcap");
    let start = Instant::now();
    let out = if a.no_log {
        bimanual::run(&b, &scenarios, &opts, &mut NoRecord, progress).map_err(|e| e.to_string())?
    } else {
        let file = File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?;
        bimanual::run_logged(&b, &scenarios, &opts, BufWriter::new(file), progress).map_err(|e| e.to_string())?
    };
    let wall = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let summary = &out.summary;
    let json = serde_json::to_string_pretty(summary).map_err(|e| e.to_string())?;
    std::fs::write(a.out.join("summary.json"), format!("{json}\n")).map_err(|e| e.to_string())?;
    let mut r = format!(
        "# fulcrum sim: {} on the setup {}\n\n{}\n\nSeed {} (arm k's noise seeded {} + k), {} servo cycles ({:.1} s simulated), real-time factor {:.0} for all {} arms together.\n\n## Between the arms\n\nLeast distance between the instruments' surfaces (shafts and jaws) {:.1} mm; between any two bodies where a gross stage's part is one {:.1} mm; the closest two parts: {}. The guard clamps a setpoint closing within {:.1} mm and pauses both arms within {:.1} mm, measured (`docs/bimanual.md`).\n\n",
        a.scenario,
        summary.setup,
        b.setup.description,
        summary.seed,
        summary.seed,
        summary.cycles,
        summary.duration_s,
        summary.realtime_factor,
        names.len(),
        summary.min_instrument_distance_mm,
        summary.min_stage_distance_mm,
        summary.closest_parts,
        b.setup.safety.warning_distance * 1e3,
        b.setup.safety.pause_distance * 1e3,
    );
    r += "| arm | master | scenario | clamped by the guard (cycles) |\n|---|---|---|---|\n";
    for (arm, sc) in b.setup.arms.iter().zip(&scenarios) {
        r += &format!(
            "| [{}](#{}) | {} | {} | {} |\n",
            arm.name, arm.name, arm.master, sc.name, summary.proximity_clamped_cycles[&arm.name]
        );
    }
    r += if summary.collision_events.is_empty() {
        "\nThe guard neither held a setpoint nor paused an arm.\n"
    } else {
        "\n| time (s) | check | parts | value | bound | response |\n|---|---|---|---|---|---|\n"
    };
    for e in &summary.collision_events {
        // A distance for a clamp or a pause by proximity; the silence of the other arm, in
        // seconds, for a pause because it went silent.
        let show = |x: f64| {
            if e.check == fulcrum_safety::monitor::Check::ArmSilent {
                format!("{x:.3} s")
            } else {
                format!("{:.2} mm", x * 1e3)
            }
        };
        r += &format!(
            "| {:.4} | {:?} | {} | {} | {} | {:?} |\n",
            e.time_s,
            e.check,
            e.what,
            show(e.value),
            show(e.limit),
            e.response
        );
    }
    let mut written = Vec::new();
    for (k, (arm, sc)) in b.setup.arms.iter().zip(&scenarios).enumerate() {
        let s = &summary.arms[&arm.name];
        let page = report(s, sc, None)
            .replacen("# fulcrum sim:", &format!("# {}: fulcrum sim:", arm.name), 1)
            .replace("](tracking.svg)", &format!("](tracking-{}.svg)", arm.name))
            .replace("](forces.svg)", &format!("](forces-{}.svg)", arm.name));
        r += &format!("\n<a id=\"{}\"></a>\n\n{}", arm.name, page.replace("\n## ", "\n### ").replacen("# ", "## ", 1));
        let tr = &out.traces[k];
        let title = format!("{}: {}", arm.name, sc.name);
        written.extend(
            plot::png_and_svg(
                &a.out.join(format!("tracking-{}", arm.name)),
                (1400, 1400),
                &TrackingFigure { trace: tr, title: &title },
            )
            .map_err(|e| format!("{e} (summary.json and the log were written to {})", a.out.display()))?,
        );
        if let (Some(ports), Some(ff)) = (&tr.ports, &s.force_feedback) {
            written.extend(
                plot::png_and_svg(
                    &a.out.join(format!("forces-{}", arm.name)),
                    (1400, 900),
                    &ForceFigure { time: &tr.time, ports, title: &format!("{title}, {}", ff.architecture) },
                )
                .map_err(|e| format!("{e} (summary.json and the log were written to {})", a.out.display()))?,
            );
        }
    }
    if !a.no_log {
        r += &format!("\nLog: `{}` (MCAP; each arm's topics under `/<arm>/`).\n", log_path.display());
    }
    std::fs::write(a.out.join("report.md"), r).map_err(|e| e.to_string())?;
    if a.json {
        println!("{json}");
        return Ok(());
    }
    for name in &names {
        println!("{name}:\n{}", table(&summary.arms[name]));
    }
    println!(
        "between the arms: instruments {:.1} mm apart at the least, stages {:.1} mm ({}); the guard held {} setpoints, {} events",
        summary.min_instrument_distance_mm,
        summary.min_stage_distance_mm,
        summary.closest_parts,
        summary.proximity_clamped_cycles.values().sum::<u64>(),
        summary.collision_events.len()
    );
    println!(
        "{:.1} s simulated in {:.2} s (real-time factor of the loop {:.0}, {} arms)",
        summary.duration_s,
        wall,
        summary.realtime_factor,
        names.len()
    );
    println!("wrote {}/summary.json, report.md and {} plots", a.out.display(), written.len());
    if !a.no_log {
        println!("log: {} (each arm's topics under /<arm>/)", log_path.display());
    }
    Ok(())
}

/// An architecture by name.
pub(crate) fn parse_architecture(text: &str) -> Result<Architecture, String> {
    Architecture::from_name(text).ok_or_else(|| {
        let names: Vec<&str> = Architecture::ALL.iter().map(|(n, _)| *n).collect();
        format!("`{text}`: the architectures are {}", names.join(", "))
    })
}

/// `KIND@SECONDS`.
fn parse_fault(text: &str) -> Result<fulcrum_sim::safety::Fault, String> {
    let (kind, at) = text.split_once('@').ok_or_else(|| format!("--fault {text}: expected KIND@SECONDS"))?;
    let kind: fulcrum_sim::safety::FaultKind = kind.parse().map_err(|e| format!("--fault {text}: {e}"))?;
    let at: f64 = at.parse().map_err(|_| format!("--fault {text}: `{at}` is not a time in seconds"))?;
    if !(at.is_finite() && at >= 0.0) {
        return Err(format!("--fault {text}: the time must be finite and not negative"));
    }
    Ok(fulcrum_sim::safety::Fault { kind, at })
}

/// The eq. (44) table for a person.
pub fn table(s: &Summary) -> String {
    let mut t = format!(
        "Tracking, {} on {} (Sec. V, eq. (44)), as the robot's sensors measure it; true: against the joint's true position; engaged {:.1} s\n\n  {:<8} {:>12} {:>12} {:>14} {:>14} {:>12} {:>12}\n",
        s.scenario,
        s.robot,
        s.engaged_s,
        "joint",
        "RMS error",
        "paper",
        "latency (ms)",
        "paper (ms)",
        "true RMS",
        "true (ms)"
    );
    for (name, j) in &s.joints {
        let paper = j.paper.map_or("-".into(), |p| format!("{} {}", p.rms_error, j.unit));
        let lat = j.paper.map_or("-".into(), |p| match (p.latency_ms, p.latency_below_ms) {
            (Some(l), _) => format!("{l}"),
            (None, Some(b)) => format!("< {b}"),
            _ => "-".into(),
        });
        t += &format!(
            "  {:<8} {:>8.3} {:<3} {:>12} {:>14.1} {:>14} {:>8.3} {:<3} {:>12.1}\n",
            name, j.rms_error, j.unit, paper, j.latency_ms, lat, j.true_rms_error, j.unit, j.true_latency_ms
        );
    }
    if let Some(g) = &s.gripper {
        t += &format!(
            "  {:<8} {:>8.3} {:<3} {:>12} {:>14.1} {:>14} {:>8.3} {:<3} {:>12.1}\n",
            "gripper", g.rms_error, g.unit, "-", g.latency_ms, "-", g.true_rms_error, g.unit, g.true_latency_ms
        );
    }
    t
}

fn report(s: &Summary, sc: &Scenario, log: Option<&Path>) -> String {
    let mut r = format!(
        "# fulcrum sim: {} on {}\n\n{}\n\nSeed {}, {} servo cycles ({} s simulated, {:.1} s engaged), real-time factor {:.0}.\n\n",
        sc.name, s.robot, sc.description, s.seed, s.cycles, s.duration_s, s.engaged_s, s.realtime_factor
    );
    r += "## Tracking (Sec. V, eq. (44))\n\nRMS of setpoint minus the joint as the robot's own sensors measure it (motor encoders, the analog sensors of the roll and the gripper), as the paper measured it, while teleoperation is engaged; latency is the delay that best aligns the setpoint with the motion (measured from the signals). The true columns measure the same against the joint's true position, which the sensors do not see through backlash and compliance.\n\n";
    r += "| joint | RMS error | paper | latency (ms) | paper (ms) | true RMS error | true latency (ms) | max error | RMS after aligning | RMS motion |\n|---|---|---|---|---|---|---|---|---|---|\n";
    let rows =
        s.joints.iter().map(|(n, j)| (n.to_string(), j)).chain(s.gripper.iter().map(|g| ("gripper".to_string(), g)));
    for (name, j) in rows {
        let (paper, lat) = j.paper.map_or(("-".into(), "-".into()), |p| {
            (
                format!("{} {}", p.rms_error, j.unit),
                match (p.latency_ms, p.latency_below_ms) {
                    (Some(l), _) => format!("{l}"),
                    (None, Some(b)) => format!("< {b}"),
                    _ => "-".into(),
                },
            )
        });
        r += &format!(
            "| {name} | {:.3} {} | {paper} | {:.1} | {lat} | {:.3} {} | {:.1} | {:.3} {} | {:.3} {} | {:.3} {} |\n",
            j.rms_error,
            j.unit,
            j.latency_ms,
            j.true_rms_error,
            j.unit,
            j.true_latency_ms,
            j.max_error,
            j.unit,
            j.rms_error_aligned,
            j.unit,
            j.motion_rms,
            j.unit
        );
    }
    r += &format!(
        "\nClamped setpoints (out of the slave's reach, replaced by the nearest reachable): {}.\n\n",
        s.clamped_setpoints
    );
    r += "![Tracking: commanded dashed, measured by the sensors thin, true solid](tracking.svg)\n\n";
    if let Some(ff) = &s.force_feedback {
        r += &format!(
            "## Force feedback (Fig. 11, Sec. VI-A)\n\nArchitecture `{}` (`docs/teleoperation.md`), motion scale {}, force scale {}. Largest force on the hand {:.3} N, of the tissue on the tool {:.3} N. Energy that entered the teleoperator through its two ports (the hand's weighted by motion over force scale): least {:.3e} J over the run, {:.3e} J at its end (negative: the teleoperator made energy). Through the hand's port alone (the passivity observer's): least {:.3e} J; the passivity controller's damping took out {:.3e} J.\n\n![Forces at the hand and the tool, and the port energy](forces.svg)\n\n",
            ff.architecture,
            ff.motion_scale,
            ff.force_scale,
            ff.max_hand_force_n,
            ff.max_contact_force_n,
            ff.min_port_energy_j,
            ff.port_energy_j,
            ff.min_master_port_energy_j,
            ff.passivity_dissipated_j
        );
    }
    if let Some(sv) = &s.supervisory {
        r += &format!(
            "## Supervisory mode (Sec. VI-A)\n\nThe console sent {} goals (`move_cp`); the slave moved to each on its own within its bounds, under the force limiter. The setpoint each command brought the slave to was {:.4} mm RMS ({:.4} mm at most) from where the console had predicted it; the prediction was {:.2} mm RMS ({:.2} mm at most) ahead of the pose the slave had confirmed (`docs/teleoperation.md`).\n\n![Predicted, confirmed and setpoint positions of the tool](supervisory.svg)\n\n",
            sv.goals_sent, sv.prediction_rms_mm, sv.prediction_max_mm, sv.lead_rms_mm, sv.lead_max_mm
        );
    }
    let phases = sc.phases();
    if !phases.is_empty() {
        r += "## Phases\n\n| start (s) | duration (s) | phase | what |\n|---|---|---|---|\n";
        for (n, w, t, d) in phases {
            r += &format!("| {t:.2} | {d:.2} | {n} | {w} |\n");
        }
        r += "\n(times from the start of the motion, after enabling and homing)\n\n";
    }
    if !s.safety {
        r += "## Safety\n\nThe safety system did not run (`--no-safety`: the paper's Fig. 12 as built, no watchdog, monitor or force limiter).\n\n";
    }
    if let Some(se) = &s.safety_events {
        r += &format!(
            "## Safety\n\nThe safety system ran (heartbeat watchdog, safety monitor, force limiter). Fault injected: {}.\n\n| time (s) | check | what | value | bound | response |\n|---|---|---|---|---|---|\n",
            s.fault.map_or("none".to_string(), |f| format!("{:?} at {} s", f.kind, f.at))
        );
        for e in se {
            r += &format!(
                "| {:.4} | {:?} | {} | {:.4e} | {:.4e} | {:?} |\n",
                e.time_s, e.check, e.what, e.value, e.limit, e.response
            );
        }
        r += "\n";
    }
    let l = &s.link;
    let c = l.impairment.command;
    r += &format!(
        "## Link\n\nMaster side to slave side and back through the in-process link (`docs/link.md`): one-way delay {:.1} ms, jitter {:.1} ms, loss {}, reordering {}, duplication {} each way. Commands: {} sent, {} lost, {} accepted by the slave, rejected: {} replayed, {} reordered, {} stale, {} malformed; longest gap between accepted commands {:.1} ms; the link's silence paused the slave {} times and faulted it {} times. Feedback: {} sent, {} lost.\n\n",
        c.delay * 1e3,
        c.jitter * 1e3,
        c.loss,
        c.reorder,
        c.duplicate,
        l.commands.sent,
        l.commands.lost,
        l.commands_accepted,
        l.commands_rejected.replayed,
        l.commands_rejected.reordered,
        l.commands_rejected.stale,
        l.commands_rejected.malformed,
        l.longest_gap_ms,
        l.pauses,
        l.faults,
        l.feedback.sent,
        l.feedback.lost,
    );
    r += "## Events\n\n| time (s) | event |\n|---|---|\n";
    for e in &s.events {
        r += &format!("| {:.3} | `{}` |\n", e.time_s, serde_json::to_string(&e.event).unwrap_or_default());
    }
    if let Some(l) = log {
        r += &format!("\nLog: `{}` (MCAP, JSON messages; `fulcrum plot` redraws the figure).\n", l.display());
    }
    r
}

/// Fig. 13: commanded (dashed), measured (thin) and true (solid) motion of every joint.
pub struct TrackingFigure<'a> {
    /// The trace.
    pub trace: &'a Trace,
    /// Title.
    pub title: &'a str,
}

impl plot::Figure for TrackingFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let tr = self.trace;
        let root = root
            .titled(
                &format!("Tracking: {} (commanded dashed, measured by the sensors thin green, true solid)", self.title),
                ("sans-serif", 26),
            )
            .map_err(plot::err)?;
        let panels = root.split_evenly((4, 2));
        let step = (tr.len() / 3000).max(1);
        let idx: Vec<usize> = (0..tr.len()).step_by(step).collect();
        for (k, area) in panels.iter().enumerate().take(7) {
            let (unit, f) = fulcrum_sim::metrics::unit(k);
            let sp: Vec<(f64, f64)> = idx.iter().map(|&i| (tr.time[i], tr.setpoint[i][k] * f)).collect();
            let ac: Vec<(f64, f64)> = idx.iter().map(|&i| (tr.time[i], tr.actual[i][k] * f)).collect();
            let me: Vec<(f64, f64)> = idx.iter().map(|&i| (tr.time[i], tr.measured[i][k] * f)).collect();
            let (lo, hi) =
                sp.iter().chain(&ac).chain(&me).fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p.1), h.max(p.1)));
            // No finite value at all (a sensor failed from the start): an empty panel.
            let (lo, hi) = if lo <= hi { (lo, hi) } else { (-1.0, 1.0) };
            let pad = ((hi - lo) * 0.08).max(1e-3);
            let (t0, t1) = (tr.time.first().copied().unwrap_or(0.0), tr.time.last().copied().unwrap_or(1.0).max(1e-3));
            let mut chart =
                plot::time_panel(area, format!("{} ({unit})", SERVO_JOINTS[k]), t0..t1, (lo - pad)..(hi + pad))?;
            // Values that are not finite are gaps in the lines.
            for run in plot::finite_runs(&ac) {
                chart.draw_series(LineSeries::new(run.iter().copied(), BLUE.stroke_width(2))).map_err(plot::err)?;
            }
            for run in plot::finite_runs(&me) {
                chart.draw_series(LineSeries::new(run.iter().copied(), GREEN.stroke_width(1))).map_err(plot::err)?;
            }
            for run in plot::finite_runs(&sp) {
                chart
                    .draw_series(DashedLineSeries::new(run.iter().copied(), 6, 4, RED.stroke_width(2)))
                    .map_err(plot::err)?;
            }
        }
        Ok(())
    }
}

/// Force feedback: the force on the hand (scaled back by the force scale) against the tissue's on
/// the tool, and the energy through the two ports.
pub struct ForceFigure<'a> {
    /// Time of each cycle (s).
    pub time: &'a [f64],
    /// The signals.
    pub ports: &'a fulcrum_sim::metrics::PortTrace,
    /// Title.
    pub title: &'a str,
}

impl plot::Figure for ForceFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root.titled(&format!("Force feedback: {}", self.title), ("sans-serif", 26)).map_err(plot::err)?;
        let panels = root.split_evenly((2, 1));
        let p = self.ports;
        let n = self.time.len().min(p.forces.len());
        let step = (n / 3000).max(1);
        let beta = p.energy.force_scale;
        let hand: Vec<(f64, f64)> = (0..n).step_by(step).map(|i| (self.time[i], p.forces[i][0] / beta)).collect();
        let tool: Vec<(f64, f64)> = (0..n).step_by(step).map(|i| (self.time[i], p.forces[i][1])).collect();
        let energy: Vec<(f64, f64)> = (0..n).step_by(step).map(|i| (self.time[i], p.energy_j[i] * 1e3)).collect();
        let (t0, t1) = (self.time.first().copied().unwrap_or(0.0), self.time.last().copied().unwrap_or(1.0).max(1e-3));
        let top = hand.iter().chain(&tool).map(|x| x.1).filter(|x| x.is_finite()).fold(0.1f64, f64::max) * 1.1;
        let caption = format!("hand force / force scale {beta} (red), tissue force on the tool (blue), N");
        let mut chart = plot::time_panel(&panels[0], caption, t0..t1, 0.0..top)?;
        for run in plot::finite_runs(&tool) {
            chart.draw_series(LineSeries::new(run.iter().copied(), BLUE.stroke_width(2))).map_err(plot::err)?;
        }
        for run in plot::finite_runs(&hand) {
            chart.draw_series(LineSeries::new(run.iter().copied(), RED.stroke_width(1))).map_err(plot::err)?;
        }
        let (lo, hi) = energy
            .iter()
            .map(|x| x.1)
            .filter(|x| x.is_finite())
            .fold((0.0f64, 0.0f64), |(l, h), x| (l.min(x), h.max(x)));
        let pad = ((hi - lo) * 0.08).max(1e-6);
        let mut chart = plot::time_panel(
            &panels[1],
            "energy in through the hand's and the tissue's ports (mJ; below zero: made by the teleoperator)",
            t0..t1,
            (lo - pad)..(hi + pad),
        )?;
        for run in plot::finite_runs(&energy) {
            chart.draw_series(LineSeries::new(run.iter().copied(), BLACK.stroke_width(2))).map_err(plot::err)?;
        }
        Ok(())
    }
}

/// The supervisory mode: the tool's position per axis as the console predicted it, as the slave
/// confirmed it, and the slave's setpoint.
pub struct PredictionFigure<'a> {
    /// Time of each cycle (s).
    pub time: &'a [f64],
    /// The positions.
    pub prediction: &'a fulcrum_sim::metrics::PredictionTrace,
    /// Title.
    pub title: &'a str,
}

impl plot::Figure for PredictionFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root.titled(&format!("Supervisory mode: {}", self.title), ("sans-serif", 26)).map_err(plot::err)?;
        let panels = root.split_evenly((3, 1));
        let p = &self.prediction.positions;
        let n = self.time.len().min(p.len());
        let step = (n / 3000).max(1);
        let (t0, t1) = (self.time.first().copied().unwrap_or(0.0), self.time.last().copied().unwrap_or(1.0).max(1e-3));
        for (k, (axis, panel)) in ["x", "y", "z"].iter().zip(panels.iter()).enumerate() {
            let series = |which: usize| -> Vec<(f64, f64)> {
                (0..n).step_by(step).map(|i| (self.time[i], p[i][which][k] * 1e3)).collect()
            };
            let (predicted, confirmed, setpoint) = (series(0), series(1), series(2));
            let (lo, hi) = predicted
                .iter()
                .chain(&confirmed)
                .chain(&setpoint)
                .map(|x| x.1)
                .filter(|x| x.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(x), h.max(x)));
            let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.0, 1.0) };
            let pad = ((hi - lo) * 0.08).max(1e-3);
            let caption = format!(
                "tool {axis} in F (mm): predicted by the console (red), confirmed by the slave (blue), setpoint (black)"
            );
            let mut chart = plot::time_panel(panel, caption, t0..t1, (lo - pad)..(hi + pad))?;
            for (data, colour, width) in [(&setpoint, BLACK, 1), (&confirmed, BLUE, 2), (&predicted, RED, 1)] {
                for run in plot::finite_runs(data) {
                    chart
                        .draw_series(LineSeries::new(run.iter().copied(), colour.stroke_width(width)))
                        .map_err(plot::err)?;
                }
            }
        }
        Ok(())
    }
}

#[derive(Args)]
pub struct PlotArgs {
    /// An MCAP log written by `fulcrum sim`.
    log: PathBuf,
    /// Output folder (default: the log's folder).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

pub fn plot_log(a: &PlotArgs) -> Result<(), String> {
    let shown = a.log.display();
    let bytes = std::fs::read(&a.log).map_err(|e| format!("{shown}: {e}"))?;
    if let Some(note) = record::incomplete_note(&bytes) {
        eprintln!("{shown}: {note}");
    }
    // A setup's log holds each arm under its name: a plot per arm, named as `sim --setup` names it.
    let arms = record::log_arms(&bytes).map_err(|e| format!("{shown}: {e}"))?;
    let arms = if arms.is_empty() { vec![String::new()] } else { arms };
    let dir = a.out.clone().unwrap_or_else(|| a.log.parent().map(Path::to_path_buf).unwrap_or_default());
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let name = a.log.file_stem().map_or("log".into(), |s| s.to_string_lossy().into_owned());
    for arm in &arms {
        let trace = record::read_arm_tracking(&bytes, arm).map_err(|e| format!("{shown}: {e}"))?;
        let (file, title) = if arm.is_empty() {
            ("tracking".to_string(), name.clone())
        } else {
            (format!("tracking-{arm}"), format!("{name}: {arm}"))
        };
        let files = plot::png_and_svg(&dir.join(file), (1400, 1400), &TrackingFigure { trace: &trace, title: &title })?;
        let of = if arm.is_empty() { String::new() } else { format!(" of {arm}") };
        println!("{} cycles{of} read; wrote {} and {}", trace.len(), files[0].display(), files[1].display());
        let bad = trace
            .setpoint
            .iter()
            .chain(&trace.measured)
            .chain(&trace.actual)
            .flatten()
            .filter(|x| !x.is_finite())
            .count();
        if bad > 0 {
            eprintln!(
                "{shown}{of}: {bad} joint values are not finite (logged as null: a failed sensor or an injected fault); drawn as gaps"
            );
        }
    }
    Ok(())
}
