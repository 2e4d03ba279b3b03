//! The log's writer thread. The loop encodes each servo cycle's messages into a batch and hands
//! full batches over through a bounded queue; the thread compresses them into the MCAP chunks and
//! writes them. The compression and the disk stay off the loop: what logging costs the loop is the
//! encoding alone (`fulcrum bench`'s `log_cycle_ns`).
//!
//! When the queue is full, a simulation waits for the writer ([`QueueFull::Wait`], back-pressure:
//! nothing is lost, the run only slows down) and a real-time loop drops the batch and counts its
//! messages ([`QueueFull::Drop`]: it never waits on the disk). The log's bytes do not depend on the
//! thread: the writer sees the same calls in the same order as when the loop wrote them itself.

use std::io::{Seek, Write};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use mcap::records::MessageHeader;

use crate::record::RecordError;

/// What the loop does when the writer's queue is full.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum QueueFull {
    /// Wait for the writer: back-pressure, nothing lost (a simulation).
    #[default]
    Wait,
    /// Drop the batch and count its messages: the loop never waits on the disk (a real-time
    /// runner).
    Drop,
}

/// Batches are handed over once they hold this many bytes: some 30 servo cycles of one arm.
const BATCH_BYTES: usize = 64 * 1024;

/// Batches the queue holds, beyond the one the writer is writing: about a megabyte.
const QUEUE_BATCHES: usize = 16;

/// Encoded messages, back to back, with each one's header and the end of its bytes.
#[derive(Default)]
struct Batch {
    bytes: Vec<u8>,
    messages: Vec<(MessageHeader, usize)>,
}

impl Batch {
    fn with_capacity() -> Self {
        Self { bytes: Vec::with_capacity(BATCH_BYTES + BATCH_BYTES / 4), messages: Vec::with_capacity(1024) }
    }
}

type Call<W> = Box<dyn FnOnce(&mut mcap::Writer<W>) + Send>;

enum Job<W: Write + Seek> {
    Write(Batch),
    Call(Call<W>),
}

/// An MCAP writer on its own thread.
pub(crate) struct LogWriter<W: Write + Seek + Send + 'static> {
    tx: Option<SyncSender<Job<W>>>,
    /// Emptied batches, back from the writer.
    spare: Receiver<Batch>,
    thread: Option<JoinHandle<Result<mcap::Writer<W>, RecordError>>>,
    batch: Batch,
    /// What [`LogWriter::put`] does when the queue is full.
    pub full: QueueFull,
    dropped: u64,
}

impl<W: Write + Seek + Send + 'static> LogWriter<W> {
    /// Starts the thread with `writer`.
    pub fn spawn(mut writer: mcap::Writer<W>, full: QueueFull) -> Result<Self, RecordError> {
        let (tx, rx) = mpsc::sync_channel::<Job<W>>(QUEUE_BATCHES);
        let (give_back, spare) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("fulcrum-log".into())
            .spawn(move || {
                for job in rx {
                    match job {
                        Job::Write(mut b) => {
                            let mut start = 0;
                            for (header, end) in &b.messages {
                                writer.write_to_known_channel(header, &b.bytes[start..*end])?;
                                start = *end;
                            }
                            b.bytes.clear();
                            b.messages.clear();
                            // The loop may have finished: then the batch is not wanted.
                            let _ = give_back.send(b);
                        }
                        Job::Call(f) => f(&mut writer),
                    }
                }
                Ok(writer)
            })
            .map_err(|source| RecordError::Io { path: "the log's writer thread".into(), source })?;
        Ok(Self { tx: Some(tx), spare, thread: Some(thread), batch: Batch::with_capacity(), full, dropped: 0 })
    }

    /// Appends one message, its bytes written by `encode`; hands the batch over when it is full.
    pub fn put(
        &mut self,
        header: MessageHeader,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<(), RecordError>,
    ) -> Result<(), RecordError> {
        let start = self.batch.bytes.len();
        if let Err(e) = encode(&mut self.batch.bytes) {
            self.batch.bytes.truncate(start);
            return Err(e);
        }
        self.batch.messages.push((header, self.batch.bytes.len()));
        if self.batch.bytes.len() >= BATCH_BYTES {
            self.hand_over(self.full)?;
        }
        Ok(())
    }

    /// Messages dropped so far because the queue was full ([`QueueFull::Drop`]).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Hands the batch over (if it holds anything), as `full` says when the queue is full. A
    /// dropped batch is emptied and filled again: dropping allocates nothing.
    fn hand_over(&mut self, full: QueueFull) -> Result<(), RecordError> {
        if self.batch.messages.is_empty() {
            return Ok(());
        }
        let Some(tx) = &self.tx else { return Err(self.stopped()) };
        let job = Job::Write(std::mem::take(&mut self.batch));
        let sent = match full {
            QueueFull::Wait => tx.send(job).map_err(|_| ()),
            QueueFull::Drop => match tx.try_send(job) {
                Err(TrySendError::Full(Job::Write(mut b))) => {
                    self.dropped += b.messages.len() as u64;
                    b.bytes.clear();
                    b.messages.clear();
                    self.batch = b;
                    return Ok(());
                }
                r => r.map_err(|_| ()),
            },
        };
        match sent {
            Ok(()) => {
                self.batch = self.spare.try_recv().unwrap_or_else(|_| Batch::with_capacity());
                Ok(())
            }
            Err(()) => Err(self.stopped()),
        }
    }

    /// Runs `f` on the writer after every message put so far (waiting for the queue, whatever
    /// its policy), and returns its answer.
    pub fn call<T: Send + 'static>(
        &mut self,
        f: impl FnOnce(&mut mcap::Writer<W>) -> T + Send + 'static,
    ) -> Result<T, RecordError> {
        self.hand_over(QueueFull::Wait)?;
        let (reply, answer) = mpsc::sync_channel(1);
        let job = Job::Call(Box::new(move |w| {
            let _ = reply.send(f(w));
        }));
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(job).is_ok());
        match answer.recv() {
            Ok(t) if sent => Ok(t),
            _ => Err(self.stopped()),
        }
    }

    /// Every message put handed over and written: the writer back.
    pub fn finish(mut self) -> Result<mcap::Writer<W>, RecordError> {
        self.hand_over(QueueFull::Wait)?;
        self.join()
    }

    /// Closes the queue and waits for the thread: the writer, or why it stopped.
    fn join(&mut self) -> Result<mcap::Writer<W>, RecordError> {
        self.tx = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(RecordError::Content("the log's writer thread panicked".into())),
            None => Err(RecordError::Content("the log's writer thread has stopped".into())),
        }
    }

    /// Why the writer stopped: its error.
    fn stopped(&mut self) -> RecordError {
        match self.join() {
            Err(e) => e,
            Ok(_) => RecordError::Content("the log's writer thread has stopped".into()),
        }
    }
}

impl<W: Write + Seek + Send + 'static> Drop for LogWriter<W> {
    /// A log dropped unfinished keeps what was put: the batch is handed over and the writer
    /// finishes the file (as [`mcap::Writer`] does when dropped) before the thread ends.
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.hand_over(QueueFull::Wait);
            let _ = self.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::io::{Cursor, SeekFrom};
    use std::sync::{Arc, Condvar, Mutex};

    use super::*;

    /// A file that takes no bytes until its gate opens.
    struct Gated {
        inner: Cursor<Vec<u8>>,
        gate: Arc<(Mutex<bool>, Condvar)>,
        out: Arc<Mutex<Vec<u8>>>,
    }

    impl Gated {
        fn wait(&self) {
            let (open, cv) = &*self.gate;
            let _unused = cv.wait_while(open.lock().unwrap(), |open| !*open).unwrap();
        }
    }

    impl Write for Gated {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.wait();
            self.inner.write(b)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.inner.flush()
        }
    }

    impl Seek for Gated {
        fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(to)
        }
    }

    impl Drop for Gated {
        fn drop(&mut self) {
            *self.out.lock().unwrap() = std::mem::take(self.inner.get_mut());
        }
    }

    const MESSAGES: u32 = 4000;

    /// Puts `MESSAGES` messages of 1000 bytes with the gate shut, opens it after `open_after`
    /// (or once all are put), finishes, and returns the log's messages and the count dropped.
    fn put_through_a_shut_gate(full: QueueFull, open_after: Option<std::time::Duration>) -> (Vec<u32>, u64) {
        // Open while the header is written, then shut.
        let gate = Arc::new((Mutex::new(true), Condvar::new()));
        let out = Arc::new(Mutex::new(Vec::new()));
        let file = Gated { inner: Cursor::new(Vec::new()), gate: gate.clone(), out: out.clone() };
        let opts = mcap::WriteOptions::new().chunk_size(Some(64 * 1024)).compression(None);
        let mut w = opts.create(file).unwrap();
        let schema = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let channel = w.add_channel(schema, "/t", "json", &BTreeMap::new()).unwrap();
        w.flush().unwrap();
        *gate.0.lock().unwrap() = false;
        let mut log = LogWriter::spawn(w, full).unwrap();
        let opener = open_after.map(|d| {
            let gate = gate.clone();
            std::thread::spawn(move || {
                std::thread::sleep(d);
                *gate.0.lock().unwrap() = true;
                gate.1.notify_all();
            })
        });
        for sequence in 0..MESSAGES {
            let header = MessageHeader { channel_id: channel, sequence, log_time: sequence.into(), publish_time: 0 };
            log.put(header, |b| {
                b.extend_from_slice(&[b'x'; 1000]);
                Ok(())
            })
            .unwrap();
        }
        let dropped = log.dropped();
        *gate.0.lock().unwrap() = true;
        gate.1.notify_all();
        if let Some(t) = opener {
            t.join().unwrap();
        }
        let mut w = log.finish().unwrap();
        w.finish().unwrap();
        drop(w);
        let bytes = out.lock().unwrap().clone();
        let seen = mcap::MessageStream::new(&bytes).unwrap().map(|m| m.unwrap().sequence).collect();
        (seen, dropped)
    }

    #[test]
    fn a_full_queue_drops_whole_batches_and_counts_them_and_the_log_keeps_the_rest_in_order() {
        let (seen, dropped) = put_through_a_shut_gate(QueueFull::Drop, None);
        // The writer blocks at its first chunk (64 KiB); the queue then holds 16 batches of 64 KiB:
        // about 1.2 MB of the 4 MB put, the rest is dropped.
        assert!(dropped > 2000, "dropped {dropped}");
        assert_eq!(seen.len() as u64 + dropped, u64::from(MESSAGES));
        assert!(seen.windows(2).all(|w| w[0] < w[1]), "in order");
        assert_eq!(seen[0], 0);
    }

    #[test]
    fn a_waiting_loop_loses_nothing_when_the_writer_falls_behind() {
        let (seen, dropped) = put_through_a_shut_gate(QueueFull::Wait, Some(std::time::Duration::from_millis(200)));
        assert_eq!(dropped, 0);
        assert_eq!(seen, (0..MESSAGES).collect::<Vec<_>>());
    }
}
