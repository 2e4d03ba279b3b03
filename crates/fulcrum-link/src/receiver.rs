//! What a receiving end checks before it acts on a frame, and what it counts.
//!
//! A frame is acted on only if it decodes ([`Message::decode`]), is newer than every frame
//! accepted before it (its sequence number above the last accepted: a repeat is `replayed`, an
//! older one `reordered`), and is fresh (sent no longer ago than the staleness bound, on a clock
//! the two ends share: a command is aged from its send time plus the master's estimate of the
//! offset between the clocks, [`crate::clock`]). The last accepted sequence number only ever
//! increases: no frame can roll it back.

use serde::Serialize;

use crate::Direction;
use crate::message::Message;

/// Why a frame was not acted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rejection {
    /// Its authentication failed (forged, modified, truncated, or another key's).
    Authentication,
    /// It does not decode.
    Malformed,
    /// Its sequence number is the last accepted one: a repeat.
    Replayed,
    /// Its sequence number is below the last accepted one: it arrived after a newer frame.
    Reordered,
    /// Sent longer ago than the staleness bound (or stamped in the future beyond it).
    Stale,
    /// From a new session of the master side while a new one may not start (teleoperation
    /// engaged).
    Session,
}

/// Frames rejected, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Rejected {
    /// Failed authentication.
    pub authentication: u64,
    /// Did not decode.
    pub malformed: u64,
    /// Repeats.
    pub replayed: u64,
    /// Older than one accepted.
    pub reordered: u64,
    /// Too old.
    pub stale: u64,
    /// A new session while teleoperation was engaged.
    pub session: u64,
}

impl Rejected {
    /// Each reason's name and count, in a fixed order.
    pub fn by_reason(&self) -> [(&'static str, u64); 6] {
        [
            ("authentication", self.authentication),
            ("malformed", self.malformed),
            ("replayed", self.replayed),
            ("reordered", self.reordered),
            ("stale", self.stale),
            ("session", self.session),
        ]
    }
}

/// A receiving end's state: a plain value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Receiver {
    /// The last accepted sequence number.
    pub last_seq: Option<u64>,
    /// When (receiver's clock, s) the last frame was accepted.
    pub last_accepted_at: Option<f64>,
    /// Frames received.
    pub received: u64,
    /// Frames accepted.
    pub accepted: u64,
    /// Frames rejected, by reason.
    pub rejected: Rejected,
    /// The longest time between two accepted frames (s).
    pub longest_gap: f64,
    /// The master side's session accepted (commands only).
    pub session: Option<u64>,
    /// The session before it: its frames (still in flight after a restart, or replayed) never
    /// return.
    pub retired: Option<u64>,
    /// Whether a command of another session may start a new one: the slave allows it only while
    /// teleoperation is disengaged.
    pub new_session_allowed: bool,
    /// The last frame that decoded (and, sealed, was authentic), accepted or not, with when it
    /// was received: what the slave echoes for the master's measure of the clocks, which must
    /// work while an offset larger than the staleness bound makes every command stale.
    pub last_decoded: Option<(Message, f64)>,
}

impl Receiver {
    /// Checks a frame received at `now` (s) on the `direction` it travels (a command where
    /// feedback is expected is malformed); `staleness` is the bound on its age (s).
    pub fn accept(
        &mut self,
        frame: &[u8],
        direction: Direction,
        now: f64,
        staleness: f64,
    ) -> Result<Message, Rejection> {
        self.received += 1;
        let result = self.judge(frame, direction, now, staleness);
        match result {
            Ok(m) => {
                if let Message::Command(c) = m
                    && self.session != Some(c.session)
                {
                    self.retired = self.session;
                    self.session = Some(c.session);
                }
                self.accepted += 1;
                self.last_seq = Some(m.seq());
                if let Some(t) = self.last_accepted_at {
                    self.longest_gap = self.longest_gap.max(now - t);
                }
                self.last_accepted_at = Some(now);
            }
            Err(r) => {
                let c = &mut self.rejected;
                *match r {
                    Rejection::Authentication => &mut c.authentication,
                    Rejection::Malformed => &mut c.malformed,
                    Rejection::Replayed => &mut c.replayed,
                    Rejection::Reordered => &mut c.reordered,
                    Rejection::Stale => &mut c.stale,
                    Rejection::Session => &mut c.session,
                } += 1;
            }
        }
        result
    }

    fn judge(&mut self, frame: &[u8], direction: Direction, now: f64, staleness: f64) -> Result<Message, Rejection> {
        let m = Message::decode(frame).map_err(|_| Rejection::Malformed)?;
        if m.direction() != direction {
            return Err(Rejection::Malformed);
        }
        self.last_decoded = Some((m, now));
        // A new session restarts the sequence, if one may start now; then it is judged as the
        // first frame of its session.
        let last_seq = match (m, self.session) {
            (Message::Command(c), Some(s)) if c.session != s => {
                if !self.new_session_allowed || self.retired == Some(c.session) {
                    return Err(Rejection::Session);
                }
                None
            }
            _ => self.last_seq,
        };
        match last_seq {
            Some(last) if m.seq() == last => return Err(Rejection::Replayed),
            Some(last) if m.seq() < last => return Err(Rejection::Reordered),
            _ => {}
        }
        let sent = match m {
            Message::Command(c) => c.time + c.clock_offset,
            _ => m.time(),
        };
        let age = now - sent;
        if !(age <= staleness && age >= -staleness) {
            return Err(Rejection::Stale);
        }
        Ok(m)
    }

    /// [`Receiver::accept`] for a sealed frame: opened with `key` first; one that is not authentic
    /// is counted as such and never reaches the sequence check.
    pub fn accept_sealed(
        &mut self,
        key: &crate::auth::Key,
        sealed: &[u8],
        direction: Direction,
        now: f64,
        staleness: f64,
    ) -> Result<Message, Rejection> {
        match key.open(sealed) {
            Ok(frame) => self.accept(frame.as_bytes(), direction, now, staleness),
            Err(_) => {
                self.received += 1;
                self.rejected.authentication += 1;
                Err(Rejection::Authentication)
            }
        }
    }

    /// How long since a frame was last accepted (s); infinite if none ever was.
    pub fn silence(&self, now: f64) -> f64 {
        self.last_accepted_at.map_or(f64::INFINITY, |t| now - t)
    }
}
