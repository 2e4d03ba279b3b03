//! The real-time runner of the two processes: periodic wake-ups at absolute deadlines, overruns
//! counted, real-time scheduling and locked memory requested.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Periodic wake-ups at `start + k * period`: a late cycle does not push the later ones back.
pub struct Runner {
    period: Duration,
    next: Instant,
    /// Cycles whose work ended after the next cycle's deadline.
    pub overruns: u64,
    /// Times the runner was so late (more than [`Runner::REBASE_PERIODS`] periods) that it gave
    /// up catching up and started its deadlines again from now.
    pub rebased: u64,
}

impl Runner {
    /// Periods of lateness after which the runner starts its deadlines again from now.
    pub const REBASE_PERIODS: u32 = 100;

    /// A runner whose first deadline is now.
    pub fn new(period: Duration) -> Self {
        Self { period, next: Instant::now(), overruns: 0, rebased: 0 }
    }

    /// Waits for the next deadline (called when a cycle's work is done).
    pub fn wait(&mut self) {
        self.next += self.period;
        let now = Instant::now();
        if now < self.next {
            std::thread::sleep(self.next - now);
            return;
        }
        self.overruns += 1;
        if now - self.next > self.period * Self::REBASE_PERIODS {
            self.rebased += 1;
            self.next = now;
        }
    }
}

/// Asks for the real-time scheduling class (`SCHED_FIFO`) for the calling thread (and so for the
/// threads it starts after, which inherit it) and for the process's memory to be locked; says in
/// one line what was granted.
pub fn request_realtime() -> String {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let priority = ThreadPriorityValue::try_from(80u8).map(ThreadPriority::Crossplatform);
    let fifo = match priority {
        Ok(p) => set_thread_priority_and_policy(
            thread_native_id(),
            p,
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        )
        .map_err(|e| format!("{e:?}")),
        Err(e) => Err(e.to_string()),
    };
    // What is mapped now (code, data, the heap so far), not what is mapped later: with
    // `MCL_FUTURE` every later mapping (each new thread's whole stack, the transport's buffers)
    // is faulted in at once, and the link's latency tail measured several times longer.
    let lock = nix::sys::mman::mlockall(nix::sys::mman::MlockAllFlags::MCL_CURRENT);
    let sched = match fifo {
        Ok(()) => "real-time scheduling (SCHED_FIFO) granted".to_string(),
        Err(e) => format!(
            "real-time scheduling not granted ({e}): running at normal priority; run as root, or give the user CAP_SYS_NICE or an rtprio limit"
        ),
    };
    let mem = match lock {
        Ok(()) => "memory locked".to_string(),
        Err(e) => format!("memory not locked ({e}): raise the memlock limit (ulimit -l) to lock it"),
    };
    format!("{sched}; {mem}")
}

/// A flag set by Ctrl-C or SIGTERM, for the loop to end and report.
pub fn stop_flag() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).map_err(|e| format!("signal handler: {e}"))?;
    Ok(stop)
}
