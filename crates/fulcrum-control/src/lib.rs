//! Controllers of the laparoscopic telesurgical workstation (Cavusoglu et al., IEEE T-RA 1999,
//! Sec. IV-B), written as pure blocks: a model (gains) and a state value, one step function.
//!
//! - [`description`]: the `[control]` section of the robot description (rates, gains, mapping).
//! - [`force_feedback`]: the force loop of Fig. 11: position-error and position-force feedback
//!   rendered on the master, and the energy through the teleoperator's two ports.
//! - [`force_limit`]: the local force limiter of Sec. VI-B (position control until contact,
//!   force regulation at the bound).
//! - [`servo`]: the bank of joint servos of the slave, in one step.
//! - [`pid`]: the joint servo: PID with derivative on the filtered measurement, an integral with
//!   anti-windup saturation, output saturation, and a dead-band on the error (for the backlash of
//!   the linear joints).
//! - [`state`]: the operating states of CRTK (DISABLED, ENABLED, PAUSED, FAULT), homing, and the
//!   refusals of commands that do not apply.
//! - [`supervisory`]: the supervisory mode's motion to a goal (`move_cp`), the slave's and the
//!   master's phantom's.
//! - [`teleop`]: the master-to-slave mapping: alignment, motion scaling, clutch, orientation
//!   alignment before engaging, and the clamping of unreachable setpoints.

pub mod description;
pub mod force_feedback;
pub mod force_limit;
pub mod pid;
pub mod servo;
pub mod state;
pub mod supervisory;
pub mod teleop;

pub use description::{ControlDescription, ControlDescriptionError};
pub use pid::{PidGains, PidState};
pub use servo::{SERVO_JOINTS, ServoBank, ServoBankState};
pub use state::{Command, OperatingState, Refusal, StateMachine};
