//! The heartbeat of Sec. II-B: "The robot continuously monitors a heartbeat signal sent by the
//! control program, and cuts the power to all of the actuators in case this signal is lost."
//!
//! The slave's power stage (the actuator amplifiers and the hydraulic supply) is enabled only
//! while beats arrive: a beat missing for longer than the timeout cuts power, latched until an
//! operator resets it. The watchdog shares no state with the controller it watches; it sees only
//! the beats.
//!
//! Two forms: [`Watchdog`], a block stepped on simulated time by the simulation at the plant's
//! rate; and [`RealtimeWatchdog`], its own thread on the wall clock, for a controller running in
//! real time, switching an [`AtomicBool`] power line.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The watchdog's model: its timeout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Watchdog {
    /// Longest time without a beat before power is cut (s).
    pub timeout: f64,
}

/// The watchdog's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WatchdogState {
    /// Time of the last beat (s), once there is one.
    pub last_beat: Option<f64>,
    /// When power was cut (s), latched until [`Watchdog::reset`].
    pub tripped_at: Option<f64>,
}

impl Watchdog {
    /// A beat from the control program at time `t`. Beats after a trip do not restore power.
    #[inline]
    pub fn beat(&self, s: &mut WatchdogState, t: f64) {
        s.last_beat = Some(t);
    }

    /// Whether the power stage may be on at time `t`; trips (and latches) when the last beat is
    /// older than the timeout. Before the first beat the power stays off.
    #[inline]
    pub fn powered(&self, s: &mut WatchdogState, t: f64) -> bool {
        if s.tripped_at.is_some() {
            return false;
        }
        match s.last_beat {
            None => false,
            Some(b) if t - b > self.timeout => {
                s.tripped_at = Some(t);
                false
            }
            Some(_) => true,
        }
    }

    /// The operator's reset: clears the latch; power returns with the next beat.
    pub fn reset(&self, s: &mut WatchdogState) {
        *s = WatchdogState::default();
    }
}

/// The beats a controller sends to a [`RealtimeWatchdog`]: a counter it increments.
#[derive(Clone, Debug, Default)]
pub struct Heartbeat(Arc<AtomicU64>);

impl Heartbeat {
    /// One beat.
    #[inline]
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Release);
    }
}

/// A watchdog on its own thread: polls the beat counter every `period` and switches the power
/// line off, latched, when it has not moved for longer than `timeout`.
pub struct RealtimeWatchdog {
    power: Arc<AtomicBool>,
    reset: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    tripped_after: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl RealtimeWatchdog {
    /// Starts the thread; returns the watchdog and the heartbeat to give the controller. Power is
    /// on from the start and stays on while beats arrive within `timeout`.
    pub fn spawn(timeout: Duration, period: Duration) -> (Self, Heartbeat) {
        let beats = Heartbeat::default();
        let power = Arc::new(AtomicBool::new(true));
        let reset = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let tripped_after = Arc::new(AtomicU64::new(0));
        let (b, p, r, st, ta) = (beats.0.clone(), power.clone(), reset.clone(), stop.clone(), tripped_after.clone());
        let thread = std::thread::Builder::new()
            .name("fulcrum-watchdog".into())
            .spawn(move || {
                let mut seen = b.load(Ordering::Acquire);
                let mut last = Instant::now();
                while !st.load(Ordering::Acquire) {
                    std::thread::sleep(period);
                    let now = Instant::now();
                    let count = b.load(Ordering::Acquire);
                    if r.swap(false, Ordering::AcqRel) {
                        seen = count;
                        last = now;
                        p.store(true, Ordering::Release);
                        continue;
                    }
                    if count != seen {
                        seen = count;
                        last = now;
                    } else if p.load(Ordering::Acquire) && now - last > timeout {
                        p.store(false, Ordering::Release);
                        ta.store((now - last).as_micros() as u64, Ordering::Release);
                    }
                }
            })
            .expect("spawn the watchdog thread");
        (Self { power, reset, stop, tripped_after, thread: Some(thread) }, beats)
    }

    /// Whether the power stage is on.
    pub fn powered(&self) -> bool {
        self.power.load(Ordering::Acquire)
    }

    /// How long the beat had been missing when power was cut (us), 0 if it never was.
    pub fn tripped_after_us(&self) -> u64 {
        self.tripped_after.load(Ordering::Acquire)
    }

    /// The operator's reset.
    pub fn reset(&self) {
        self.reset.store(true, Ordering::Release);
    }
}

impl Drop for RealtimeWatchdog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
