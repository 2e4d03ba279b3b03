//! `fulcrum experiment`: the paper's open-loop experiments on the simulated plant, each with the
//! paper's numbers beside, a plot, and `--json`.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use fulcrum_kinematics::Robot;
use fulcrum_plant::Plant;
use fulcrum_plant::experiments::{self, HydraulicDelay, JointResponse};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::json;

use fulcrum_control::SERVO_JOINTS;
use fulcrum_sim::experiments::{StepResponse, step_response};
use fulcrum_sim::metrics::unit;

use crate::plot;

/// One colour per architecture with force feedback, in `delay_sweep::SWEPT` order.
const ARCHITECTURE_COLOURS: [RGBColor; 7] = [RED, BLUE, GREEN, MAGENTA, CYAN, ORANGE, BROWN];
/// The sixth colour.
const ORANGE: RGBColor = RGBColor(255, 127, 14);
/// The seventh colour.
const BROWN: RGBColor = RGBColor(140, 86, 75);

#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// Sec. IV-A: wave speed and delay of each tube section by eq. (43), and the delay measured on a
    /// simulated pressure step.
    HydraulicDelay(Common),
    /// The open-loop frequency response of each slave joint (Bode plot), with bandwidth and delay.
    FrequencyResponse(Common),
    /// Tables I and II: goal, value achieved by the simulated robot, met or not.
    Specs(Common),
    /// Closed loop: the step response of every joint servo with the robot's gains (`[control]`).
    StepResponse(Common),
    /// The cited tissue sets: each material's Hunt-Crossley and Kelvin-Voigt laws at the robot's
    /// instrument tip, and each needle set driven in and out at the paper's 3 mm/s.
    Tissue(Common),
    /// Force feedback under time delay (Sec. VI-A): every architecture at round trips of 0 to
    /// 700 ms, palpating soft and stiff tissue; stable or not from the signals, and the energy
    /// through the two ports (docs/teleoperation.md). `--quick`: three round trips.
    DelaySweep(ScenarioArgs),
    /// Sec. VI-A's lump under the surface: the jaws swept over the tissue with its hidden vessel
    /// under every force-feedback architecture, without delay and at a 150 ms round trip; the force
    /// map felt at the hand, and where it finds the vessel (docs/teleoperation.md). `--quick`:
    /// without delay only.
    Palpation(ScenarioArgs),
    /// Sec. VI-A's needle entering tissue: a needle held in the jaws driven through the tissue's
    /// capsule under every force-feedback architecture at round trips of 0 to 300 ms; the puncture
    /// (the drop in force) as the hand feels it, how late, and how far the tool plunged
    /// (docs/teleoperation.md). `--quick`: round trips of 0 and 150 ms.
    Needle(ScenarioArgs),
    /// Sec. VI-A's fidelity: pressed into the tissue, the handle moved along the press at 0.1-10 Hz;
    /// the impedance felt at the hand against the tissue's, per architecture and cited tissue set,
    /// and whether a 10 % and a 20 % stiffer tissue shows at the hand (docs/teleoperation.md).
    /// `--quick`: three frequencies.
    Transparency(Common),
}

#[derive(Args)]
pub struct ScenarioArgs {
    #[command(flatten)]
    common: Common,
    /// The scenario: the experiment's built-in one (`palpation` for delay-sweep and palpation,
    /// `needle` for needle), or a script of its kind: a `[tissue]` table; for palpation also
    /// phases named `sweep` and `lift`; for needle `contact = "needle"` and phases named `insert`
    /// and `hold` (scenarios/palpation.toml, scenarios/needle.toml)
    #[arg(long, value_name = "NAME|FILE")]
    scenario: Option<String>,
}

#[derive(Args)]
pub struct Common {
    /// One JSON document on stdout.
    #[arg(long)]
    json: bool,
    /// Folder for the plot and the JSON.
    #[arg(long, value_name = "DIR", default_value = "out/experiments")]
    out: PathBuf,
    /// Fewer frequencies or round trips (faster, coarser; each experiment says which).
    #[arg(long)]
    quick: bool,
}

pub fn run(robot: &Robot, cmd: ExperimentCommand) -> Result<(), String> {
    let plant = Plant::new(&robot.description).map_err(|e| e.to_string())?;
    let name = robot.description.robot.name.clone();
    match cmd {
        ExperimentCommand::StepResponse(c) => {
            let ws = fulcrum_sim::Workstation::new(robot.clone()).map_err(|e| e.to_string())?;
            let rs: Vec<StepResponse> = STEPS
                .iter()
                .enumerate()
                .map(|(k, st)| {
                    step_response(&ws, k, *st, 1.0)
                        .map_err(|e| format!("step-response of {} by {st} from the home pose: {e}", SERVO_JOINTS[k]))
                })
                .collect::<Result<_, _>>()?;
            let joints: serde_json::Map<String, serde_json::Value> = rs
                .iter()
                .map(|r| {
                    let (unit, f) = unit(r.joint);
                    (
                        SERVO_JOINTS[r.joint].to_string(),
                        json!({ "step": r.step * f, "unit": unit, "rise_time_ms": r.rise_time.map(|t| t * 1e3),
                            "overshoot_percent": r.overshoot * 100.0, "settling_time_ms": r.settling_time.map(|t| t * 1e3),
                            "final_error": r.final_error * f }),
                    )
                })
                .collect();
            let doc = json!({ "robot": name, "joints": joints });
            let files = write(&c, "step-response", &doc, Some(&StepFigure(&rs)))?;
            if c.json {
                return print_json(&doc);
            }
            println!("Closed-loop step response of each joint servo, {name} (gains of [control.servo])\n");
            println!(
                "  {:<8} {:>10} {:<4} {:>12} {:>12} {:>14} {:>14}",
                "joint", "step", "", "rise ms", "overshoot %", "settling ms", "final error"
            );
            let ms = |t: Option<f64>| t.map_or("never".to_string(), |t| format!("{:.1}", t * 1e3));
            for r in &rs {
                let (u, f) = unit(r.joint);
                println!(
                    "  {:<8} {:>10.2} {:<4} {:>12} {:>12.1} {:>14} {:>10.4} {u}",
                    SERVO_JOINTS[r.joint],
                    r.step * f,
                    u,
                    ms(r.rise_time),
                    r.overshoot * 100.0,
                    ms(r.settling_time),
                    r.final_error * f
                );
            }
            println!("\n  rise: 10-90 %; settling: to within 5 % of the step; the paper gives no step responses");
            done(&files);
        }
        ExperimentCommand::Tissue(c) => tissue(&plant, &name, &c)?,
        ExperimentCommand::DelaySweep(a) => delay_sweep(robot, &name, &a)?,
        ExperimentCommand::Palpation(a) => palpation(robot, &name, &a)?,
        ExperimentCommand::Needle(a) => needle(robot, &name, &a)?,
        ExperimentCommand::Transparency(c) => transparency(robot, &name, &c)?,
        ExperimentCommand::HydraulicDelay(c) => {
            let r = experiments::hydraulic_delay(&plant);
            let doc = json!({ "robot": name, "sections": r.sections, "predicted_total_ms": r.predicted_total_ms,
                "measured_ms": r.measured_ms, "bladder_ms": r.bladder_ms, "wave_front_ms": r.wave_front_ms, "lag_ms": r.lag_ms,
                "paper": { "predicted_thick_ms": 28.6, "predicted_thin_ms": [1.3, 1.6], "measured_ms": [32.0, 38.0] } });
            let files = write(&c, "hydraulic-delay", &doc, Some(&DelayFigure(&r)))?;
            if c.json {
                return print_json(&doc);
            }
            println!("Hydraulic line delay, {name} (Sec. IV-A, eq. (43))\n");
            println!(
                "  {:<8} {:<10} {:>14} {:>10} {:>14} {:>12}",
                "section", "material", "c (m/s)", "L (m)", "delay (ms)", "paper (ms)"
            );
            for (s, paper) in r.sections.iter().zip(["28.6", "1.3-1.6"].iter().chain(std::iter::repeat(&"-"))) {
                println!(
                    "  {:<8} {:<10} {:>14.1} {:>10.3} {:>14.2} {:>12}",
                    s.name, s.material, s.wave_speed_m_s, s.length_m, s.delay_ms, paper
                );
            }
            println!("\n  predicted total (eq. (43))                 {:>8.2} ms", r.predicted_total_ms);
            println!("  measured: roll joint, step, tangent method {:>8.2} ms   paper: 32-38 ms", r.measured_ms);
            println!("  bladder pressure, step, tangent method     {:>8.2} ms", r.bladder_ms);
            println!("  bladder pressure reaches 2 %               {:>8.2} ms", r.wave_front_ms);
            println!("  tube-bladder lag (two-point method)        {:>8.2} ms", r.lag_ms);
            done(&files);
        }
        ExperimentCommand::FrequencyResponse(c) => {
            let resp = experiments::frequency_responses(&plant, c.quick);
            let joints: serde_json::Map<String, serde_json::Value> =
                resp.iter().map(|(k, r)| (k.clone(), json!(r))).collect();
            let line_model = plant.description.hydraulic.line_model;
            let doc = json!({ "robot": name, "line_model": line_model, "joints": joints });
            let files = write(&c, "frequency-response", &doc, Some(&BodeFigure(&resp)))?;
            if c.json {
                return print_json(&doc);
            }
            println!("Open-loop frequency response of the slave joints, {name}\n");
            println!(
                "  {:<8} {:<46} {:>14} {:>10} {:>10}",
                "joint", "input -> output", "bandwidth Hz", "delay ms", "lag ms"
            );
            for (k, r) in &resp {
                println!(
                    "  {:<8} {:<46} {:>14.2} {:>10.1} {:>10.1}",
                    k, r.input_output, r.bandwidth_hz, r.delay_ms, r.time_constant_ms
                );
            }
            println!(
                "\n  the hydraulic lines ({}) against their exact laminar theory, to 10 Hz:",
                serde_json::to_string(&line_model).unwrap_or_default()
            );
            for (k, r) in &resp {
                if let Some(t) = &r.theory {
                    println!(
                        "  {:<8} theory bandwidth {:>6.2} Hz; simulated within {:.2} dB, {:.3} rad",
                        k, t.bandwidth_hz, t.worst_db_to_10_hz, t.worst_rad_to_10_hz
                    );
                }
            }
            println!("\n  paper: millirobot bandwidth ~6 Hz (Table II); roll line delay 32-38 ms (Sec. IV-A)");
            done(&files);
        }
        ExperimentCommand::Specs(c) => {
            let resp = experiments::frequency_responses(&plant, true);
            let roll_bw = resp.iter().find(|(k, _)| k == "theta1").map_or(f64::NAN, |r| r.1.bandwidth_hz);
            let rows = experiments::specs(&plant, &robot.description, roll_bw);
            let doc = json!({ "robot": name, "rows": rows });
            let files = write(&c, "specs", &doc, Some(&SpecsFigure(&rows, &name)))?;
            if c.json {
                return print_json(&doc);
            }
            let tables = if robot.description.robot.version >= 2 {
                "goals (Tables I and III)"
            } else {
                "goals (Table I) and the paper's measurements (Table II)"
            };
            println!("Millirobot specifications, {name}: {tables}\n");
            println!(
                "  {:<5} {:<40} {:>16} {:>10} {:<6} {:>10}  met",
                "table", "parameter", "target", "value", "unit", "paper"
            );
            for r in &rows {
                println!(
                    "  {:<5} {:<40} {:>16} {:>10.2} {:<6} {:>10}  {}",
                    r.table,
                    r.parameter,
                    r.target,
                    r.value,
                    r.unit,
                    r.paper.as_deref().unwrap_or("-"),
                    if r.met { "yes" } else { "NO" }
                );
            }
            done(&files);
        }
    }
    Ok(())
}

/// The tip radius used when the robot's tissue names no material (m).
const DEFAULT_TIP_RADIUS: f64 = 2.5e-3;

fn tissue(plant: &Plant, name: &str, c: &Common) -> Result<(), String> {
    let env = &plant.description.environment;
    let contact = env.tissue.contact;
    let tip = contact.material.map_or(DEFAULT_TIP_RADIUS, |m| m.tip_radius);
    let materials = experiments::material_reports(tip);
    let (speed, depth) = (3e-3, 40e-3);
    let needles = experiments::needle_reports(env.needle.stick_speed, speed, depth);
    let robot_tissue = json!({
        "contact": contact,
        "law": contact.law,
        "inclusion_material": env.tissue.inclusion_material.map(|m| m.name),
        "inclusion_stiffness": env.tissue.inclusion_stiffness,
        "needle": env.needle,
    });
    let doc = json!({ "robot": name, "tip_radius_m": tip, "materials": materials,
        "needles": needles.iter().map(|n| json!({ "name": n.name, "tissue": n.tissue,
            "puncture_depth_mm": n.puncture_depth_mm, "paper_puncture_depth_mm": n.paper_puncture_depth_mm,
            "peak_force_n": n.peak_force_n, "after_puncture_n": n.after_puncture_n,
            "deepest_force_n": n.deepest_force_n, "withdrawing_force_n": n.withdrawing_force_n,
            "speed_m_s": speed, "depth_m": depth, "source": n.source })).collect::<Vec<_>>(),
        "robot_tissue": robot_tissue });
    let files = write(c, "tissue", &doc, Some(&TissueFigure(&materials, &needles, tip)))?;
    if c.json {
        return print_json(&doc);
    }
    println!("Cited tissue sets at a {:.1} mm tip, {name} (docs/plant.md)\n", tip * 1e3);
    println!(
        "  {:<30} {:>10} {:>14} {:>12} {:>11} {:>11}",
        "material", "E (kPa)", "HC k N/m^1.5", "KV k (N/m)", "HC 5 mm N", "KV 5 mm N"
    );
    for m in &materials {
        println!(
            "  {:<30} {:>10.1} {:>14.0} {:>12.1} {:>11.3} {:>11.3}",
            m.name,
            m.youngs_modulus_pa * 1e-3,
            m.hunt_crossley_stiffness,
            m.kelvin_voigt_stiffness,
            m.force_at_5mm_n[0],
            m.force_at_5mm_n[1]
        );
    }
    println!(
        "\n  Needle insertion at {:.0} mm/s to {:.0} mm and back (Okamura, Simone and O'Leary 2004)\n",
        speed * 1e3,
        depth * 1e3
    );
    println!(
        "  {:<18} {:>14} {:>16} {:>10} {:>14} {:>12} {:>14}",
        "set", "puncture mm", "paper mm", "peak N", "after punct. N", "at 40 mm N", "withdrawing N"
    );
    for n in &needles {
        println!(
            "  {:<18} {:>14.2} {:>16} {:>10.3} {:>14.3} {:>12.3} {:>14.3}",
            n.name,
            n.puncture_depth_mm,
            format!("{:.2} +- {:.2}", n.paper_puncture_depth_mm[0], n.paper_puncture_depth_mm[1]),
            n.peak_force_n,
            n.after_puncture_n,
            n.deepest_force_n,
            n.withdrawing_force_n
        );
    }
    let used = contact.material.map_or("its own coefficients".to_string(), |m| format!("\"{}\"", m.material.name));
    println!(
        "\n  this robot: {:?} on {used}; inclusion {}; needle {}",
        contact.law.kind(),
        env.tissue.inclusion_material.map_or("own stiffness".to_string(), |m| format!("\"{}\"", m.name)),
        env.needle.set.map_or("own coefficients".to_string(), |s| format!("\"{}\"", s.name))
    );
    println!("  sources: `--json` gives each set's citation");
    done(&files);
    Ok(())
}

struct TissueFigure<'a>(&'a [experiments::MaterialReport], &'a [experiments::NeedleReport], f64);

impl plot::Figure for TissueFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
        let title = format!("Hunt-Crossley (Hertz) force of each cited tissue, {:.1} mm tip", self.2 * 1e3);
        let mut chart = ChartBuilder::on(&left)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..10.0f64, (1e-4..100.0f64).log_scale())
            .map_err(plot::err)?;
        chart.configure_mesh().x_desc("depth (mm)").y_desc("force (N)").draw().map_err(plot::err)?;
        for (i, m) in self.0.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let pts = (1..=100).map(|j| {
                let d = j as f64 * 0.1;
                (d, (m.hunt_crossley_stiffness * (d * 1e-3).powf(1.5)).max(1e-4))
            });
            plot::labelled_line(&mut chart, pts, colour, 2, m.name)?;
        }
        plot::legend(&mut chart, SeriesLabelPosition::LowerRight, 12)?;
        let hi = self.1.iter().flat_map(|n| n.trace.iter().map(|p| p[1])).fold(0.0f64, f64::max) * 1.15;
        let lo = self.1.iter().flat_map(|n| n.trace.iter().map(|p| p[1])).fold(0.0f64, f64::min) * 1.15;
        let mut chart = ChartBuilder::on(&right)
            .caption("Needle insertion at 3 mm/s and back (Okamura et al. 2004)", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..42.0f64, lo..hi)
            .map_err(plot::err)?;
        chart.configure_mesh().x_desc("tip depth (mm)").y_desc("force on the needle (N)").draw().map_err(plot::err)?;
        for (i, n) in self.1.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            plot::labelled_line(&mut chart, n.trace.iter().map(|p| (p[0], p[1])), colour, 2, n.name)?;
        }
        plot::legend(&mut chart, SeriesLabelPosition::MiddleRight, 12)?;
        Ok(())
    }
}

/// Step sizes of the step-response experiment: 2 mm, 0.1 rad, 0.2 rad (roll), 0.1 rad, 2 mm.
const STEPS: [f64; 7] = [2e-3, 2e-3, 2e-3, 0.1, 0.2, 0.1, 2e-3];

struct StepFigure<'a>(&'a [StepResponse]);

impl plot::Figure for StepFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root =
            root.titled("Closed-loop step responses (fraction of the step)", ("sans-serif", 24)).map_err(plot::err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..1000.0f64, -0.1..1.6f64)
            .map_err(plot::err)?;
        chart.configure_mesh().x_desc("t (ms)").y_desc("response / step").draw().map_err(plot::err)?;
        for (i, r) in self.0.iter().enumerate() {
            if i == 1 || i == 2 {
                continue; // l1, l2 are l0's twins
            }
            let base = r.start;
            let points = r.samples.iter().map(|(t, x)| (t * 1e3, (x - base) / r.step));
            plot::labelled_line(&mut chart, points, Palette99::pick(i).to_rgba(), 2, SERVO_JOINTS[r.joint])?;
        }
        plot::legend(&mut chart, SeriesLabelPosition::MiddleRight, 12)?;
        Ok(())
    }
}

fn print_json(doc: &serde_json::Value) -> Result<(), String> {
    println!("{}", serde_json::to_string_pretty(doc).map_err(|e| e.to_string())?);
    Ok(())
}

fn done(files: &[PathBuf]) {
    println!();
    for f in files {
        println!("wrote {}", f.display());
    }
}

fn write(
    c: &Common,
    stem: &str,
    doc: &serde_json::Value,
    fig: Option<&impl plot::Figure>,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(&c.out).map_err(|e| format!("cannot create {}: {e}", c.out.display()))?;
    let path = c.out.join(format!("{stem}.json"));
    std::fs::write(&path, serde_json::to_string_pretty(doc).map_err(|e| e.to_string())?)
        .map_err(|e| format!("writing {}: {e}", path.display()))?;
    let mut files = vec![path];
    if let Some(fig) = fig {
        files.extend(plot::png_and_svg(&c.out.join(stem), (1400, 800), fig)?);
    }
    Ok(files)
}

impl ScenarioArgs {
    /// The scenario named by `--scenario` (a built-in one or a file), for the right hand;
    /// without it, the built-in `default`.
    fn scenario(&self, robot: &Robot, default: &str) -> Result<fulcrum_sim::Scenario, String> {
        let spec = self.scenario.as_deref().unwrap_or(default);
        fulcrum_sim::Scenario::resolve(spec, fulcrum_sim::jigsaws::Hand::Right, None, &robot.master)
            .map_err(|e| format!("--scenario {spec}: {e}"))
    }
}

/// The progress bar of an experiment's `total` runs, hidden under `--json`.
fn experiment_bar(total: usize, json: bool) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total as u64);
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

/// Writes `text` as the experiment's report, `{stem}.md` beside its JSON and plot.
fn report(c: &Common, stem: &str, text: &str) -> Result<PathBuf, String> {
    let path = c.out.join(format!("{stem}.md"));
    std::fs::write(&path, text).map_err(|e| format!("writing {}: {e}", path.display()))?;
    Ok(path)
}

/// A Markdown table of `header` and `rows`.
fn md_table(header: &[&str], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut t = format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len()));
    for r in rows {
        t += &format!("| {} |\n", r.join(" | "));
    }
    t
}

struct DelayFigure<'a>(&'a HydraulicDelay);

impl plot::Figure for DelayFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let r = self.0;
        let tmax = r.trace.last().map_or(0.5, |t| t.0) * 1e3;
        let ymax = r.trace.iter().map(|t| t.1.max(t.2)).fold(1.0f64, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(format!("Roll: step of commanded bladder pressure (predicted line delay {:.1} ms, measured {:.1} ms; paper 32-38 ms)", r.predicted_total_ms, r.measured_ms), ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..tmax.min(200.0), 0.0..ymax)
            .map_err(plot::err)?;
        chart
            .configure_mesh()
            .x_desc("time after the step (ms)")
            .y_desc("normalised to the final value")
            .draw()
            .map_err(plot::err)?;
        let blue = RGBColor(31, 119, 180);
        let orange = RGBColor(255, 127, 14);
        plot::labelled_line(
            &mut chart,
            r.trace.iter().map(|t| (t.0 * 1e3, t.1)),
            blue.to_rgba(),
            2,
            "bladder pressure",
        )?;
        plot::labelled_line(&mut chart, r.trace.iter().map(|t| (t.0 * 1e3, t.2)), orange.to_rgba(), 2, "roll angle")?;
        for (t, label, c) in
            [(r.predicted_total_ms, "eq. (43) transit", BLACK), (r.measured_ms, "measured dead time", RED)]
        {
            chart
                .draw_series(LineSeries::new([(t, 0.0), (t, ymax)], c.mix(0.6).stroke_width(1)))
                .map_err(plot::err)?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(1)));
        }
        plot::legend(&mut chart, SeriesLabelPosition::LowerRight, 16)?;
        Ok(())
    }
}

struct BodeFigure<'a>(&'a [(String, JointResponse)]);

impl plot::Figure for BodeFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (top, bottom) = root.split_vertically(400);
        let fmin = 0.5f64;
        let fmax = self.0.iter().flat_map(|r| r.1.points.last()).map(|p| p.hz).fold(1.0, f64::max);
        let colours = [
            RGBColor(31, 119, 180),
            RGBColor(255, 127, 14),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
            RGBColor(148, 103, 189),
            RGBColor(140, 86, 75),
            RGBColor(227, 119, 194),
        ];
        let mut mag = ChartBuilder::on(&top)
            .caption("Open-loop frequency response of the slave joints (gain normalised to 0.5 Hz)", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d((fmin..fmax).log_scale(), -40.0..10.0)
            .map_err(plot::err)?;
        mag.configure_mesh().y_desc("gain (dB)").draw().map_err(plot::err)?;
        for ((name, r), c) in self.0.iter().zip(colours) {
            let g0 = r.points.first().map_or(1.0, |p| p.gain);
            let pts: Vec<(f64, f64)> = r.points.iter().map(|p| (p.hz, 20.0 * (p.gain / g0).log10())).collect();
            plot::labelled_line(&mut mag, pts, c.to_rgba(), 2, format!("{name} ({:.1} Hz)", r.bandwidth_hz))?;
            if let Some(t) = &r.theory {
                let g0 = t.points.first().map_or(1.0, |p| p.gain);
                let pts: Vec<(f64, f64)> = t.points.iter().map(|p| (p.hz, 20.0 * (p.gain / g0).log10())).collect();
                let label = format!("{name}, exact line theory ({:.1} Hz)", t.bandwidth_hz);
                plot::labelled_line(&mut mag, pts, BLACK.mix(0.8), 1, label)?;
            }
        }
        mag.draw_series(LineSeries::new([(fmin, -3.0), (fmax, -3.0)], BLACK.mix(0.4))).map_err(plot::err)?;
        plot::legend(&mut mag, SeriesLabelPosition::LowerLeft, 14)?;
        let mut ph = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((fmin..fmax).log_scale(), -540.0..20.0)
            .map_err(plot::err)?;
        ph.configure_mesh().x_desc("frequency (Hz)").y_desc("phase (deg)").draw().map_err(plot::err)?;
        for ((_, r), c) in self.0.iter().zip(colours) {
            ph.draw_series(LineSeries::new(r.points.iter().map(|p| (p.hz, p.phase.to_degrees())), c.stroke_width(2)))
                .map_err(plot::err)?;
            if let Some(t) = &r.theory {
                ph.draw_series(LineSeries::new(t.points.iter().map(|p| (p.hz, p.phase.to_degrees())), BLACK.mix(0.8)))
                    .map_err(plot::err)?;
            }
        }
        Ok(())
    }
}

struct SpecsFigure<'a>(&'a [experiments::SpecRow], &'a str);

impl plot::Figure for SpecsFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        // Each row as achieved / goal (goal / achieved for a maximum), on a log scale: right of 1 is met.
        let ratio = |r: &experiments::SpecRow| {
            let goal: f64 = r
                .target
                .split(|c: char| !(c.is_ascii_digit() || c == '.'))
                .find(|s| !s.is_empty())
                .and_then(|s| s.parse().ok())
                .unwrap_or(f64::NAN);
            if r.target.contains("max") { goal / r.value } else { r.value / goal }
        };
        let n = self.0.len();
        let mut chart = ChartBuilder::on(root)
            .caption(format!("{}: achieved over goal (right of 1: met)", self.1), ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(330)
            .build_cartesian_2d((0.1f64..100.0).log_scale(), (0..n).into_segmented())
            .map_err(plot::err)?;
        let labels: Vec<String> = self.0.iter().map(|r| format!("{} {}", r.table, r.parameter)).collect();
        chart
            .configure_mesh()
            .y_labels(n)
            .y_label_formatter(&|y| match y {
                SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .x_desc("achieved / goal")
            .draw()
            .map_err(plot::err)?;
        for (i, r) in self.0.iter().enumerate() {
            let v = ratio(r).clamp(0.1, 100.0);
            let c = if r.met { RGBColor(44, 160, 44) } else { RGBColor(214, 39, 40) };
            chart
                .draw_series([Rectangle::new(
                    [(0.1, SegmentValue::Exact(i)), (v, SegmentValue::Exact(i + 1))],
                    c.filled(),
                )])
                .map_err(plot::err)?;
        }
        chart
            .draw_series(LineSeries::new(
                [(1.0, SegmentValue::Exact(0)), (1.0, SegmentValue::Exact(n))],
                BLACK.stroke_width(2),
            ))
            .map_err(plot::err)?;
        Ok(())
    }
}

/// `experiment delay-sweep`.
fn delay_sweep(robot: &Robot, name: &str, args: &ScenarioArgs) -> Result<(), String> {
    use fulcrum_sim::delay_sweep as ds;
    let c = &args.common;
    let sc = args.scenario(robot, fulcrum_sim::delay_sweep::SCENARIO)?;
    let trips: &[f64] = if c.quick { &[0.0, 70.0, 700.0] } else { &ds::ROUND_TRIPS_MS };
    let bar = experiment_bar(ds::SWEPT.len() * ds::TISSUES.len() * trips.len(), c.json);
    let rows = ds::delay_sweep(robot, &sc, &ds::SWEPT, trips, |d, _| bar.set_position(d as u64))?;
    bar.finish_and_clear();
    let doc = json!({ "robot": name, "scenario": sc.name, "rows": rows });
    let mut files = write(c, "delay-sweep", &doc, Some(&DelaySweepFigure(&rows)))?;
    let yn = |b: bool| if b { "yes" } else { "**no**" }.to_string();
    let table = md_table(
        &[
            "architecture",
            "tissue",
            "round trip (ms)",
            "stable",
            "passive",
            "contacts",
            "legs RMS (mm)",
            "force RMS (N)",
            "tissue force max (N)",
            "least port energy (J)",
            "kinetic bound (J)",
            "least hand-port energy (J)",
        ],
        rows.iter().map(|r| {
            vec![
                format!("`{}`", r.architecture),
                r.tissue.to_string(),
                format!("{}", r.delay_ms),
                yn(r.stable),
                yn(r.passive),
                r.contacts.to_string(),
                format!("{:.3}", r.position_rms_mm),
                format!("{:.3}", r.force_rms_n),
                format!("{:.3}", r.max_contact_force_n),
                format!("{:.2e}", r.min_port_energy_j),
                format!("{:.2e}", r.max_kinetic_energy_j),
                format!("{:.2e}", r.min_master_port_energy_j),
            ]
        }),
    );
    let text = format!(
        "# Force feedback under delay: {name}, {}\n\nEvery architecture at each round trip (split evenly between the two directions), \
         pressing on soft and stiff tissue (Sec. VI-A). Stable: no safety stop, the tissue force's oscillation not growing, one \
         contact; passive: the least port energy not below minus the kinetic bound (docs/teleoperation.md). Plot: \
         `delay-sweep.png`.\n\n{table}",
        sc.name
    );
    files.push(report(c, "delay-sweep", &text)?);
    if c.json {
        return print_json(&doc);
    }
    print!("{text}");
    done(&files);
    Ok(())
}

/// The least port energy against the round trip, one panel per tissue, a line per architecture;
/// a run judged unstable is a cross.
struct DelaySweepFigure<'a>(&'a [fulcrum_sim::delay_sweep::DelayRow]);

impl plot::Figure for DelaySweepFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root
            .titled(
                "Force feedback under delay: least energy through the two ports (below zero: made)",
                ("sans-serif", 24),
            )
            .map_err(plot::err)?;
        let panels = root.split_evenly((1, 2));
        let colours = ARCHITECTURE_COLOURS;
        for (area, (tissue, material)) in panels.iter().zip(fulcrum_sim::delay_sweep::TISSUES) {
            let rows: Vec<_> = self.0.iter().filter(|r| r.tissue == tissue).collect();
            let x1 = rows.iter().map(|r| r.delay_ms).fold(1.0f64, f64::max);
            let lo = rows.iter().map(|r| r.min_port_energy_j * 1e3).filter(|v| v.is_finite()).fold(0.0f64, f64::min);
            let pad = (lo.abs() * 0.1).max(1e-4);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{tissue} tissue ({material})"), ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..x1 * 1.05, (lo - pad)..pad)
                .map_err(plot::err)?;
            chart
                .configure_mesh()
                .x_desc("round-trip delay (ms)")
                .y_desc("least port energy (mJ)")
                .draw()
                .map_err(plot::err)?;
            for (k, (a, _)) in fulcrum_control::force_feedback::Architecture::ALL.iter().skip(1).enumerate() {
                let c = colours[k % colours.len()];
                let pts: Vec<(f64, f64, bool)> = rows
                    .iter()
                    .filter(|r| r.architecture == *a)
                    .map(|r| (r.delay_ms, r.min_port_energy_j * 1e3, r.stable))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), c.stroke_width(2)))
                    .map_err(plot::err)?
                    .label(*a)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                chart
                    .draw_series(pts.iter().map(|p| {
                        if p.2 {
                            Circle::new((p.0, p.1), 4, c.filled()).into_dyn()
                        } else {
                            Cross::new((p.0, p.1), 7, c.stroke_width(3)).into_dyn()
                        }
                    }))
                    .map_err(plot::err)?;
            }
            chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(plot::err)?;
        }
        Ok(())
    }
}

/// `experiment palpation`.
fn palpation(robot: &Robot, name: &str, args: &ScenarioArgs) -> Result<(), String> {
    use fulcrum_sim::palpation as pa;
    let c = &args.common;
    let sc = args.scenario(robot, fulcrum_sim::palpation::SCENARIO)?;
    let archs = fulcrum_sim::delay_sweep::ARCHITECTURES;
    let trips: &[f64] = if c.quick { &[0.0] } else { &pa::ROUND_TRIPS_MS };
    let bar = experiment_bar(archs.len() * trips.len(), c.json);
    let rows = pa::palpation(robot, &sc, &archs, trips, |d, _| bar.set_position(d as u64))?;
    bar.finish_and_clear();
    let doc = json!({ "robot": name, "scenario": sc.name, "force_jnd": pa::FORCE_JND,
        "found_within_mm": pa::FOUND_WITHIN * 1e3, "rows": rows });
    let mut files = write(c, "palpation", &doc, Some(&PalpationFigure(&rows, trips)))?;
    let find = |f: &Option<pa::Find>| {
        f.map_or("-".to_string(), |f| format!("{:.1} mm ({:+.1}), {:.0} %", f.at_mm, f.error_mm, f.contrast * 100.0))
    };
    let table = md_table(
        &[
            "architecture",
            "round trip (ms)",
            "tip depth (mm)",
            "the hand's map: peak at (error), rise",
            "the tissue's map: peak at (error), rise",
            "encoders' offset",
            "found",
        ],
        rows.iter().map(|r| {
            vec![
                format!("`{}`", r.architecture),
                format!("{}", r.delay_ms),
                format!("{:.2}", r.mean_depth_mm),
                find(&r.hand),
                find(&r.tissue),
                format!("{:+.1} mm", r.believed_offset_mm),
                if r.found { "yes" } else { "**no**" }.to_string(),
            ]
        }),
    );
    let vessel = rows.first().map_or(String::new(), |r| {
        format!("The vessel's centre {:.1} mm along the sweep from the tip's home, {:.1} mm off its line, its top {:.1} mm under the surface. ",
            r.inclusion_mm, r.inclusion_off_line_mm, r.inclusion_top_mm)
    });
    let text = format!(
        "# Palpation: {name}, {}\n\n{vessel}Each map against where the tool truly was (the hand's: when the feedback it felt \
         left the slave); felt: a rise of at least {:.0} % over the map's median; found: felt within {:.0} mm of the vessel's \
         centre (docs/teleoperation.md). Plot: `palpation.png`.\n\n{table}",
        sc.name,
        pa::FORCE_JND * 100.0,
        pa::FOUND_WITHIN * 1e3
    );
    files.push(report(c, "palpation", &text)?);
    if c.json {
        return print_json(&doc);
    }
    print!("{text}");
    done(&files);
    Ok(())
}

/// The force maps: one panel per round trip, the hand's map of each architecture and the
/// tissue's, with the vessel's true position.
struct PalpationFigure<'a>(&'a [fulcrum_sim::palpation::PalpationRow], &'a [f64]);

impl plot::Figure for PalpationFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root
            .titled("Palpation: the force felt at the hand (over the force scale) along the sweep", ("sans-serif", 24))
            .map_err(plot::err)?;
        let trips = self.1;
        let panels = root.split_evenly((1, trips.len()));
        let colours = ARCHITECTURE_COLOURS;
        for (area, &trip) in panels.iter().zip(trips) {
            let rows: Vec<_> = self.0.iter().filter(|r| r.delay_ms == trip).collect();
            let bins = || rows.iter().flat_map(|r| r.map.iter());
            let x0 = bins().map(|b| b.at_mm).fold(f64::INFINITY, f64::min);
            let x1 = bins().map(|b| b.at_mm).fold(f64::NEG_INFINITY, f64::max);
            let y1 = bins().flat_map(|b| [b.hand_n, b.tissue_n]).flatten().fold(0.1f64, f64::max) * 1.15;
            if !(x0.is_finite() && x1 > x0) {
                continue;
            }
            let mut chart = ChartBuilder::on(area)
                .caption(format!("round trip {trip:.0} ms"), ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, 0.0..y1)
                .map_err(plot::err)?;
            chart
                .configure_mesh()
                .x_desc("along the sweep (mm)")
                .y_desc("force (N at the tool)")
                .draw()
                .map_err(plot::err)?;
            if let Some(r) = rows.first() {
                let x = r.inclusion_mm;
                chart
                    .draw_series(LineSeries::new([(x, 0.0), (x, y1)], BLACK.stroke_width(1)))
                    .map_err(plot::err)?
                    .label("the vessel's centre")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
                let tissue: Vec<(f64, f64)> = r.map.iter().filter_map(|b| b.tissue_n.map(|v| (b.at_mm, v))).collect();
                let grey = RGBColor(120, 120, 120);
                chart
                    .draw_series(LineSeries::new(tissue, grey.stroke_width(3)))
                    .map_err(plot::err)?
                    .label(format!("the tissue on the tool ({})", r.architecture))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(3)));
            }
            for (k, r) in rows.iter().enumerate() {
                let c = colours[k % colours.len()];
                let pts: Vec<(f64, f64)> = r.map.iter().filter_map(|b| b.hand_n.map(|v| (b.at_mm, v))).collect();
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(plot::err)?
                    .label(format!("hand, {}{}", r.architecture, if r.found { "" } else { " (not found)" }))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                if let Some(h) = r.hand {
                    chart.draw_series([Circle::new((h.at_mm, h.peak_n), 5, c.filled())]).map_err(plot::err)?;
                }
            }
            chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(plot::err)?;
        }
        Ok(())
    }
}

/// `experiment needle`.
fn needle(robot: &Robot, name: &str, args: &ScenarioArgs) -> Result<(), String> {
    use fulcrum_sim::needle as ne;
    let c = &args.common;
    let sc = args.scenario(robot, fulcrum_sim::needle::SCENARIO)?;
    let archs = fulcrum_sim::delay_sweep::ARCHITECTURES;
    let trips: &[f64] = if c.quick { &[0.0, 150.0] } else { &ne::ROUND_TRIPS_MS };
    let bar = experiment_bar(archs.len() * trips.len(), c.json);
    let rows = ne::needle(robot, &sc, &archs, trips, |d, _| bar.set_position(d as u64))?;
    bar.finish_and_clear();
    let doc = json!({ "robot": name, "scenario": sc.name, "force_jnd": ne::FORCE_JND,
        "least_felt_drop_n": ne::LEAST_FELT_DROP, "drop_window_ms": ne::DROP_WINDOW * 1e3, "rows": rows });
    let mut files = write(c, "needle", &doc, Some(&NeedleFigure(&rows)))?;
    let drop = |d: &Option<ne::Drop>| {
        d.map_or("-".to_string(), |d| format!("{:.2} → {:.2} N ({:.0} %)", d.peak_n, d.after_n, d.fraction * 100.0))
    };
    let opt = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    let table = md_table(
        &[
            "architecture",
            "round trip (ms)",
            "puncture: the tissue's force",
            "depth (mm)",
            "the hand's force",
            "transmitted",
            "felt",
            "after (ms)",
            "plunge (mm)",
            "chatter (N)",
            "largest at the hand (N)",
            "safety stops",
        ],
        rows.iter().map(|r| {
            vec![
                format!("`{}`", r.architecture),
                format!("{}", r.delay_ms),
                drop(&r.puncture),
                opt(r.puncture_depth_mm, 1),
                drop(&r.hand),
                r.transmitted.map_or("-".to_string(), |v| format!("{:.0} %", v * 100.0)),
                if r.felt { "yes" } else { "**no**" }.to_string(),
                opt(r.felt_after_ms.filter(|_| r.felt), 0),
                opt(r.plunge_mm, 2),
                opt(r.chatter_n, 2),
                format!("{:.2}{}", r.max_hand_force_n, if r.hand_saturated { " (saturated)" } else { "" }),
                r.safety_stops.to_string(),
            ]
        }),
    );
    let text = format!(
        "# Needle insertion: {name}, {}\n\nThe puncture is the largest fall of the tissue's force over the insertion, \
         the hand's the largest fall of its force over the force scale that began from just before it to {:.0} ms after \
         its feedback reached the master; each fall measured over {:.0} ms; transmitted: the hand's fall over the \
         tissue's. Felt: the hand's force fell by {:.0} % of its value at the puncture (after: how long that took), and \
         by at least {:.2} N at the hand. \
         Plunge: how much farther the needle went in the {:.0} ms after the puncture than in the {:.0} ms before; \
         chatter: the tissue's force's standard deviation over the half second after the fall (stick and slip). \
         (docs/teleoperation.md). Plot: `needle.png`.\n\n{table}",
        sc.name,
        ne::FELT_WITHIN * 1e3,
        ne::DROP_WINDOW * 1e3,
        ne::FORCE_JND * 100.0,
        ne::LEAST_FELT_DROP,
        ne::PLUNGE_WINDOW * 1e3,
        ne::PLUNGE_WINDOW * 1e3,
    );
    files.push(report(c, "needle", &text)?);
    if c.json {
        return print_json(&doc);
    }
    print!("{text}");
    done(&files);
    Ok(())
}

/// The forces around the puncture: one panel per architecture, the tissue's force at no delay and
/// the hand's at every round trip, from half a second before the puncture to a second after.
struct NeedleFigure<'a>(&'a [fulcrum_sim::needle::NeedleRow]);

impl plot::Figure for NeedleFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root
            .titled("Needle insertion: the puncture in the tissue's force and as the hand feels it", ("sans-serif", 24))
            .map_err(plot::err)?;
        let mut archs: Vec<&str> = vec![];
        for r in self.0 {
            if !archs.contains(&r.architecture) {
                archs.push(r.architecture);
            }
        }
        let panels = root.split_evenly((archs.len().div_ceil(3).max(1), 3.min(archs.len().max(1))));
        let colours = [BLUE, GREEN, MAGENTA, RED, CYAN, ORANGE];
        for (area, arch) in panels.iter().zip(&archs) {
            let rows: Vec<_> = self.0.iter().filter(|r| r.architecture == *arch).collect();
            // The time axis around the puncture of the run without delay (the first one).
            let Some(at) = rows.iter().find_map(|r| r.puncture.map(|p| p.at_s)) else { continue };
            let (x0, x1) = (at - 0.5, at + 1.0);
            let near = || rows.iter().flat_map(|r| r.trace.iter()).filter(|p| p.t_s >= x0 && p.t_s <= x1);
            let y1 = near().flat_map(|p| [p.tissue_n, p.hand_n]).fold(0.1f64, f64::max) * 1.15;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("`{arch}`"), ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d((x0 - at) * 1e3..(x1 - at) * 1e3, 0.0..y1)
                .map_err(plot::err)?;
            chart
                .configure_mesh()
                .x_desc("from the puncture (ms)")
                .y_desc("force (N at the tool)")
                .draw()
                .map_err(plot::err)?;
            let grey = RGBColor(120, 120, 120);
            if let Some(r) = rows.first() {
                let pts: Vec<(f64, f64)> = r
                    .trace
                    .iter()
                    .filter(|p| p.t_s >= x0 && p.t_s <= x1)
                    .map(|p| ((p.t_s - at) * 1e3, p.tissue_n))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, grey.stroke_width(3)))
                    .map_err(plot::err)?
                    .label(format!("the tissue on the needle ({} ms)", r.delay_ms))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(3)));
            }
            for (k, r) in rows.iter().enumerate() {
                let c = colours[k % colours.len()];
                let pts: Vec<(f64, f64)> = r
                    .trace
                    .iter()
                    .filter(|p| p.t_s >= x0 && p.t_s <= x1)
                    .map(|p| ((p.t_s - at) * 1e3, p.hand_n))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(plot::err)?
                    .label(format!("hand, {} ms{}", r.delay_ms, if r.felt { "" } else { " (not felt)" }))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            }
            chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(plot::err)?;
        }
        Ok(())
    }
}

/// `experiment transparency`.
fn transparency(robot: &Robot, name: &str, c: &Common) -> Result<(), String> {
    use fulcrum_sim::transparency as tr;
    let freqs: &[f64] = if c.quick { &[0.2, 1.0, 5.0] } else { &tr::FREQUENCIES_HZ };
    let archs = fulcrum_sim::delay_sweep::ARCHITECTURES;
    let total =
        archs.len() * (fulcrum_plant::literature::MATERIALS.len() * freqs.len() + 1 + tr::STIFFNESS_CHANGES.len());
    let bar = experiment_bar(total, c.json);
    let t = tr::transparency(robot, &archs, freqs, |d, _| bar.set_position(d as u64))?;
    bar.finish_and_clear();
    let doc = json!({ "robot": name, "amplitude_mm": tr::AMPLITUDE * 1e3, "tolerance": tr::TOLERANCE,
        "judged_up_to_hz": tr::JUDGED_UP_TO_HZ, "stiffness_jnd": tr::STIFFNESS_JND, "stiffness_hz": tr::STIFFNESS_HZ,
        "judged_material": t.judged_material, "verdicts": t.verdicts, "stiffness": t.stiffness, "rows": t.rows });
    let mut files = write(c, "transparency", &doc, Some(&TransparencyFigure(&t)))?;
    let mut header = vec!["architecture".to_string()];
    header.extend(freqs.iter().map(|f| format!("{f} Hz")));
    header.push(format!("worst error to {} Hz", tr::JUDGED_UP_TO_HZ));
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let ratios = md_table(
        &header,
        t.verdicts.iter().map(|v| {
            let mut row = vec![format!("`{}`", v.architecture)];
            row.extend(freqs.iter().map(|f| {
                t.rows
                    .iter()
                    .find(|r| {
                        r.architecture == v.architecture && r.material == t.judged_material && r.frequency_hz == *f
                    })
                    .map_or("-".into(), |r| format!("{:.2} ({:+.1})", r.ratio, r.phase_rad))
            }));
            row.push(format!("{:.2}", v.worst_ratio_error));
            row
        }),
    );
    let changes = md_table(
        &["architecture", "stiffer by", "at the tip", "at the hand", "shows"],
        t.stiffness.iter().map(|s| {
            vec![
                format!("`{}`", s.architecture),
                format!("{:.0} %", s.change * 100.0),
                format!("{:+.1} %", s.environment_change * 100.0),
                format!("{:+.1} %", s.hand_change * 100.0),
                if s.shows { "yes" } else { "no" }.to_string(),
            ]
        }),
    );
    let text = format!(
        "# Transparency: {name}, on {}\n\nPressed into the tissue, the handle moved {:.1} mm along the press. The impedance felt at \
         the hand over the tissue's, over motion x force scale (1: ideal), and in brackets its phase (rad); transparent: within \
         {:.0} % up to {} Hz (docs/teleoperation.md). Every cited tissue set is in `transparency.json`; plot: \
         `transparency.png`.\n\n{ratios}\nA stiffer tissue at {} Hz; it shows when the felt impedance rises by at least {:.0} %.\n\n{changes}",
        t.judged_material,
        tr::AMPLITUDE * 1e3,
        tr::TOLERANCE * 100.0,
        tr::JUDGED_UP_TO_HZ,
        tr::STIFFNESS_HZ,
        tr::STIFFNESS_JND * 100.0
    );
    files.push(report(c, "transparency", &text)?);
    if c.json {
        return print_json(&doc);
    }
    print!("{text}");
    done(&files);
    Ok(())
}

/// The transmitted impedance over the tissue's against frequency on the judged tissue, a line per
/// architecture, magnitude and phase.
struct TransparencyFigure<'a>(&'a fulcrum_sim::transparency::Transparency);

impl plot::Figure for TransparencyFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let t = self.0;
        let root = root
            .titled(
                &format!(
                    "Transparency on {}: the impedance felt at the hand over the tissue's (0 dB: ideal)",
                    t.judged_material
                ),
                ("sans-serif", 24),
            )
            .map_err(plot::err)?;
        let panels = root.split_evenly((2, 1));
        let rows: Vec<_> = t.rows.iter().filter(|r| r.material == t.judged_material).collect();
        let f0 = rows.iter().map(|r| r.frequency_hz).fold(f64::INFINITY, f64::min);
        let f1 = rows.iter().map(|r| r.frequency_hz).fold(0.0f64, f64::max);
        if !(f0.is_finite() && f1 > f0) {
            return Ok(());
        }
        let colours = ARCHITECTURE_COLOURS;
        let db: Vec<f64> = rows.iter().map(|r| r.ratio_db).filter(|v| v.is_finite()).collect();
        let (lo, hi) =
            (db.iter().copied().fold(-3.0f64, f64::min) - 3.0, db.iter().copied().fold(3.0f64, f64::max) + 3.0);
        for (k, area) in panels.iter().enumerate() {
            let (y0, y1, desc) = if k == 0 { (lo, hi, "felt / tissue (dB)") } else { (-3.2, 3.2, "phase (rad)") };
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d((f0 * 0.9..f1 * 1.1).log_scale(), y0..y1)
                .map_err(plot::err)?;
            chart.configure_mesh().x_desc("frequency (Hz)").y_desc(desc).draw().map_err(plot::err)?;
            for (i, v) in t.verdicts.iter().enumerate() {
                let c = colours[i % colours.len()];
                let pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.architecture == v.architecture)
                    .map(|r| (r.frequency_hz, if k == 0 { r.ratio_db } else { r.phase_rad }))
                    .filter(|p| p.1.is_finite())
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                    .map_err(plot::err)?
                    .label(v.architecture)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, c.filled()))).map_err(plot::err)?;
            }
            if k == 0 {
                let band = 20.0 * (1.0 + fulcrum_sim::transparency::TOLERANCE).log10();
                for y in [band, -band] {
                    chart
                        .draw_series(LineSeries::new([(f0 * 0.9, y), (f1 * 1.1, y)], BLACK.stroke_width(1)))
                        .map_err(plot::err)?;
                }
                chart
                    .configure_series_labels()
                    .border_style(BLACK)
                    .background_style(WHITE)
                    .draw()
                    .map_err(plot::err)?;
            }
        }
        Ok(())
    }
}
