//! `fulcrum identify`: the twin's parameters fitted to a robot's log (`fulcrum_sim::identify`).

use std::path::{Path, PathBuf};

use clap::Args;
use fulcrum_control::SERVO_JOINTS;
use fulcrum_kinematics::RobotDescription;
use fulcrum_sim::identify::{self, Identification};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot;

#[derive(Args)]
pub struct IdentifyArgs {
    /// An MCAP log of the robot: `fulcrum sim`'s, `fulcrum slave --log`'s, or a robot's own with
    /// the same topics (`/slave/setpoint_js`, `/slave/measured_js`, `/slave/operating_state`).
    log: PathBuf,
    /// The robot-file parameters to fit, by dotted key, comma separated (e.g.
    /// `plant.linear_joint.load.coulomb_friction,plant.roll.viscous_friction`).
    #[arg(long, value_delimiter = ',', required = true, value_name = "KEY[,KEY...]")]
    params: Vec<String>,
    /// The robot file to write with the fitted values (its comments kept); the plot goes beside it.
    #[arg(long, default_value = "out/identify/robot.toml", value_name = "FILE.toml")]
    out: PathBuf,
    /// One JSON document on stdout.
    #[arg(long)]
    json: bool,
}

/// The robot file's text: the given file's, or the built-in robot's.
fn robot_text(robot_file: Option<&Path>) -> Result<String, String> {
    match robot_file {
        Some(p) => std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display())),
        None => Ok(fulcrum_kinematics::description::BERKELEY_UCSF_1999.to_string()),
    }
}

/// The robot file's text with the fitted values put at their keys, comments and layout kept.
fn fitted_text(text: &str, id: &Identification) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("the robot file: {e}"))?;
    for p in &id.params {
        let Some(v) = p.value else { continue };
        let mut item = doc.as_item_mut();
        for part in p.key.split('.') {
            item = item.get_mut(part).ok_or_else(|| format!("{}: not in the robot file", p.key))?;
        }
        let decor = item.as_value().map(|v| v.decor().clone());
        *item = toml_edit::value(v);
        if let (Some(d), Some(value)) = (decor, item.as_value_mut()) {
            *value.decor_mut() = d;
        }
    }
    Ok(doc.to_string())
}

pub fn run(robot: &RobotDescription, robot_file: Option<&Path>, a: &IdentifyArgs) -> Result<(), String> {
    let bytes = std::fs::read(&a.log).map_err(|e| format!("{}: {e}", a.log.display()))?;
    if let Some(note) = fulcrum_sim::record::incomplete_note(&bytes) {
        eprintln!("{}: {note}", a.log.display());
    }
    let log = identify::read_log(&bytes).map_err(|e| format!("{}: {e}", a.log.display()))?;
    // The keys are checked before the first replay.
    identify::params(robot, &a.params).map_err(|e| e.to_string())?;
    let text = robot_text(robot_file)?;
    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template("{spinner} {msg}").map_err(|e| e.to_string())?);
    bar.set_message(format!("fitting {} to {} cycles", a.params.join(", "), log.setpoint.len()));
    let progress = |n: usize| bar.set_message(format!("fitting {}: replay {n}", a.params.join(", ")));
    let id = identify::identify(robot, &log, &a.params, &progress).map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    let dir = a.out.parent().map(Path::to_path_buf).unwrap_or_default();
    if !dir.as_os_str().is_empty() {
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let fitted = fitted_text(&text, &id)?;
    // The written file must load as the robot it describes.
    let check = RobotDescription::from_toml_str(&fitted, &a.out.display().to_string()).map_err(|e| e.to_string())?;
    fulcrum_sim::checked_robot(check)?;
    std::fs::write(&a.out, fitted).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let stem = a.out.with_file_name(format!(
        "{}-fit",
        a.out.file_stem().map_or("identify".into(), |s| s.to_string_lossy().into_owned())
    ));
    let title = a.log.file_name().map_or("log".into(), |s| s.to_string_lossy().into_owned());
    let files = plot::png_and_svg(&stem, (1400, 1400), &FitFigure { log: &log, id: &id, title: &title })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&id).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!("fitted {} cycles of {} ({} replays, {})", id.cycles, a.log.display(), id.replays, id.termination);
    println!("\n  {:<48} {:>12} {:>12} {:>27}", "parameter", "initial", "fitted", "95 % interval");
    for p in &id.params {
        match (p.value, p.ci95) {
            (Some(v), Some([lo, hi])) => {
                println!("  {:<48} {:>12.4e} {:>12.4e}   [{lo:.4e}, {hi:.4e}]", p.key, p.initial, v)
            }
            _ => println!(
                "  {:<48} {:>12.4e} {:>12}   not identifiable: {}",
                p.key,
                p.initial,
                "-",
                p.why_not.as_deref().unwrap_or("")
            ),
        }
    }
    println!(
        "\n  residual (RMS, each joint in units of its logged tracking error): {:.4} before, {:.4} after",
        id.residual_before, id.residual_after
    );
    for (name, j) in &id.joints {
        println!("  {name:<8} {:>10.4} {:<3} -> {:>10.4} {}", j.before, j.unit, j.after, j.unit);
    }
    println!("\nwrote {} and {}, {}", a.out.display(), files[0].display(), files[1].display());
    Ok(())
}

/// The log's measurements beside the twin's before and after the fit, every joint.
struct FitFigure<'a> {
    log: &'a identify::Log,
    id: &'a Identification,
    title: &'a str,
}

impl plot::Figure for FitFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = root
            .titled(
                &format!("Identification: {} (log black, twin before the fit dashed grey, after blue)", self.title),
                ("sans-serif", 26),
            )
            .map_err(plot::err)?;
        let panels = root.split_evenly((4, 2));
        let n = self.log.measured.len();
        let step = (n / 3000).max(1);
        let idx: Vec<usize> = (0..n).step_by(step).collect();
        for (k, area) in panels.iter().enumerate().take(7) {
            let (unit, f) = fulcrum_sim::metrics::unit(k);
            let series = |v: &[[f64; 7]]| -> Vec<(f64, f64)> {
                idx.iter().map(|&i| (i as f64 * self.log.dt, v[i][k] * f)).collect()
            };
            let (log, before, after) =
                (series(&self.log.measured), series(&self.id.sim_before.measured), series(&self.id.sim_after.measured));
            let (lo, hi) = log
                .iter()
                .chain(&before)
                .chain(&after)
                .filter(|p| p.1.is_finite())
                .fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p.1), h.max(p.1)));
            let (lo, hi) = if lo <= hi { (lo, hi) } else { (-1.0, 1.0) };
            let pad = ((hi - lo) * 0.08).max(1e-3);
            let t1 = (n as f64 * self.log.dt).max(1e-3);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{} ({unit})", SERVO_JOINTS[k]), ("sans-serif", 20))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t1, (lo - pad)..(hi + pad))
                .map_err(plot::err)?;
            chart
                .configure_mesh()
                .x_desc("t after homing (s)")
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(plot::err)?;
            for run in plot::finite_runs(&log) {
                chart.draw_series(LineSeries::new(run.iter().copied(), BLACK.stroke_width(2))).map_err(plot::err)?;
            }
            for run in plot::finite_runs(&before) {
                chart
                    .draw_series(DashedLineSeries::new(
                        run.iter().copied(),
                        6,
                        4,
                        RGBColor(150, 150, 150).stroke_width(2),
                    ))
                    .map_err(plot::err)?;
            }
            for run in plot::finite_runs(&after) {
                chart.draw_series(LineSeries::new(run.iter().copied(), BLUE.stroke_width(1))).map_err(plot::err)?;
            }
        }
        Ok(())
    }
}
