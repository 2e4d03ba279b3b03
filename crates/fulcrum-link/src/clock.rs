//! The offset between the two sides' clocks, measured on the link itself.
//!
//! Freshness is judged on one clock: the slave ages a command by its own clock less the command's
//! send time, the master ages a feedback the same way. On one machine the two clocks are one; on
//! two they differ by whatever the machines' synchronisation leaves (a millisecond under NTP on a
//! LAN, seconds on a machine without it), and an offset larger than the staleness bound would make
//! every frame stale. So the master measures the offset as NTP does (RFC 5905, Sec. 8), from the
//! four times of one exchange: it sends a command at `t1` (its clock), the slave takes it at `t2`
//! and sends a feedback at `t3` (the slave's clock), which arrives at `t4` (the master's). The
//! feedback echoes `t1` and `t2`. Causality bounds the offset `theta` (slave clock less master
//! clock) without any assumption about the delays:
//!
//! `t3 - t4 <= theta <= t2 - t1`,
//!
//! since `t2` is after `t1` and `t4` after `t3`. The master keeps the intersection of these
//! bounds over a window of exchanges (the tightest is the exchange with the shortest delays) and
//! takes as its estimate the point of that interval nearest zero: zero when the clocks are
//! consistent with being one (one machine, or two well synchronised), and otherwise the least
//! correction the exchanges prove necessary, within the interval's width (the shortest round trip)
//! of the truth. The master stamps its commands with the estimate and judges feedback on its own
//! clock plus the estimate.
//!
//! An attacker who delays, replays or drops frames only makes a bound looser (a late `t4`, an old
//! `t3`): authentic frames can never make the interval exclude the true offset, and forged ones
//! are refused before they are looked at. Two windows of [`WINDOW_S`] are kept so that a drift of
//! the clocks (tens of parts per million) leaves the older bounds behind.

/// How long one window of exchanges lasts on the master's clock (s). The bounds are those of this
/// window and the one before it, so at most twice this old: 10 s at 100 ppm of drift is 1 ms.
pub const WINDOW_S: f64 = 10.0;

/// The bounds of a window of exchanges.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Window {
    /// When it began (master clock, s).
    since: f64,
    /// The greatest lower bound on the offset (s).
    lo: f64,
    /// The least upper bound (s).
    hi: f64,
}

/// The master's measure of the slave's clock: a plain value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ClockSync {
    current: Option<Window>,
    previous: Option<Window>,
    /// Exchanges taken.
    pub samples: u64,
    /// The last exchange taken: when its command was sent and its feedback arrived (the
    /// master's clock, s), so `t4 - t1` is its round trip.
    pub last_exchange: Option<(f64, f64)>,
}

impl ClockSync {
    /// Takes one exchange: `t1` when the command was sent and `t4` when the feedback arrived (the
    /// master's clock), `t2` when the slave took the command and `t3` when it sent the feedback
    /// (the slave's). The bounds hold if `t1` and `t3` were read before the frames left and `t2`
    /// and `t4` after they arrived (a cycle takes its frames before it reads its clock:
    /// `fulcrum_sim::remote::take_arrived`). An exchange that is not causal on the master's clock
    /// (`t4 < t1`) or not finite is not one and is ignored.
    pub fn sample(&mut self, t1: f64, t2: f64, t3: f64, t4: f64) {
        let (lo, hi) = (t3 - t4, t2 - t1);
        if !(lo.is_finite() && hi.is_finite() && t4 >= t1) {
            return;
        }
        self.samples += 1;
        self.last_exchange = Some((t1, t4));
        match &mut self.current {
            // A window the clocks' drift made inconsistent begins again at this exchange.
            Some(w) if t4 - w.since < WINDOW_S && w.lo.max(lo) <= w.hi.min(hi) => {
                w.lo = w.lo.max(lo);
                w.hi = w.hi.min(hi);
            }
            Some(w) if t4 - w.since < WINDOW_S => *w = Window { since: t4, lo, hi },
            current => {
                self.previous = *current;
                *current = Some(Window { since: t4, lo, hi });
            }
        }
    }

    /// The bounds on the offset (s): the two windows' intersection, or the newer window's alone
    /// where the two disagree (the clocks drifted); `None` before any exchange.
    pub fn bounds(&self) -> Option<(f64, f64)> {
        let c = self.current?;
        let window = |w: Window| (w.lo <= w.hi).then_some((w.lo, w.hi));
        match self.previous.and_then(window) {
            Some((lo, hi)) if c.lo.max(lo) <= c.hi.min(hi) => Some((c.lo.max(lo), c.hi.min(hi))),
            _ => window(c),
        }
    }

    /// The estimate of the slave's clock less the master's (s): the point of [`ClockSync::bounds`]
    /// nearest zero, and zero before any exchange.
    pub fn offset(&self) -> f64 {
        self.bounds().map_or(0.0, |(lo, hi)| {
            if lo > 0.0 {
                lo
            } else if hi < 0.0 {
                hi
            } else {
                0.0
            }
        })
    }
}
