//! Rounds of work in lockstep on a few threads that live for a whole run: the arms of a setup,
//! each servo cycle's arms on the cores at once ([`crate::bimanual::run`]).
//!
//! A servo cycle of one arm is some fifteen microseconds: a pool that wakes its workers through
//! the kernel at every cycle (rayon's, a thread spawned per cycle) spends about as long handing
//! the work over as the work takes. Here each helper thread waits for its next round by spinning
//! (about [`SPIN`]) and only then parks; the calling thread waits for the helpers the same way.
//! Every side publishes its round with release ordering and reads the other's with acquire, so
//! what one round wrote is what the next reads: the work of each round is the same as on one
//! thread, in any interleaving, and so are the results.

use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::Thread;
use std::time::{Duration, Instant};

/// How long a side spins for the other before it parks.
pub const SPIN: Duration = Duration::from_micros(20);

/// A helper's `go` telling it to return; a helper's `done` telling the caller it panicked.
const END: u64 = u64::MAX;

/// The threads a run of `parts` parts a round takes: one a part, at most the machine's cores less
/// `busy` (threads of the run's own that keep a core busy: a log's writer), at least one; and one
/// where the caller already runs on a pool's thread (a campaign's or a sweep's, which keeps every
/// core busy with runs of its own).
pub fn threads_for(parts: usize, busy: usize) -> usize {
    if rayon::current_thread_index().is_some() {
        return 1;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    parts.min(cores.saturating_sub(busy)).max(1)
}

#[derive(Default)]
struct Signal {
    /// The round the helper is to run (1-based), or [`END`].
    go: AtomicU64,
    /// The last round the helper finished, or [`END`] if it panicked.
    done: AtomicU64,
}

/// Spins for `ready` to give a value for about [`SPIN`], then parks between looks (the other side
/// unparks this thread after every change it publishes).
fn wait(mut ready: impl FnMut() -> Option<u64>) -> u64 {
    let start = Instant::now();
    let mut spins = 0u32;
    let mut parking = false;
    loop {
        if let Some(v) = ready() {
            return v;
        }
        if parking {
            std::thread::park();
            continue;
        }
        spins = spins.wrapping_add(1);
        // The clock read once every 64 spins.
        parking = spins.is_multiple_of(64) && start.elapsed() > SPIN;
        std::hint::spin_loop();
    }
}

/// Tells the helpers to return: on the way out of a run, and on a panic of the caller's part
/// (without it the scope would wait for helpers that wait for a round).
struct EndOnDrop<'a> {
    signals: &'a [Signal],
    helpers: Vec<Thread>,
}

impl Drop for EndOnDrop<'_> {
    fn drop(&mut self) {
        for (sig, t) in self.signals.iter().zip(&self.helpers) {
            sig.go.store(END, Ordering::Release);
            t.unpark();
        }
    }
}

/// Tells the caller that a helper ended, if it ends by a panic.
struct DoneOnPanic<'a> {
    sig: &'a Signal,
    caller: Thread,
}

impl Drop for DoneOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.sig.done.store(END, Ordering::Release);
            self.caller.unpark();
        }
    }
}

/// Runs `rounds` rounds on `threads` threads: `serial(r)` on the calling thread, then `part(w)`
/// for every `w` in `0..threads` at once (`part(0)` on the calling thread, each other on a helper
/// that lives for the run), the round over when every part is; and `serial(rounds)` at the end.
/// An error of `serial` ends the run with it. A panic of a part is the run's panic.
pub fn run<E>(
    threads: usize,
    rounds: u64,
    mut serial: impl FnMut(u64) -> Result<(), E>,
    part: impl Fn(usize) + Sync,
) -> Result<(), E> {
    if threads <= 1 {
        for r in 0..rounds {
            serial(r)?;
            part(0);
        }
        return serial(rounds);
    }
    let signals: Vec<Signal> = (1..threads).map(|_| Signal::default()).collect();
    let caller = std::thread::current();
    std::thread::scope(|scope| {
        let helpers: Vec<Thread> = signals
            .iter()
            .enumerate()
            .map(|(i, sig)| {
                let (part, caller) = (&part, caller.clone());
                let h = scope.spawn(move || {
                    let _panic = DoneOnPanic { sig, caller: caller.clone() };
                    let mut seen = 0;
                    loop {
                        let go = wait(|| Some(sig.go.load(Ordering::Acquire)).filter(|g| *g != seen));
                        if go == END {
                            return;
                        }
                        part(i + 1);
                        seen = go;
                        sig.done.store(go, Ordering::Release);
                        caller.unpark();
                    }
                });
                h.thread().clone()
            })
            .collect();
        let end = EndOnDrop { signals: &signals, helpers };
        for r in 0..rounds {
            serial(r)?;
            let go = r + 1;
            for (sig, t) in signals.iter().zip(&end.helpers) {
                sig.go.store(go, Ordering::Release);
                t.unpark();
            }
            part(0);
            for sig in &signals {
                let done = wait(|| Some(sig.done.load(Ordering::Acquire)).filter(|d| *d == go || *d == END));
                if done == END {
                    // The helper's panic: the scope passes it on once every thread is joined.
                    return Ok(());
                }
            }
        }
        serial(rounds)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// Every part runs once a round, between the round's serial steps, and sees what the serial
    /// step before it wrote; the serial step sees every part's writes of the round before.
    #[test]
    fn every_part_runs_once_a_round_between_the_serial_steps() {
        for threads in 1..=4 {
            let cells: Vec<Mutex<Vec<u64>>> = (0..threads).map(|_| Mutex::new(Vec::new())).collect();
            let round = Mutex::new(0u64);
            let mut serial_seen = Vec::new();
            run::<()>(
                threads,
                200,
                |r| {
                    for c in &cells {
                        let c = c.lock().unwrap();
                        serial_seen.push(c.len() as u64);
                        if r > 0 {
                            assert_eq!(c.last(), Some(&(r - 1)), "round {r}: a part did not run");
                        }
                    }
                    *round.lock().unwrap() = r;
                    Ok(())
                },
                |w| {
                    let r = *round.lock().unwrap();
                    cells[w].lock().unwrap().push(r);
                },
            )
            .unwrap();
            for c in &cells {
                assert_eq!(*c.lock().unwrap(), (0..200).collect::<Vec<_>>(), "{threads} threads");
            }
            assert_eq!(serial_seen.len(), 201 * threads);
        }
    }

    /// An error of the serial step ends the run with it, the helpers returning.
    #[test]
    fn a_serial_error_ends_the_run() {
        let ran = AtomicU64::new(0);
        let out = run(
            3,
            100,
            |r| if r == 7 { Err(r) } else { Ok(()) },
            |_| {
                ran.fetch_add(1, Ordering::Relaxed);
            },
        );
        assert_eq!(out, Err(7));
        assert_eq!(ran.load(Ordering::Relaxed), 7 * 3);
    }

    /// A panic of a helper's part is the run's, not a wait for a round that never ends.
    #[test]
    fn a_helpers_panic_is_the_runs() {
        let out =
            std::panic::catch_unwind(|| run::<()>(2, 10, |_| Ok(()), |w| assert!(w == 0, "the helper's part fails")));
        assert!(out.is_err());
    }

    /// A panic of the caller's part ends the helpers too.
    #[test]
    fn a_callers_panic_ends_the_helpers() {
        let out =
            std::panic::catch_unwind(|| run::<()>(2, 10, |_| Ok(()), |w| assert!(w != 0, "the caller's part fails")));
        assert!(out.is_err());
    }

    /// On a pool's thread a run takes one thread; elsewhere no more than it has parts, nor than
    /// the cores that are not busy.
    #[test]
    fn a_run_on_a_pools_thread_takes_one() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(threads_for(2, 0), cores.min(2));
        assert_eq!(threads_for(2, 1), (cores - 1).clamp(1, 2));
        assert_eq!(threads_for(0, 0), 1);
        assert_eq!(threads_for(3, cores + 1), 1);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        assert_eq!(pool.install(|| threads_for(2, 0)), 1);
    }
}
