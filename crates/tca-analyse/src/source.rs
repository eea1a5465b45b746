//! Reading recordings: metadata from the summary section, `tca.State`
//! frames by one bounded streaming pass.
//!
//! The MCAP parsing is mcap's sans-io [`LinearReader`]: this module owns the
//! file and hands it bytes, so memory is one chunk at a time whatever the
//! file's length. Decoding runs on its own thread and passes a small ring
//! of reused [`State`] buffers to the analysis, so after the first frames
//! nothing is allocated per step (protobuf) and decompression overlaps the
//! measurements.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use std::ops::ControlFlow;

use mcap::records::{Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use tca_check::{Ending, strings_fit};
use tca_schema::run::{RunMetadata, UpdateScheme};
use tca_schema::{MessageEncoding, State, metadata, topic};

/// Frames in flight between the decoding thread and the analysis.
const DEPTH: usize = 4;

/// What went wrong while reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file could not be opened or read.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: io::Error,
    },
    /// Not a readable MCAP file.
    #[error("{path}: not a readable MCAP recording: {cause}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: mcap::McapError,
    },
    /// A `tca.State` message that does not decode.
    #[error("{path}: message {index} on {topic}: {reason}", topic = topic::STATE)]
    Decode {
        /// The file.
        path: PathBuf,
        /// Zero-based index of the message on the channel.
        index: u64,
        /// Why.
        reason: String,
    },
    /// A recording the bounded reader refuses: a record that does not
    /// parse, a chunk beyond the limits derived from the file's size or
    /// with a wrong CRC, bytes after the closing magic, or a file cut short
    /// before its first state.
    #[error("{path}: not a readable MCAP recording: {reason}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Why, in one line.
        reason: String,
    },
    /// A channel whose encoding the analyser does not read.
    #[error("{path}: channel {topic} has message encoding `{encoding}` (expected protobuf or json)", topic = topic::STATE)]
    Encoding {
        /// The file.
        path: PathBuf,
        /// The encoding found.
        encoding: String,
    },
    /// A `tca.run` record that does not read as the schema's
    /// [`RunMetadata`], or of a schema version this tca does not read.
    #[error("{path}: {reason}")]
    RunMetadata {
        /// The file.
        path: PathBuf,
        /// Why, in one line.
        reason: String,
    },
}

/// Opens a recording for reading, refusing anything but a regular file:
/// opening a FIFO without a writer blocks forever, and a device never ends.
/// The type is checked by path first (that never blocks) and again on the
/// open file.
fn open_regular(path: &Path) -> io::Result<File> {
    let not_regular = || io::Error::new(io::ErrorKind::InvalidInput, "not a regular file");
    if !std::fs::metadata(path)?.is_file() {
        return Err(not_regular());
    }
    let file = File::open(path)?;
    if !file.metadata()?.is_file() {
        return Err(not_regular());
    }
    Ok(file)
}

/// [`open_regular`] with the error of a pass over `path`.
fn open_recording(path: &Path) -> Result<File, SourceError> {
    open_regular(path).map_err(|source| SourceError::Io {
        path: path.to_path_buf(),
        cause: source,
    })
}

/// The metadata records of a recording, by name.
pub type MetadataRecords = BTreeMap<String, BTreeMap<String, String>>;

/// Reads every metadata record. Uses the summary section's metadata index
/// when there is one (a few seeks), otherwise scans the file without
/// decompressing its chunks (a recording cut short has no summary).
pub fn read_metadata(path: &Path) -> Result<MetadataRecords, SourceError> {
    let io_err = |source| SourceError::Io {
        path: path.to_path_buf(),
        cause: source,
    };
    let mcap_err = |source| SourceError::Mcap {
        path: path.to_path_buf(),
        cause: source,
    };
    let mut file = open_regular(path).map_err(io_err)?;
    if let Ok(Some(summary)) = read_summary(&mut file)
        && !summary.metadata_indexes.is_empty()
    {
        let mut out = MetadataRecords::new();
        let mut buf = Vec::new();
        let file_len = file.metadata().map_err(io_err)?.len();
        for index in &summary.metadata_indexes {
            // A damaged index must not make us allocate beyond the file.
            if index
                .offset
                .checked_add(index.length)
                .is_none_or(|end| end > file_len)
            {
                return Err(mcap_err(mcap::McapError::BadIndex));
            }
            file.seek(SeekFrom::Start(index.offset)).map_err(io_err)?;
            buf.resize(index.length as usize, 0);
            file.read_exact(&mut buf).map_err(io_err)?;
            // The index points at the whole record: opcode, u64 length, body.
            if buf.len() < 9 || buf[0] != op::METADATA || !strings_fit(op::METADATA, &buf[9..]) {
                return Err(mcap_err(mcap::McapError::BadIndex));
            }
            if let Record::Metadata(m) =
                mcap::parse_record(op::METADATA, &buf[9..]).map_err(mcap_err)?
            {
                out.insert(m.name, m.metadata);
            }
        }
        return Ok(out);
    }
    file.seek(SeekFrom::Start(0)).map_err(io_err)?;
    scan_metadata(file, path)
}

fn read_summary(file: &mut File) -> Result<Option<mcap::Summary>, SourceError> {
    if !summary_strings_fit(file) {
        return Ok(None);
    }
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        let event = event.map_err(|source| SourceError::Mcap {
            path: PathBuf::new(),
            cause: source,
        })?;
        let io = |source| SourceError::Io {
            path: PathBuf::new(),
            cause: source,
        };
        match event {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(io)?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(io)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Whether the summary section, if the file has one, is a sequence of
/// whole records each of whose declared strings fits in its record. The
/// mcap crate's summary reader reserves a string's declared length before
/// reading it, so a damaged summary must not reach it; without a usable
/// summary the metadata comes from a linear scan instead.
fn summary_strings_fit(file: &mut File) -> bool {
    // The footer record: opcode, u64 length 20, summary_start,
    // summary_offset_start, CRC; then the 8-byte magic.
    const FOOTER: u64 = 1 + 8 + 20;
    let check = |file: &mut File| -> io::Result<bool> {
        let len = file.metadata()?.len();
        let Some(footer_at) = len.checked_sub(FOOTER + 8) else {
            return Ok(true);
        };
        let mut footer = [0u8; FOOTER as usize];
        file.seek(SeekFrom::Start(footer_at))?;
        file.read_exact(&mut footer)?;
        if footer[0] != op::FOOTER {
            return Ok(true);
        }
        let start = u64::from_le_bytes(footer[9..17].try_into().expect("8 bytes"));
        if start == 0 {
            return Ok(true);
        }
        if start > footer_at {
            return Ok(false);
        }
        let mut section = vec![0u8; (footer_at - start) as usize];
        file.seek(SeekFrom::Start(start))?;
        file.read_exact(&mut section)?;
        let mut rest = &section[..];
        while !rest.is_empty() {
            if rest.len() < 9 {
                return Ok(false);
            }
            let body_len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
            let Some(body) = usize::try_from(body_len)
                .ok()
                .and_then(|n| rest.get(9..9usize.checked_add(n)?))
            else {
                return Ok(false);
            };
            if !strings_fit(rest[0], body) {
                return Ok(false);
            }
            rest = &rest[9 + body.len()..];
        }
        Ok(true)
    };
    let fits = check(file).unwrap_or(false);
    let _ = file.seek(SeekFrom::Start(0));
    fits
}

/// The limits of `tca check`'s reader for this file: a record or chunk at
/// most `EXPANSION` times the file (and an absolute cap), all chunks
/// together at most that. A declared length beyond them is damage (or a
/// killed writer's placeholder of all ones), which without a limit the
/// reader would trust (overflowing or allocating it).
fn limits(file: &File) -> tca_check::ReadOptions {
    let len = file.metadata().map_or(u64::MAX, |m| m.len());
    tca_check::ReadOptions::for_len(len)
}

fn record_limit(file: &File) -> usize {
    limits(file).record_limit
}

/// A linear pass over the top-level records only: chunks are skipped
/// unopened, and a truncated tail ends the scan without error.
fn scan_metadata(mut file: File, path: &Path) -> Result<MetadataRecords, SourceError> {
    let opts = LinearReaderOptions::default()
        .with_emit_chunks(true)
        .with_skip_end_magic(true)
        .with_record_length_limit(record_limit(&file));
    let mut reader = LinearReader::new_with_options(opts);
    let mut out = MetadataRecords::new();
    while let Some(event) = reader.next_event() {
        let Ok(event) = event else { break };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = file
                    .read(reader.insert(need))
                    .map_err(|source| SourceError::Io {
                        path: path.to_path_buf(),
                        cause: source,
                    })?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record {
                opcode: op::METADATA,
                data,
            } => {
                if !strings_fit(op::METADATA, data) {
                    continue;
                }
                if let Ok(Record::Metadata(m)) = mcap::parse_record(op::METADATA, data) {
                    out.insert(m.name, m.metadata);
                }
            }
            LinearReadEvent::Record { .. } => {}
        }
    }
    Ok(out)
}

/// The run parameters a recording carries in its `tca.run` metadata.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunInfo {
    /// Warm-up steps W.
    pub warmup: Option<u64>,
    /// Measured steps T requested.
    pub steps: Option<u64>,
    /// The full run configuration, as recorded (its JSON form).
    pub config: Option<serde_json::Value>,
    /// Maximum speed.
    pub vmax: Option<u8>,
    /// The whole record, read as the schema's type (`None`: the recording
    /// has no `tca.run`).
    pub meta: Option<RunMetadata>,
    /// Every key of `tca.run`, verbatim.
    pub raw: BTreeMap<String, String>,
}

impl RunInfo {
    /// Parses the `tca.run` record (absent: everything unknown). A record
    /// that is not a `tca.run` of a version this tca reads is refused.
    pub fn from_metadata(records: &MetadataRecords, path: &Path) -> Result<Self, SourceError> {
        let Some(run) = records.get(metadata::RUN) else {
            return Ok(Self::default());
        };
        let meta = RunMetadata::from_metadata(run).map_err(|e| SourceError::RunMetadata {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        // Serialising the record's own types into JSON cannot fail.
        let config = serde_json::to_value(&meta.config).ok();
        Ok(Self {
            warmup: Some(meta.warmup),
            steps: Some(meta.steps),
            config,
            vmax: Some(meta.config.vmax.min(255) as u8),
            raw: run.clone(),
            meta: Some(meta),
        })
    }

    /// The vehicle length L in cells (1 unless the recording says).
    pub fn length(&self) -> u32 {
        self.meta.as_ref().map_or(1, |m| m.config.length()).max(1)
    }

    /// The length of a cell in metres: 7.5 m / L, so that a vehicle of L
    /// cells stays the 7.5 m of the one-cell models and speeds and densities
    /// in km/h and vehicles/km keep their meaning.
    pub fn cell_metres(&self) -> f64 {
        crate::report::CELL_METRES / f64::from(self.length())
    }

    /// The update scheme of the recorded model, when the recording says.
    pub fn scheme(&self) -> Option<UpdateScheme> {
        self.meta.as_ref()?.update_scheme()
    }

    /// The measured window: steps W + 1 ..= W + T (the state at step W is
    /// the last warm-up configuration), or `None` if the recording does not
    /// say.
    pub fn measured_window(&self) -> Option<(u64, Option<u64>)> {
        let w = self.warmup?;
        Some((w + 1, self.steps.map(|t| w + t)))
    }
}

/// Counts of one streaming pass.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// `tca.State` messages decoded.
    pub decoded: u64,
    /// Messages skipped unopened because their step was before the window.
    pub skipped: u64,
    /// Vehicle-steps decoded.
    pub vehicle_steps: u64,
    /// Bytes of the file read.
    pub bytes_read: u64,
    /// Whether the file ended before its end magic (a cut-short recording).
    pub truncated: bool,
    /// The last step read, decoded or skipped.
    pub last_step: Option<u64>,
}

/// Whether the consumer wants more frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Go on.
    Continue,
    /// Stop reading.
    Stop,
}

enum Item {
    State(State),
    Error(SourceError),
}

/// Where a pass over a recording decodes its messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoding {
    /// On a second thread, while `consume` runs on the caller's.
    Pipelined,
    /// Alternating with `consume` on the calling thread: for batch mode,
    /// where recordings already run in parallel, and to measure the
    /// analysis cost on its own.
    Inline,
}

/// Streams the `tca.State` messages of `path` with steps in
/// `from ..= to` to `consume`, in file order, decoded as `decoding` says.
/// Messages before `from` are skipped without decoding, and reading stops
/// after the first message past `to`.
pub fn stream_states<E>(
    path: &Path,
    from: u64,
    to: Option<u64>,
    decoding: Decoding,
    mut consume: impl FnMut(&State) -> Result<Flow, E>,
) -> Result<Result<StreamStats, E>, SourceError> {
    let file = open_recording(path)?;
    if decoding == Decoding::Pipelined {
        return std::thread::scope(|s| {
            let (full_tx, full_rx) = mpsc::sync_channel::<Item>(DEPTH);
            let (empty_tx, empty_rx) = mpsc::channel::<State>();
            for _ in 0..DEPTH {
                let _ = empty_tx.send(State::default());
            }
            let decoder = s.spawn(move || {
                let mut next = move || empty_rx.recv().ok();
                decode_file(file, path, from, to, &mut next, &mut |item| {
                    full_tx.send(item).is_ok()
                })
            });
            let outcome = (|| {
                for item in full_rx {
                    match item {
                        Item::Error(e) => return Ok(Err(e)),
                        Item::State(state) => match consume(&state) {
                            Ok(Flow::Continue) => {
                                let _ = empty_tx.send(state);
                            }
                            Ok(Flow::Stop) => break,
                            Err(e) => return Err(e),
                        },
                    }
                }
                Ok(Ok(()))
            })();
            // Dropping both channel ends (done when `outcome` returns) lets a
            // decoder that is still reading notice and stop.
            drop(empty_tx);
            let stats = decoder.join().expect("the decoding thread does not panic");
            match outcome {
                Err(e) => Ok(Err(e)),
                Ok(Err(source_err)) => Err(source_err),
                Ok(Ok(())) => Ok(Ok(stats)),
            }
        });
    }
    // One buffer, handed out and given back after each message.
    let spare = std::cell::RefCell::new(Some(State::default()));
    let mut failure: Option<Result<E, SourceError>> = None;
    let stats = decode_file(
        file,
        path,
        from,
        to,
        &mut || spare.borrow_mut().take(),
        &mut |item| match item {
            Item::State(s) => {
                let flow = consume(&s);
                *spare.borrow_mut() = Some(s);
                match flow {
                    Ok(Flow::Continue) => true,
                    Ok(Flow::Stop) => false,
                    Err(e) => {
                        failure = Some(Ok(e));
                        false
                    }
                }
            }
            Item::Error(e) => {
                failure = Some(Err(e));
                false
            }
        },
    );
    match failure {
        None => Ok(Ok(stats)),
        Some(Ok(e)) => Ok(Err(e)),
        Some(Err(e)) => Err(e),
    }
}

/// Decodes every `tca.State` of `path` on the calling thread and does
/// nothing else: the baseline cost of decompressing and decoding, for the
/// benchmark.
pub fn decode_only(path: &Path) -> Result<StreamStats, SourceError> {
    let pass = stream_states(path, 0, None, Decoding::Inline, |s| {
        std::hint::black_box(s);
        Ok::<_, std::convert::Infallible>(Flow::Continue)
    })?;
    pass.map_err(|never| match never {})
}

/// The decoding loop: one bounded pass over `file`'s records (the reader
/// `tca check` uses, [`tca_check::read_records`]), sending each wanted state
/// (in a buffer from `next_buffer`) to `send`, which returns false to stop.
fn decode_file(
    file: File,
    path: &Path,
    from: u64,
    to: Option<u64>,
    next_buffer: &mut dyn FnMut() -> Option<State>,
    send: &mut dyn FnMut(Item) -> bool,
) -> StreamStats {
    let mut stats = StreamStats::default();
    let opts = limits(&file);
    // Per channel id: the encoding of `/tca/state`'s channel, `None` for
    // every other channel.
    let mut channels: Vec<Option<MessageEncoding>> = Vec::new();
    let mut index = 0u64;
    // A buffer taken but not sent (its message was skipped), kept for the
    // next message so the ring of buffers never shrinks.
    let mut held: Option<State> = None;
    let mut failure: Option<SourceError> = None;
    // Whether the consumer (or the window) ended the pass: nothing is
    // wrong with the rest of the file then, whatever it holds.
    let mut done = false;
    let pass = tca_check::read_records(file, &opts, |rec| {
        match rec {
            Record::Channel(c) if c.topic == topic::STATE => {
                let Some(enc) = MessageEncoding::from_name(&c.message_encoding) else {
                    failure = Some(SourceError::Encoding {
                        path: path.to_path_buf(),
                        encoding: c.message_encoding.clone(),
                    });
                    return ControlFlow::Break(());
                };
                let id = usize::from(c.id);
                if channels.len() <= id {
                    channels.resize(id + 1, None);
                }
                channels[id] = Some(enc);
            }
            Record::Message { header, data } => {
                let Some(enc) = channels
                    .get(usize::from(header.channel_id))
                    .copied()
                    .flatten()
                else {
                    return ControlFlow::Continue(());
                };
                let this = index;
                index += 1;
                if enc == MessageEncoding::Protobuf
                    && let Some(step) = peek_step(&data)
                {
                    stats.last_step = Some(step);
                    if step < from {
                        stats.skipped += 1;
                        return ControlFlow::Continue(());
                    }
                    if to.is_some_and(|to| step > to) {
                        done = true;
                        return ControlFlow::Break(());
                    }
                }
                let Some(mut state) = held.take().or_else(&mut *next_buffer) else {
                    done = true;
                    return ControlFlow::Break(());
                };
                if let Err(e) = tca_schema::decode_state(enc, &data, &mut state) {
                    failure = Some(SourceError::Decode {
                        path: path.to_path_buf(),
                        index: this,
                        reason: e.to_string(),
                    });
                    return ControlFlow::Break(());
                }
                stats.last_step = Some(state.step);
                if state.step < from {
                    stats.skipped += 1;
                    held = Some(state);
                    return ControlFlow::Continue(());
                }
                if to.is_some_and(|to| state.step > to) {
                    done = true;
                    return ControlFlow::Break(());
                }
                stats.decoded += 1;
                stats.vehicle_steps += state.speed.len() as u64;
                if !send(Item::State(state)) {
                    done = true;
                    return ControlFlow::Break(());
                }
            }
            _ => {}
        }
        ControlFlow::Continue(())
    });
    stats.bytes_read = pass.bytes;
    let damaged = |reason: String| SourceError::Damaged {
        path: path.to_path_buf(),
        reason,
    };
    let failure = failure.or(match pass.ending {
        Ending::Complete | Ending::Stopped => None,
        // A recording cut short (killed recorder): keep what was read.
        Ending::Truncated if stats.decoded > 0 || stats.skipped > 0 => {
            stats.truncated = true;
            None
        }
        Ending::Truncated => Some(damaged(format!(
            "the file ends after {} bytes, inside a record or before its footer",
            pass.bytes
        ))),
        Ending::Broken(why) => Some(damaged(why)),
        Ending::Io(why) => Some(SourceError::Io {
            path: path.to_path_buf(),
            cause: io::Error::other(why),
        }),
    });
    if let Some(e) = failure
        && !done
    {
        send(Item::Error(e));
    }
    stats
}

/// The step of a protobuf `tca.State` without decoding the rest: field 1
/// (varint) comes first in canonical encoding, and a missing field 1 means
/// step 0. `None` if the bytes do not start that way (decode fully then).
fn peek_step(bytes: &[u8]) -> Option<u64> {
    match bytes.first() {
        Some(0x08) => {
            let mut step = 0u64;
            for (i, &b) in bytes[1..].iter().take(10).enumerate() {
                step |= u64::from(b & 0x7f) << (7 * i);
                if b & 0x80 == 0 {
                    return Some(step);
                }
            }
            None
        }
        // Field 2 (cells) first: step is the default, 0.
        Some(0x10) => Some(0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn peeks_the_step_of_canonical_protobuf() {
        let mut s = State::default();
        // One vehicle, at cell 1 with speed 2, on a ring of 10 cells.
        s.fill_from_positions(300, 10, &[1], &[2]);
        assert_eq!(peek_step(&s.encode_to_vec()), Some(300));
        let s0 = State {
            step: 0,
            ..s.clone()
        };
        assert_eq!(peek_step(&s0.encode_to_vec()), Some(0));
        assert_eq!(peek_step(&[0x22, 0x01]), None);
    }

    #[test]
    fn measured_window_follows_warmup_and_steps() {
        let info = RunInfo {
            warmup: Some(100),
            steps: Some(50),
            ..RunInfo::default()
        };
        assert_eq!(info.measured_window(), Some((101, Some(150))));
        let none = RunInfo::from_metadata(&MetadataRecords::new(), Path::new("x")).unwrap();
        assert_eq!(none.measured_window(), None);
        let mut records = MetadataRecords::new();
        records.insert(metadata::RUN.to_string(), BTreeMap::new());
        let e = RunInfo::from_metadata(&records, Path::new("x")).unwrap_err();
        assert!(e.to_string().starts_with("x: tca.run has no"), "{e}");
    }
}
