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
//!   contact and injected faults; [`campaign`]: the fault campaign.

pub mod campaign;
pub mod experiments;
pub mod identify;
pub mod jigsaws;
pub mod metrics;
pub mod record;
pub mod remote;
pub mod run;
pub mod safety;
pub mod scenario;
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

pub use scenario::Scenario;
pub use workstation::{Workstation, WorkstationState};
