//! The operating states of CRTK (the Collaborative Robotics Toolkit convention of the dVRK and
//! other research robots): DISABLED, ENABLED, PAUSED, FAULT, with `is_homed` and `is_busy`.
//! Teleoperation engages only when ENABLED and homed; a command that does not apply in the current
//! state is refused with the state and the reason, and changes nothing.

use serde::Serialize;

/// A CRTK operating state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum OperatingState {
    /// Power off, nothing moves.
    Disabled,
    /// Powered and servoing.
    Enabled,
    /// Powered, holding position; commands from the operator are ignored.
    Paused,
    /// Stopped on a fault: power cut, latched until disabled.
    Fault,
}

impl OperatingState {
    /// The CRTK name: `DISABLED`, `ENABLED`, `PAUSED`, `FAULT`.
    pub fn crtk(self) -> &'static str {
        match self {
            Self::Disabled => "DISABLED",
            Self::Enabled => "ENABLED",
            Self::Paused => "PAUSED",
            Self::Fault => "FAULT",
        }
    }
}

impl std::fmt::Display for OperatingState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.crtk())
    }
}

/// A command to the state machine (CRTK names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// `enable`.
    Enable,
    /// `disable`: also the way out of FAULT, once the operator has seen it.
    Disable,
    /// `pause`.
    Pause,
    /// `resume`.
    Resume,
    /// `home`: starts homing (busy until [`StateMachine::homing_done`]).
    Home,
    /// `unhome`.
    Unhome,
    /// Engage teleoperation.
    Engage,
    /// Disengage teleoperation.
    Disengage,
}

/// Why a command was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error, Serialize)]
#[error("`{command:?}` refused in {state:?}: {reason}")]
pub struct Refusal {
    /// The command.
    pub command: Command,
    /// The state it was refused in.
    pub state: OperatingState,
    /// Why.
    pub reason: &'static str,
}

/// The operating state of one robot (master or slave).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct StateMachine {
    /// The operating state.
    pub state: OperatingState,
    /// Whether the joints are referenced.
    pub is_homed: bool,
    /// Whether a motion such as homing is in progress.
    pub is_busy: bool,
    /// Whether teleoperation is engaged.
    pub teleop_engaged: bool,
}

impl Default for StateMachine {
    fn default() -> Self {
        Self { state: OperatingState::Disabled, is_homed: false, is_busy: false, teleop_engaged: false }
    }
}

impl StateMachine {
    /// Applies a command, or refuses it and changes nothing.
    pub fn command(&mut self, c: Command) -> Result<(), Refusal> {
        use OperatingState::*;
        let refuse = |reason| Err(Refusal { command: c, state: self.state, reason });
        match (c, self.state) {
            (Command::Enable, Disabled) => self.state = Enabled,
            (Command::Enable, Enabled) => {}
            (Command::Enable, Paused) => return refuse("paused: resume instead"),
            (Command::Enable, Fault) => return refuse("in FAULT: disable first to acknowledge the fault"),
            (Command::Disable, _) => {
                self.state = Disabled;
                self.is_busy = false;
                self.teleop_engaged = false;
            }
            (Command::Pause, Enabled) => {
                self.state = Paused;
                self.teleop_engaged = false;
            }
            (Command::Pause, Paused) => {}
            (Command::Pause, _) => return refuse("only an enabled robot can pause"),
            (Command::Resume, Paused) => self.state = Enabled,
            (Command::Resume, _) => return refuse("only a paused robot can resume"),
            (Command::Home, Enabled) => {
                if self.teleop_engaged {
                    return refuse("teleoperation is engaged: disengage first");
                }
                self.is_busy = true;
            }
            (Command::Home, _) => return refuse("homing needs power: enable first"),
            (Command::Unhome, Enabled | Disabled) => {
                if self.teleop_engaged {
                    return refuse("teleoperation is engaged: disengage first");
                }
                self.is_homed = false;
            }
            (Command::Unhome, _) => return refuse("not while paused or in FAULT"),
            (Command::Engage, Enabled) => {
                if self.is_busy {
                    return refuse("busy (homing)");
                }
                if !self.is_homed {
                    return refuse("not homed: home first");
                }
                self.teleop_engaged = true;
            }
            (Command::Engage, Disabled) => return refuse("disabled: enable and home first"),
            (Command::Engage, Paused) => return refuse("paused: resume first"),
            (Command::Engage, Fault) => return refuse("in FAULT"),
            (Command::Disengage, _) => self.teleop_engaged = false,
        }
        Ok(())
    }

    /// Homing finished: the joints are referenced.
    pub fn homing_done(&mut self) {
        if self.is_busy && self.state == OperatingState::Enabled {
            self.is_busy = false;
            self.is_homed = true;
        }
    }

    /// A fault: power is cut and the state latches in FAULT until `disable`.
    pub fn fault(&mut self) {
        self.state = OperatingState::Fault;
        self.is_busy = false;
        self.teleop_engaged = false;
    }

    /// Whether the actuators may be powered.
    pub fn powered(&self) -> bool {
        matches!(self.state, OperatingState::Enabled | OperatingState::Paused)
    }
}
