//! Where encoded messages go: straight into the MCAP writer, or through a
//! bounded queue to a writer thread that frames and compresses them on
//! another core while the simulation goes on.

use std::io::{Seek, Write};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use mcap::records::MessageHeader;

/// Batches in flight between the recorder and the writer thread. Two keep
/// both sides busy; more would only hold more memory.
const IN_FLIGHT: usize = 3;

/// The messages of one step, encoded back to back into one buffer.
#[derive(Default)]
pub(crate) struct Batch {
    pub(crate) data: Vec<u8>,
    /// Each message's header and the end of its bytes in `data`.
    pub(crate) messages: Vec<(MessageHeader, usize)>,
}

impl Batch {
    pub(crate) fn clear(&mut self) {
        self.data.clear();
        self.messages.clear();
    }

    /// Ends the message that starts after the previous one.
    pub(crate) fn seal(&mut self, header: MessageHeader) {
        self.messages.push((header, self.data.len()));
    }

    fn write_to<W: Write + Seek>(&self, mcap: &mut mcap::Writer<W>) -> mcap::McapResult<()> {
        let mut start = 0;
        for (header, end) in &self.messages {
            mcap.write_to_known_channel(header, &self.data[start..*end])?;
            start = *end;
        }
        Ok(())
    }
}

type Worker<W> = JoinHandle<(mcap::Writer<W>, mcap::McapResult<()>)>;

/// The MCAP writer, owned here or by the writer thread.
pub(crate) enum Output<W: Write + Seek + Send + 'static> {
    Inline(mcap::Writer<W>),
    Threaded {
        to_writer: Option<SyncSender<Batch>>,
        recycled: Receiver<Batch>,
        worker: Option<Worker<W>>,
        /// The writer handed back by a thread that failed.
        failed: Option<mcap::Writer<W>>,
    },
}

impl<W: Write + Seek + Send + 'static> Output<W> {
    /// Hands `mcap` to a writer thread when `background`.
    pub(crate) fn new(mcap: mcap::Writer<W>, background: bool) -> std::io::Result<Self> {
        if !background {
            return Ok(Self::Inline(mcap));
        }
        let (to_writer, from_recorder) = sync_channel::<Batch>(IN_FLIGHT);
        let (to_recorder, recycled) = sync_channel::<Batch>(IN_FLIGHT + 1);
        for _ in 0..IN_FLIGHT {
            let _ = to_recorder.send(Batch::default());
        }
        let worker = std::thread::Builder::new()
            .name("tca-record-writer".into())
            .spawn(move || {
                let mut mcap = mcap;
                for batch in from_recorder {
                    if let Err(e) = batch.write_to(&mut mcap) {
                        // Dropping the queues tells the recorder to stop.
                        return (mcap, Err(e));
                    }
                    let _ = to_recorder.send(batch);
                }
                (mcap, Ok(()))
            })?;
        Ok(Self::Threaded {
            to_writer: Some(to_writer),
            recycled,
            worker: Some(worker),
            failed: None,
        })
    }

    /// Writes `batch` (or queues it) and leaves an empty batch in its place.
    pub(crate) fn submit(&mut self, batch: &mut Batch) -> mcap::McapResult<()> {
        match self {
            Self::Inline(mcap) => {
                batch.write_to(mcap)?;
                batch.clear();
                Ok(())
            }
            Self::Threaded {
                to_writer,
                recycled,
                worker,
                failed,
            } => {
                // Waiting for a recycled batch bounds memory when the writer
                // is the slower side.
                let sent = recycled.recv().ok().and_then(|mut next| {
                    next.clear();
                    std::mem::swap(batch, &mut next);
                    to_writer.as_ref()?.send(next).ok()
                });
                if sent.is_some() {
                    return Ok(());
                }
                to_writer.take();
                let error = match worker.take().map(JoinHandle::join) {
                    Some(Ok((mcap, result))) => {
                        *failed = Some(mcap);
                        result.err()
                    }
                    Some(Err(panic)) => std::panic::resume_unwind(panic),
                    None => None,
                };
                Err(error.unwrap_or(mcap::McapError::AttemptedWriteAfterFailure))
            }
        }
    }

    /// Waits for every queued message to be written and returns the writer,
    /// with the writer thread's error if it failed.
    pub(crate) fn into_writer(self) -> Result<mcap::Writer<W>, mcap::McapError> {
        match self {
            Self::Inline(mcap) => Ok(mcap),
            Self::Threaded {
                mut to_writer,
                recycled,
                worker,
                failed,
            } => {
                to_writer.take();
                drop(recycled);
                match worker.map(JoinHandle::join) {
                    Some(Ok((mcap, Ok(())))) => Ok(mcap),
                    Some(Ok((_, Err(e)))) => Err(e),
                    Some(Err(panic)) => std::panic::resume_unwind(panic),
                    None => {
                        drop(failed);
                        Err(mcap::McapError::AttemptedWriteAfterFailure)
                    }
                }
            }
        }
    }
}
