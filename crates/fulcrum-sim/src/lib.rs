//! The workstation assembled from its blocks (Fig. 11 and 12 of Cavusoglu et al., IEEE T-RA
//! 1999), and what runs it:
//!
//! - [`workstation`]: the assembled models, the state of the whole workstation as one value, and
//!   the deterministic multi-rate cycle (servo and teleoperation at 1 kHz, the plant at 10 kHz);
//! - [`scenario`]: surgeon motion, scripted (`scenarios/`) or recorded ([`jigsaws`]);
//! - [`mod@run`]: a session (enable, home, engage, motion) and its summary, as in Sec. V;
//! - [`metrics`]: RMS tracking error and latency per joint, eq. (44);
//! - [`record`]: the MCAP log of every servo cycle;
//! - [`safety`]: the workstation with its heartbeat watchdog, safety monitor, force limiter, tissue
//!   contact and injected faults; [`campaign`]: the fault campaign.

pub mod campaign;
pub mod experiments;
pub mod jigsaws;
pub mod metrics;
pub mod record;
pub mod run;
pub mod safety;
pub mod scenario;
pub mod workstation;

pub use run::{RunOptions, RunOutput, Summary, run};
pub use scenario::Scenario;
pub use workstation::{Workstation, WorkstationState};
