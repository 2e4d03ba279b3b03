//! `fulcrum`: the command line of the laparoscopic telesurgical workstation stack.

mod alloc;
mod bench;
mod experiment_cmd;
mod kin;
mod plot;
mod safety_cmd;
mod sim_cmd;
mod workspace_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use fulcrum_kinematics::{Robot, RobotDescription};

#[global_allocator]
static GLOBAL: alloc::Counting = alloc::Counting;

/// fulcrum: control and simulation of a master-slave laparoscopic telesurgical workstation
/// (Cavusoglu, Tendick, Cohn, Sastry, IEEE T-RA 1999).
#[derive(Parser)]
#[command(name = "fulcrum", version, about, long_about = None)]
struct Cli {
    /// Robot description (TOML). Default: the built-in 1999 robot (robots/berkeley-ucsf-1999.toml).
    #[arg(long, global = true, value_name = "FILE")]
    robot: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Kinematics: describe the robot, or batch forward and inverse kinematics (JSON lines).
    Kin {
        #[command(subcommand)]
        command: kin::KinCommand,
    },
    /// Workspace of the gross positioning stage (Fig. 9): size, singularity check, precision, plots.
    Workspace(workspace_cmd::WorkspaceArgs),
    /// The paper's open-loop experiments on the simulated plant (Sec. IV-A, Tables I-II).
    Experiment {
        #[command(subcommand)]
        command: experiment_cmd::ExperimentCommand,
    },
    /// The main job: master-slave teleoperation in closed loop on a scenario (Sec. V), with the
    /// eq. (44) table, Fig. 13 plots, a report and an MCAP log.
    Sim(sim_cmd::SimArgs),
    /// Safety: the fault campaign, and the force limiter against the tissue models.
    Safety {
        #[command(subcommand)]
        command: safety_cmd::SafetyCommand,
    },
    /// Redraws the tracking plots of a `fulcrum sim` MCAP log.
    Plot(sim_cmd::PlotArgs),
    /// Speed of the kinematics, plant and control cycle (ns per call), heap allocations per call,
    /// and the simulation's real-time factor.
    Bench(bench::BenchArgs),
}

fn load_robot(path: Option<&PathBuf>) -> Result<Robot, String> {
    let desc = match path {
        Some(p) => RobotDescription::from_file(p).map_err(|e| e.to_string())?,
        None => RobotDescription::berkeley_ucsf_1999(),
    };
    // A [plant] section, when there is one, is checked at load too: a bad physical parameter or an
    // unstable step is reported before any command runs.
    if desc.plant.is_some() {
        fulcrum_plant::Plant::new(&desc).map_err(|e| e.to_string())?;
    }
    if desc.safety.is_some() {
        fulcrum_safety::SafetyDescription::from_table(desc.safety.as_ref()).map_err(|e| e.to_string())?;
    }
    if desc.control.is_some() {
        fulcrum_control::ControlDescription::from_table(desc.control.as_ref()).map_err(|e| e.to_string())?;
    }
    Ok(Robot::new(desc))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let robot = match load_robot(cli.robot.as_ref()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Kin { command } => kin::run(&robot, command),
        Command::Workspace(args) => workspace_cmd::run(&robot, &args),
        Command::Experiment { command } => experiment_cmd::run(&robot, command),
        Command::Sim(args) => sim_cmd::run(&robot, &args),
        Command::Plot(args) => sim_cmd::plot_log(&args),
        Command::Safety { command } => safety_cmd::run(&robot, command),
        Command::Bench(args) => bench::run(&robot, &args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
