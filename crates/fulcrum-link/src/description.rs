//! The `[link]` section of a robot description.

use serde::{Deserialize, Serialize};

/// How the slave side supervises the link.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkDescription {
    /// No valid command for this long (s): the slave holds position and leaves teleoperation
    /// (PAUSED).
    pub pause_after: f64,
    /// No valid command for this long (s): FAULT.
    pub fault_after: f64,
    /// A command sent longer ago than this (s) is stale and dropped.
    pub staleness: f64,
}

/// Why the `[link]` section was refused.
#[derive(Debug, thiserror::Error)]
pub enum LinkDescriptionError {
    /// The section is missing.
    #[error("the robot description has no [link] section")]
    Missing,
    /// Unknown, missing or mistyped keys.
    #[error("robot description [link]: {0}")]
    Parse(String),
    /// A value out of range.
    #[error("robot description: `{key}` = {value}: {reason}")]
    Value {
        /// Dotted key.
        key: &'static str,
        /// The value.
        value: f64,
        /// Why.
        reason: &'static str,
    },
}

impl LinkDescription {
    /// Parses and validates the `[link]` table.
    pub fn from_table(table: Option<&toml::Table>) -> Result<Self, LinkDescriptionError> {
        let t = table.ok_or(LinkDescriptionError::Missing)?;
        let d: Self = fulcrum_kinematics::description::parse_section(t).map_err(LinkDescriptionError::Parse)?;
        let bad = |key, value, reason| Err(LinkDescriptionError::Value { key, value, reason });
        if !(d.pause_after >= 1e-3 && d.pause_after <= 10.0) {
            return bad("link.pause_after", d.pause_after, "must be within [0.001, 10] s");
        }
        if !(d.fault_after > d.pause_after && d.fault_after <= 60.0) {
            return bad("link.fault_after", d.fault_after, "must be above link.pause_after and at most 60 s");
        }
        if !(d.staleness >= 1e-3 && d.staleness <= d.fault_after) {
            return bad("link.staleness", d.staleness, "must be within [0.001 s, link.fault_after]");
        }
        Ok(d)
    }
}
