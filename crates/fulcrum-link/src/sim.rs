//! The in-process transport on simulated time, with deterministic impairment.
//!
//! Each direction has its own [`Impairment`]: a one-way delay, a jitter (uniform in
//! `[0, jitter]`, added to the delay), a loss probability, a reordering probability (the frame is
//! held `reorder_by` longer, so that later frames overtake it) and a duplication probability (a
//! second copy arrives with it). Draws come from the state's own generator, seeded, so a run with
//! impairment is repeatable bit for bit; with no impairment nothing is drawn, and a frame sent at
//! `t` is received at `t`: the in-process link of `fulcrum sim`, whose runs are the same as before
//! the workstation was split. Nothing allocates while fewer than [`IN_FLIGHT`] frames are in flight
//! in a direction.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::Serialize;

use crate::{Direction, Frame, Transport};

/// Frames in flight a direction holds without allocating (700 ms of delay at 1 kHz, with room).
pub const IN_FLIGHT: usize = 2048;

/// How long a reordered frame is held back by default (s): later frames overtake it.
pub const REORDER_BY_S: f64 = 5e-3;

/// The impairment of one direction. The default does nothing (and holds a reordered frame back
/// [`REORDER_BY_S`], once a reorder probability is set).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Impairment {
    /// One-way delay (s).
    pub delay: f64,
    /// Extra delay, uniform in `[0, jitter]` (s).
    pub jitter: f64,
    /// Probability that a frame is lost.
    pub loss: f64,
    /// Probability that a frame is held back by `reorder_by`.
    pub reorder: f64,
    /// How long a reordered frame is held back (s).
    pub reorder_by: f64,
    /// Probability that a frame arrives twice.
    pub duplicate: f64,
}

impl Default for Impairment {
    fn default() -> Self {
        Self { delay: 0.0, jitter: 0.0, loss: 0.0, reorder: 0.0, reorder_by: REORDER_BY_S, duplicate: 0.0 }
    }
}

impl Impairment {
    /// Whether it does nothing.
    pub fn is_none(&self) -> bool {
        self.delay == 0.0 && self.jitter == 0.0 && self.loss == 0.0 && self.reorder == 0.0 && self.duplicate == 0.0
    }
}

/// The simulated link: an impairment each way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct SimLink {
    /// Master side to slave side.
    pub command: Impairment,
    /// Slave side to master side.
    pub feedback: Impairment,
}

/// What one direction did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DirectionStats {
    /// Frames sent.
    pub sent: u64,
    /// Lost.
    pub lost: u64,
    /// Held back to be reordered.
    pub reordered: u64,
    /// Sent twice.
    pub duplicated: u64,
    /// Delivered (duplicates included).
    pub delivered: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct InFlight {
    arrival: f64,
    order: u64,
    frame: Frame,
}

/// The link's state: the frames in flight each way, the generator of the impairment, the counts.
#[derive(Clone, Debug, PartialEq)]
pub struct SimLinkState {
    queues: [VecDeque<InFlight>; 2],
    order: u64,
    rng: Pcg64,
    /// Counts, command direction then feedback direction.
    pub stats: [DirectionStats; 2],
    /// Faults injected on the link (a campaign's): each direction cut (every frame lost), and an
    /// extra delay (s).
    pub fault: LinkFault,
}

/// Faults injected on the link: what a pulled cable or a congested route does.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkFault {
    /// Every frame lost, command direction then feedback direction.
    pub cut: [bool; 2],
    /// Extra one-way delay (s), each direction.
    pub extra_delay: [f64; 2],
}

impl SimLinkState {
    /// An empty link whose impairment draws from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            queues: [VecDeque::with_capacity(IN_FLIGHT), VecDeque::with_capacity(IN_FLIGHT)],
            order: 0,
            rng: Pcg64::seed_from_u64(seed ^ 0x11AC),
            stats: [DirectionStats::default(); 2],
            fault: LinkFault::default(),
        }
    }

    /// The frame sent last in direction `d` that is still in flight, as an eavesdropper on the
    /// network records it.
    pub fn last_sent(&self, d: Direction) -> Option<&Frame> {
        self.queues[d as usize].iter().max_by_key(|f| f.order).map(|f| &f.frame)
    }

    /// A frame put on the link by someone else (an attacker on the network), arriving at
    /// `arrival` (s).
    pub fn inject(&mut self, d: Direction, arrival: f64, frame: &Frame) {
        SimTransport { link: &SimLink::default(), state: self }.push(d, arrival, frame);
    }
}

/// The link and its state, as a [`Transport`].
pub struct SimTransport<'a> {
    /// The impairments.
    pub link: &'a SimLink,
    /// The frames in flight.
    pub state: &'a mut SimLinkState,
}

impl SimTransport<'_> {
    fn push(&mut self, d: Direction, arrival: f64, frame: &Frame) {
        let s = &mut *self.state;
        s.order += 1;
        let q = &mut s.queues[d as usize];
        // Sorted by arrival, then by sending order: equal arrivals keep their order.
        let at = q.partition_point(|f| f.arrival <= arrival);
        q.insert(at, InFlight { arrival, order: s.order, frame: *frame });
    }
}

impl Transport for SimTransport<'_> {
    fn send(&mut self, d: Direction, frame: &Frame, now: f64) {
        let imp = match d {
            Direction::Command => self.link.command,
            Direction::Feedback => self.link.feedback,
        };
        self.state.stats[d as usize].sent += 1;
        let fault = self.state.fault;
        if fault.cut[d as usize] {
            self.state.stats[d as usize].lost += 1;
            return;
        }
        let now = now + fault.extra_delay[d as usize];
        if imp.is_none() {
            self.push(d, now, frame);
            return;
        }
        let rng = &mut self.state.rng;
        if rng.random::<f64>() < imp.loss {
            self.state.stats[d as usize].lost += 1;
            return;
        }
        let mut arrival = now + imp.delay + imp.jitter * rng.random::<f64>();
        if rng.random::<f64>() < imp.reorder {
            arrival += imp.reorder_by;
            self.state.stats[d as usize].reordered += 1;
        }
        let twice = rng.random::<f64>() < imp.duplicate;
        self.push(d, arrival, frame);
        if twice {
            self.state.stats[d as usize].duplicated += 1;
            self.push(d, arrival, frame);
        }
    }

    fn receive(&mut self, d: Direction, now: f64) -> Option<Frame> {
        let q = &mut self.state.queues[d as usize];
        if q.front().is_some_and(|f| f.arrival <= now) {
            self.state.stats[d as usize].delivered += 1;
            return q.pop_front().map(|f| f.frame);
        }
        None
    }
}
