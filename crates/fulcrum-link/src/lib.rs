//! The link between the two sides of the workstation (Fig. 11; Sec. VI-A, telesurgery under
//! time delay): what the surgeon's console (the master side) and the robot (the slave side) say
//! to each other, and how it crosses.
//!
//! - [`message`]: the two messages, named as CRTK names them: the master's `servo_cp` command
//!   (the handle pose, the grip, the clutch as a level) and the slave's feedback (its
//!   `operating_state`, `measured_cp`, `setpoint_cp`, and a refusal), with their versioned,
//!   compact binary encoding (`docs/link.md` gives the layout byte by byte);
//! - [`receiver`]: what a receiving end checks before it acts on a message (sequence, staleness,
//!   encoding) and counts;
//! - [`sim`]: the in-process transport on simulated time, with deterministic impairment (delay,
//!   jitter, loss, reordering, duplication), whose state is a plain value of the workstation's;
//! - [`auth`]: every frame authenticated (and encrypted) with an AEAD keyed from a pairing
//!   secret, against injected, modified and forged frames;
//! - [`clock`]: the offset between the two sides' clocks, measured from the exchanges as NTP
//!   does, so that freshness is judged on one clock across two machines;
//! - [`description`]: the `[link]` section of a robot file (supervision timeouts, staleness);
//! - `net` (feature `zenoh`): the network transport, the same frames over Zenoh between two
//!   processes.
//!
//! Both ends speak through [`Transport`]: the in-process transport here, a network one beside it;
//! the master and slave code is the same over either.

pub mod auth;
pub mod clock;
pub mod description;
pub mod message;
#[cfg(feature = "zenoh")]
pub mod net;
pub mod receiver;
pub mod sim;

pub use description::{LinkDescription, LinkDescriptionError};
pub use message::{
    DecodeError, FRAME_MAX, Feedback, MasterCommand, MeasuredJs, Message, OperatingStateReport, SetpointCp, SetpointJs,
    StateCommand, StateRequest,
};
pub use receiver::{Receiver, Rejection};

/// Which way a frame travels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Master side to slave side: commands.
    Command,
    /// Slave side to master side: feedback.
    Feedback,
}

/// One encoded frame, at most [`FRAME_MAX`] bytes, held without allocating.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    len: usize,
    bytes: [u8; FRAME_MAX],
}

impl Frame {
    /// A frame of `bytes`; `None` when they are longer than [`FRAME_MAX`].
    pub fn new(bytes: &[u8]) -> Option<Self> {
        let mut f = Self { len: bytes.len(), bytes: [0; FRAME_MAX] };
        f.bytes.get_mut(..bytes.len())?.copy_from_slice(bytes);
        Some(f)
    }

    /// Its bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

/// How frames cross between the two sides. `now` is the sender's or receiver's clock (s):
/// simulated time in process, the wall clock across machines.
pub trait Transport {
    /// Sends a frame in `direction`.
    fn send(&mut self, direction: Direction, frame: &Frame, now: f64);
    /// The next frame arrived in `direction` by `now`, if any, in order of arrival.
    fn receive(&mut self, direction: Direction, now: f64) -> Option<Frame>;
}
