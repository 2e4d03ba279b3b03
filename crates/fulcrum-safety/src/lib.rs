//! Safety of the laparoscopic telesurgical workstation (Cavusoglu et al., IEEE T-RA 1999, Sec.
//! II-B, V, VI-B and Fig. 11):
//!
//! - [`watchdog`]: the heartbeat: no beat, no power, latched;
//! - [`monitor`]: the independent safety monitor, with its own sensors, limits and kinematics, and
//!   its graded responses (clamp, pause, stop);
//! - [`description`]: the `[safety]` section of the robot description.

pub mod description;
pub mod monitor;
pub mod watchdog;

pub use description::{SafetyDescription, SafetyDescriptionError};
pub use monitor::{Check, MonitorInput, MonitorState, Response, SafetyEvent, SafetyMonitor, Verdict};
pub use watchdog::{Heartbeat, RealtimeWatchdog, Watchdog, WatchdogState};
