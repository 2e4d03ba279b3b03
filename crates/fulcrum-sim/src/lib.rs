//! The workstation assembled from its blocks (Fig. 11 and 12 of Cavusoglu et al., IEEE T-RA
//! 1999), and what runs it:
//!
//! - [`workstation`]: the assembled models, the state of the whole workstation as one value, and
//!   the deterministic multi-rate cycle (servo and teleoperation at 1 kHz, the plant at 10 kHz);
//! - [`scenario`]: surgeon motion, scripted (`scenarios/`) or recorded ([`jigsaws`]);
//! - [`mod@run`]: a session (enable, home, engage, motion) and its summary, as in Sec. V;
//! - [`metrics`]: RMS tracking error and latency per joint, eq. (44);
//! - [`record`]: the MCAP log of every servo cycle;
//! - [`remote`]: each side's cycle as a process of its own, when the link is a network;
//! - [`identify`]: the twin's physical parameters fitted to a robot's logs;
//! - [`safety`]: the workstation with its heartbeat watchdog, safety monitor, force limiter, tissue
//!   contact and injected faults; [`campaign`]: the fault campaign;
//! - [`setup`] and [`bimanual`]: several arms in one patient, each through its port, in one loop.

pub mod bimanual;
pub mod campaign;
pub mod delay_sweep;
pub mod experiments;
pub mod identify;
pub mod jigsaws;
pub mod lockstep;
mod log_writer;
pub mod metrics;
pub mod needle;
pub mod palpation;
pub mod record;
pub mod remote;
pub mod run;
pub mod safety;
pub mod scenario;
pub mod schemas;
pub mod setup;
pub mod sweep;
pub mod transparency;
pub mod workstation;

pub use run::{RunOptions, RunOutput, Summary, run};

/// A robot description checked as every command checks it at load: its kinematic part (already
/// validated when it was read), then its `[plant]` (every parameter in its plausible range, every
/// mode stable at the step), `[control]`, `[safety]` and `[link]` sections when present. The error names the
/// dotted key and the value.
pub fn checked_robot(desc: fulcrum_kinematics::RobotDescription) -> Result<fulcrum_kinematics::Robot, String> {
    if desc.plant.is_some() {
        fulcrum_plant::Plant::new(&desc).map_err(|e| e.to_string())?;
    }
    if desc.safety.is_some() {
        fulcrum_safety::SafetyDescription::from_table(desc.safety.as_ref()).map_err(|e| e.to_string())?;
    }
    if desc.control.is_some() {
        fulcrum_control::ControlDescription::from_table(desc.control.as_ref()).map_err(|e| e.to_string())?;
    }
    if desc.link.is_some() {
        fulcrum_link::LinkDescription::from_table(desc.link.as_ref()).map_err(|e| e.to_string())?;
    }
    Ok(fulcrum_kinematics::Robot::new(desc))
}
/// The robot a command runs: the file at `path`, or the built-in 1999 robot
/// (`robots/berkeley-ucsf-1999.toml`), every section checked by [`checked_robot`].
pub fn load_robot(path: Option<&std::path::Path>) -> Result<fulcrum_kinematics::Robot, String> {
    let desc = match path {
        Some(p) => fulcrum_kinematics::RobotDescription::from_file(p).map_err(|e| e.to_string())?,
        None => fulcrum_kinematics::RobotDescription::berkeley_ucsf_1999(),
    };
    checked_robot(desc)
}

/// The value at a dotted key of a robot file's raw sections (`plant.roll.line.length`), mutable,
/// for a key under one of `sections` (of `plant`, `control`, `safety`, `link`); the error says why
/// there is none, naming the first part of the key that is missing.
pub fn value_at_mut<'a>(
    d: &'a mut fulcrum_kinematics::RobotDescription,
    key: &str,
    sections: &[&str],
) -> Result<&'a mut toml::Value, String> {
    let mut parts = key.split('.');
    let section = parts.next().unwrap_or_default();
    if !sections.contains(&section) {
        return Err(format!(
            "only keys under {} are taken here; `{section}` is not one of them",
            sections.iter().map(|s| format!("`{s}.`")).collect::<Vec<_>>().join(" or ")
        ));
    }
    let table = match section {
        "plant" => d.plant.as_mut(),
        "control" => d.control.as_mut(),
        "safety" => d.safety.as_mut(),
        "link" => d.link.as_mut(),
        _ => None,
    };
    let mut table = table.ok_or_else(|| format!("the robot file has no [{section}] section"))?;
    let rest: Vec<&str> = parts.collect();
    let Some((last, path)) = rest.split_last() else {
        return Err(format!("a key names a value inside its section, e.g. {section}.<table>.<name>"));
    };
    let mut walked = section.to_string();
    for p in path {
        walked = format!("{walked}.{p}");
        table = table
            .get_mut(*p)
            .and_then(|v| v.as_table_mut())
            .ok_or_else(|| format!("the robot file has no table `{walked}`"))?;
    }
    table.get_mut(*last).ok_or_else(|| "the robot file has no such key".to_string())
}

/// `f` of every job, in parallel on rayon's current pool, in the jobs' order; `progress(done,
/// total)` after each. The first error ends it.
pub fn in_parallel<J: Send, R: Send>(
    jobs: Vec<J>,
    progress: impl Fn(usize, usize) + Sync,
    f: impl Fn(J) -> Result<R, String> + Sync,
) -> Result<Vec<R>, String> {
    use rayon::prelude::*;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    jobs.into_par_iter()
        .map(|job| {
            let r = f(job)?;
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
            Ok(r)
        })
        .collect()
}

/// `f(architecture, round_trip_ms)` for every architecture at every round trip, in parallel
/// ([`in_parallel`]); the results in the order architecture, round trip. The force-feedback
/// experiments' grid.
pub fn each_architecture_and_round_trip<R: Send>(
    architectures: &[fulcrum_control::force_feedback::Architecture],
    round_trips_ms: &[f64],
    progress: impl Fn(usize, usize) + Sync,
    f: impl Fn(fulcrum_control::force_feedback::Architecture, f64) -> Result<R, String> + Sync,
) -> Result<Vec<R>, String> {
    let jobs: Vec<_> = architectures.iter().flat_map(|a| round_trips_ms.iter().map(move |d| (*a, *d))).collect();
    in_parallel(jobs, progress, |(a, d)| f(a, d))
}

/// Runs `f` with rayon's parallel work on `jobs` threads (`None`: one per core, rayon's global
/// pool). The campaign and the sweep run their trials on the pool they are called in.
pub fn on_threads<T: Send>(jobs: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T, String> {
    match jobs {
        None => Ok(f()),
        Some(0) => Err("--jobs 0: at least one thread runs the trials".into()),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| pool.install(f))
            .map_err(|e| format!("a pool of {n} threads: {e}")),
    }
}

pub use scenario::Scenario;
pub use workstation::{Workstation, WorkstationState};
