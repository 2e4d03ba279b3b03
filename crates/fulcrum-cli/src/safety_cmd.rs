//! `fulcrum safety`: the fault campaign, and the force limiter against the tissue models.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use fulcrum_kinematics::Robot;
use fulcrum_plant::tissue::ContactKind;
use fulcrum_sim::Scenario;
use fulcrum_sim::campaign::{self, CampaignSummary};
use fulcrum_sim::safety::{FaultKind, SafeWorkstation};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot;

#[derive(Subcommand)]
pub enum SafetyCommand {
    /// Injects faults at random times into the built-in scenarios, and runs them fault-free (and
    /// the recorded trials given) to count false alarms.
    Campaign(CampaignArgs),
    /// The local force limiter (Sec. VI-B) pressing into each tissue model: commanded versus
    /// limited force.
    ForceLimit(ForceArgs),
}

#[derive(Args)]
pub struct CampaignArgs {
    /// Faults to inject (at least one of each class).
    #[arg(long, default_value_t = 30, allow_hyphen_values = true)]
    faults: usize,
    /// Seed of the fault times and the noise.
    #[arg(long, default_value_t = 1, allow_hyphen_values = true)]
    seed: u64,
    /// Fault classes to inject (repeatable; default: every class of `fulcrum sim --help` but
    /// roll_sensor_drift).
    /// `roll_sensor_drift` is a fault the monitor cannot see (the roll has no redundant sensor):
    /// the campaign reports it missed.
    #[arg(long = "class", value_name = "KIND")]
    classes: Vec<FaultKind>,
    /// JIGSAWS recordings to run fault-free (false alarms on real surgeon motion).
    #[arg(long, value_name = "FILE")]
    recording: Vec<PathBuf>,
    /// Threads to run the trials on (default: one per core). The summary is the same on any
    /// number.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// One JSON document on stdout.
    #[arg(long)]
    json: bool,
    /// Output folder: campaign.json, report.md, campaign.png/.svg.
    #[arg(long, default_value = "out/safety", value_name = "DIR")]
    out: PathBuf,
}

#[derive(Args)]
pub struct ForceArgs {
    /// One JSON document on stdout.
    #[arg(long)]
    json: bool,
    /// Output folder.
    #[arg(long, default_value = "out/safety", value_name = "DIR")]
    out: PathBuf,
}

pub fn run(robot: &Robot, cmd: SafetyCommand) -> Result<(), String> {
    match cmd {
        SafetyCommand::Campaign(a) => run_campaign(robot, &a),
        SafetyCommand::ForceLimit(a) => run_force(robot, &a),
    }
}

fn run_campaign(robot: &Robot, a: &CampaignArgs) -> Result<(), String> {
    let sw = SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    // Every built-in one-arm scenario, each on its own tissue or on a block under its reach
    // (`campaign::placed_for`).
    let scenarios: Vec<Scenario> =
        fulcrum_sim::scenario::BUILT_IN.iter().map(|(n, _)| Scenario::built_in(n).expect("built in")).collect();
    let mut recordings = Vec::new();
    for p in &a.recording {
        recordings.push(
            Scenario::from_file(p, fulcrum_sim::jigsaws::Hand::Right, None, &robot.master)
                .map_err(|e| e.to_string())?,
        );
    }
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("fault campaign [{bar:40}] {pos}/{len} runs, eta {eta}")
            .map_err(|e| e.to_string())?,
    );
    let summary = fulcrum_sim::on_threads(a.jobs, || {
        campaign::campaign(&sw, &scenarios, &recordings, &a.classes, a.faults, a.seed, |_, t| {
            // Called from the worker threads, possibly out of order: count, do not set.
            bar.set_length(t as u64);
            bar.inc(1);
        })
    })?;
    bar.finish_and_clear();
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(a.out.join("campaign.json"), format!("{json}\n")).map_err(|e| e.to_string())?;
    std::fs::write(a.out.join("campaign.md"), report(&summary)).map_err(|e| e.to_string())?;
    // One case of each class, plotted.
    let cases: Vec<(FaultKind, campaign::SafetyTrace, f64)> = summary
        .by_class
        .keys()
        .filter_map(|k| summary.results.iter().find(|r| r.fault.kind == *k))
        .map(|r| {
            let sc = scenarios.iter().find(|s| s.name == r.scenario).unwrap_or(&scenarios[0]);
            let w = campaign::placed_for(&sw, sc);
            let mut tr = campaign::SafetyTrace::default();
            campaign::run_one(&w, sc, Some(r.fault), Some(r.fault.at + 0.3), 1, Some(&mut tr));
            (r.fault.kind, tr, r.fault.at)
        })
        .collect();
    let files = plot::png_and_svg(&a.out.join("campaign"), (1600, 1400), &CasesFigure(&cases))?;
    if a.json {
        println!("{json}");
        return Ok(());
    }
    print!("{}", report(&summary));
    println!("\nwrote {}/campaign.json, campaign.md, {}, {}", a.out.display(), files[0].display(), files[1].display());
    Ok(())
}

fn report(s: &CampaignSummary) -> String {
    let mut r = format!(
        "# Fault campaign\n\n{} faults injected, {} detected, {} missed; {} false alarms in {} fault-free runs.\n\n",
        s.injected,
        s.detected,
        s.missed,
        s.false_alarms,
        s.fault_free.len()
    );
    r += &format!(
        "| quantity | worst | target |\n|---|---|---|\n| detection latency | {:.1} ms | - |\n| time to a safe state | {:.1} ms | - |\n| power cut after the heartbeat timeout | {:.2} ms | <= 2 servo periods (2 ms) |\n| excursion past a boundary | {:.2} mm | <= 2 mm |\n| contact force on the tissue | {:.2} N | <= {:.2} N (bound + 10 %) |\n| force on a needle | {:.2} N | <= {:.2} N (bound + 10 %) |\n| motion of the slave by an attack on the link | {:.3} mm | 0 (refused frames move nothing) |\n\n",
        s.worst_detection_ms,
        s.worst_time_to_safe_ms,
        s.worst_cut_after_timeout_ms,
        s.worst_excursion_mm,
        s.worst_contact_force_n,
        1.1 * s.contact_force_bound_n,
        s.worst_needle_force_n,
        1.1 * s.needle_force_bound_n,
        s.worst_attack_deviation_mm
    );
    r += "| fault class | injected | detected | worst detection (ms) | worst time to safe (ms) | worst excursion (mm) | answered by |\n|---|---|---|---|---|---|---|\n";
    for (k, c) in &s.by_class {
        let name = serde_json::to_value(k).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
        r += &format!(
            "| {name} | {} | {} | {:.1} | {:.1} | {:.2} | {} |\n",
            c.injected,
            c.detected,
            c.worst_detection_ms,
            c.worst_time_to_safe_ms,
            c.worst_excursion_mm,
            c.checks.join(", ")
        );
    }
    r += "\n| fault-free run | simulated (s) | alarms | clamps | contact force (N) |\n|---|---|---|---|---|\n";
    for f in &s.fault_free {
        r += &format!(
            "| {} | {:.1} | {} | {} | {:.2} |\n",
            f.scenario,
            f.duration_s,
            f.alarms.len(),
            f.clamps,
            f.contact_force_n
        );
    }
    r
}

/// One panel per fault class: the tip's excursion and power around the injection.
struct CasesFigure<'a>(&'a [(FaultKind, campaign::SafetyTrace, f64)]);

impl plot::Figure for CasesFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root
            .titled(
                "One case of each fault: l0 tracking error (blue, mm) and power (grey), injection at 0",
                ("sans-serif", 24),
            )
            .map_err(plot::err)?;
        let panels = root.split_evenly((5, 3));
        for ((kind, tr, at), area) in self.0.iter().zip(panels.iter()) {
            let name = serde_json::to_value(kind).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
            let pts: Vec<(f64, f64)> = tr
                .time
                .iter()
                .zip(&tr.error)
                .filter(|(t, _)| **t >= at - 0.1)
                .map(|(t, e)| ((t - at) * 1e3, e * 1e3))
                .collect();
            let hi = pts.iter().map(|p| p.1.abs()).fold(0.5f64, f64::max) * 1.1;
            let mut chart = ChartBuilder::on(area)
                .caption(name, ("sans-serif", 18))
                .margin(6)
                .x_label_area_size(24)
                .y_label_area_size(40)
                .build_cartesian_2d(-100.0..300.0f64, -hi..hi)
                .map_err(plot::err)?;
            chart.configure_mesh().x_desc("ms").light_line_style(WHITE.mix(0.0)).draw().map_err(plot::err)?;
            let power: Vec<(f64, f64)> = tr
                .time
                .iter()
                .zip(&tr.powered)
                .filter(|(t, _)| **t >= at - 0.1)
                .map(|(t, p)| ((t - at) * 1e3, if *p { 0.9 * hi } else { -0.9 * hi }))
                .collect();
            chart.draw_series(LineSeries::new(power, RGBColor(160, 160, 160).stroke_width(2))).map_err(plot::err)?;
            chart.draw_series(LineSeries::new(pts, BLUE.stroke_width(2))).map_err(plot::err)?;
        }
        Ok(())
    }
}

fn run_force(robot: &Robot, a: &ForceArgs) -> Result<(), String> {
    let base = SafeWorkstation::new(robot.clone(), None).map_err(|e| e.to_string())?;
    let contact = base.ws.plant.description.environment.tissue.contact;
    // Both laws on the robot's tissue: computed from its cited material when it has one.
    let models = match contact.material {
        Some(m) => {
            [("kelvin_voigt", m.law(ContactKind::KelvinVoigt)), ("hunt_crossley", m.law(ContactKind::HuntCrossley))]
        }
        None => {
            return Err("force-limit compares Kelvin-Voigt and Hunt-Crossley on the robot's tissue: give \
             `plant.environment.tissue.contact` a `material`"
                .into());
        }
    };
    let bound = base.ws.control.force_limit.tissue_bound;
    let mut rows = Vec::new();
    let mut traces = Vec::new();
    for (name, model) in models {
        for limited in [false, true] {
            let r = campaign::press(&base, model, limited);
            rows.push(serde_json::json!({ "tissue": name, "limited": limited, "bound_n": bound,
                "peak_force_n": r.peak_force, "peak_commanded_force_n": r.peak_commanded_force,
                "safety_events": r.events }));
            traces.push((format!("{name}{}", if limited { ", limited" } else { ", not limited" }), r));
        }
    }
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let doc = serde_json::json!({ "robot": robot.description.robot.name, "bound_n": bound, "runs": rows });
    std::fs::write(a.out.join("force-limit.json"), serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?)
        .map_err(|e| e.to_string())?;
    let files = plot::png_and_svg(&a.out.join("force-limit"), (1400, 900), &ForceFigure(&traces, bound))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!("Force limiting (Sec. VI-B): the tip pressed 12 mm into tissue; bound {bound} N\n");
    println!(
        "  {:<16} {:<12} {:>22} {:>18}  safety monitor",
        "tissue", "limiter", "commanded peak (N)", "actual peak (N)"
    );
    for (name, r) in &traces {
        let (t, l) = name.split_once(", ").unwrap_or((name, ""));
        let monitor = r.events.first().map_or("quiet".to_string(), |e| {
            format!("{:?} on {} at {:.2} s: {:?}", e.check, e.what, e.time_s, e.response)
        });
        println!("  {t:<16} {l:<12} {:>22.2} {:>18.2}  {monitor}", r.peak_commanded_force, r.peak_force);
    }
    println!("\nwrote {}, {}", files[0].display(), files[1].display());
    Ok(())
}

struct ForceFigure<'a>(&'a [(String, campaign::PressResult)], f64);

impl plot::Figure for ForceFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let panels = root.split_evenly((2, 2));
        for ((name, r), area) in self.0.iter().zip(panels.iter()) {
            let hi = r.peak_commanded_force.max(r.peak_force).max(self.1) * 1.15;
            let t1 = r.time.last().copied().unwrap_or(1.0);
            let mut chart = ChartBuilder::on(area)
                .caption(name, ("sans-serif", 20))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(0.0..t1, 0.0..hi)
                .map_err(plot::err)?;
            chart.configure_mesh().x_desc("t (s)").y_desc("N").draw().map_err(plot::err)?;
            let cmd: Vec<(f64, f64)> = r.time.iter().zip(&r.commanded_force).map(|(t, f)| (*t, *f)).collect();
            let act: Vec<(f64, f64)> = r.time.iter().zip(&r.force).map(|(t, f)| (*t, *f)).collect();
            chart.draw_series(DashedLineSeries::new(cmd, 6, 4, RED.stroke_width(2))).map_err(plot::err)?;
            chart.draw_series(LineSeries::new(act, BLUE.stroke_width(2))).map_err(plot::err)?;
            chart
                .draw_series(LineSeries::new(vec![(0.0, self.1), (t1, self.1)], BLACK.stroke_width(1)))
                .map_err(plot::err)?;
        }
        Ok(())
    }
}
