//! `fulcrum`: the command line of the laparoscopic telesurgical workstation stack.

mod alloc;
mod bench;
mod console;
mod experiment_cmd;
mod identify_cmd;
mod kin;
mod link_bench;
mod plot;
mod remote_cmd;
mod rt;
mod safety_cmd;
mod sim_cmd;
mod sweep_cmd;
mod workspace_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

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
    /// The link between the master side and the slave side: `pair` makes a pairing secret, `bench`
    /// measures its latency.
    Link {
        #[command(subcommand)]
        command: LinkCommand,
    },
    /// The robot side as a process of its own: the slave, its safety system and its simulated
    /// plant on the wall clock, taking commands over the network (Zenoh).
    Slave(remote_cmd::SlaveArgs),
    /// The console as a process of its own: the master device driven by a scenario, sending
    /// commands to a `fulcrum slave` over the network (Zenoh).
    Master(remote_cmd::MasterArgs),
    /// The operator console in the browser: the workstation live on the wall clock, driven from a
    /// web page (3D view, live plots, buttons, keyboard, emergency stop) over a WebSocket.
    Console(console::ConsoleArgs),
    /// Runs `fulcrum sim` sessions over a grid of robot-file values (by dotted key), scenarios and
    /// seeds, on every core: one CSV and JSON table of the summaries and a plot of chosen metrics.
    Sweep(sweep_cmd::SweepArgs),
    /// Fits robot-file parameters (by dotted key) to a robot's MCAP log: the log's setpoints
    /// replayed through the twin, its measurements matched by nonlinear least squares.
    Identify(identify_cmd::IdentifyArgs),
    /// Redraws the tracking plots of a `fulcrum sim` MCAP log.
    Plot(sim_cmd::PlotArgs),
    /// Speed of the kinematics, plant and control cycle (ns per call), heap allocations per call,
    /// and the simulation's real-time factor.
    Bench(bench::BenchArgs),
}

#[derive(Subcommand)]
enum LinkCommand {
    /// Writes a new pairing secret (32 random bytes, hexadecimal) to a file only its owner can
    /// read; both ends of a link are given the same file (`docs/link.md`).
    Pair {
        /// Where to write it (refused if it exists).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// One JSON document on stdout.
        #[arg(long)]
        json: bool,
    },
    /// One-way latency of commands and feedback between two processes on loopback, through
    /// Zenoh with the encoding and authentication in place, beside raw UDP measured the same way.
    Bench(link_bench::LinkBenchArgs),
    /// Prints the messages of one of an arm's key expressions as JSON lines, opened with the
    /// pairing secret: the slave's CRTK reports (`measured_js`, `setpoint_cp`, `operating_state`),
    /// its feedback (`measured_cp`) or the master's commands (`servo_cp`).
    Echo(remote_cmd::EchoArgs),
}

fn link(command: LinkCommand) -> Result<(), String> {
    match command {
        LinkCommand::Bench(a) => link_bench::run(&a),
        LinkCommand::Echo(a) => remote_cmd::echo(&a),
        LinkCommand::Pair { out, json } => {
            fulcrum_link::auth::pair(&out)?;
            if json {
                println!("{}", serde_json::json!({ "secret": out.display().to_string(), "mode": "600" }));
            } else {
                println!(
                    "wrote a pairing secret to {} (readable by its owner only); give both ends this file",
                    out.display()
                );
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let robot = match fulcrum_sim::load_robot(cli.robot.as_deref()) {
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
        Command::Sim(args) => sim_cmd::run(&robot, cli.robot.is_some(), &args),
        Command::Plot(args) => sim_cmd::plot_log(&args),
        Command::Identify(args) => identify_cmd::run(&robot.description, cli.robot.as_deref(), &args),
        Command::Slave(args) => remote_cmd::slave(&robot, cli.robot.is_some(), &args),
        Command::Master(args) => remote_cmd::master(&robot, cli.robot.is_some(), &args),
        Command::Link { command } => link(command),
        Command::Safety { command } => safety_cmd::run(&robot, command),
        Command::Bench(args) => bench::run(&robot, &args),
        Command::Console(args) => console::run(&robot, &args),
        Command::Sweep(args) => sweep_cmd::run(cli.robot.as_deref(), &args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod fuzz {
    //! The command line's numbers fed what a user could type: every flag that takes a number,
    //! through clap and through the command's own checks. Nothing panics, and every refusal names
    //! its flag. 100,000 command lines (`FULCRUM_FUZZ_CASES` for more).

    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn number(rng: &mut Pcg64) -> String {
        const ODD: [&str; 14] = [
            "nan",
            "inf",
            "-inf",
            "1e999",
            "-0",
            "",
            "abc",
            "0x10",
            "1,5",
            "1e-320",
            "18446744073709551616",
            "-1",
            "+3",
            " 2",
        ];
        match rng.random_range(0..6) {
            0 => ODD[rng.random_range(0..ODD.len())].to_string(),
            1 => format!("{:e}", 10f64.powf(rng.random_range(-20.0..20.0))),
            2 => format!("{}", rng.random_range(-1000i64..1000)),
            _ => format!("{}", rng.random_range(-100.0..100.0)),
        }
    }

    #[test]
    fn numbers_on_the_command_line_are_checked_and_refusals_name_the_flag() {
        let robot = fulcrum_kinematics::Robot::berkeley_ucsf_1999();
        let n: usize = std::env::var("FULCRUM_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000);
        let mut rng = Pcg64::seed_from_u64(11);
        let kinds = ["encoder_jump", "nan_reading", "nothing", ""];
        let (mut accepted, mut refused) = (0, 0);
        for _ in 0..n {
            let flag = rng.random_range(0..6);
            let value = match flag {
                2 => format!("{}@{}", kinds[rng.random_range(0..kinds.len())], number(&mut rng)),
                _ => number(&mut rng),
            };
            let (args, name): (Vec<&str>, &str) = match flag {
                0 => (vec!["fulcrum", "sim", "--duration", &value], "--duration"),
                1 => (vec!["fulcrum", "sim", "--seed", &value], "--seed"),
                2 => (vec!["fulcrum", "sim", "--fault", &value], "--fault"),
                3 => (vec!["fulcrum", "safety", "campaign", "--faults", &value], "--faults"),
                4 => (vec!["fulcrum", "safety", "campaign", "--seed", &value], "--seed"),
                _ => (vec!["fulcrum", "sim", "--scenario", "knot-tying", "--duration", &value], "--duration"),
            };
            let checked = match Cli::try_parse_from(&args) {
                Err(e) => Err(e.to_string()),
                Ok(Cli { command: Command::Sim(a), .. }) => sim_cmd::checked(&robot, &a).map(|_| ()),
                Ok(_) => Ok(()),
            };
            match checked {
                Ok(()) => accepted += 1,
                Err(e) => {
                    refused += 1;
                    assert!(e.contains(name), "{args:?}: the refusal does not name {name}: {e}");
                }
            }
        }
        eprintln!("command lines: {accepted} accepted, {refused} refused naming their flag");
        assert!(accepted > n / 10 && refused > n / 10, "{accepted} accepted, {refused} refused");
    }
}
