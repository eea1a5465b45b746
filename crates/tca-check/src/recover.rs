//! `tca recover`: a finished, indexed copy of the complete steps of a
//! damaged or truncated recording.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use mcap::records::{MessageHeader, Metadata, Record};
use tca_schema::run::RunMetadata;
use tca_schema::{MessageEncoding, Metrics, State, metadata, topic};

use crate::read::{Ending, Pass, causes};

/// Writing the copy failed.
#[derive(Debug)]
pub struct RecoverError {
    message: String,
}

impl std::fmt::Display for RecoverError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for RecoverError {}

impl From<mcap::McapError> for RecoverError {
    fn from(e: mcap::McapError) -> Self {
        Self {
            message: format!("writing the recovered file failed: {}", causes(&e)),
        }
    }
}

/// What [`Recovery::finish`] kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// Complete steps written (state and metrics both present).
    pub steps: u64,
    /// The last of them.
    pub last_step: Option<u64>,
    /// Messages written, all channels.
    pub messages: u64,
    /// Messages of incomplete steps, or on undeclared channels, left out.
    pub dropped: u64,
    /// How reading the source ended, in words.
    pub source_ending: String,
    /// Whether the source was a finished file already.
    pub source_complete: bool,
    /// Why the source's `tca.run` does not read as the schema's record (a
    /// newer schema version, a malformed entry), if it does not; the record
    /// is copied as it is all the same.
    pub run_problem: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    State { enc: MessageEncoding },
    Metrics { enc: MessageEncoding },
    Other,
}

/// The messages of the step being read, held until the step is known to
/// be complete.
#[derive(Default)]
struct Pending {
    step: Option<u64>,
    state: bool,
    metrics: bool,
    messages: Vec<(MessageHeader, Vec<u8>)>,
}

/// Copies records into a new MCAP file, keeping schemas, channels (with
/// their ids), metadata and the messages of complete steps.
pub struct Recovery<W: Write + Seek> {
    out: mcap::Writer<W>,
    channels: BTreeMap<u16, Role>,
    schemas_seen: BTreeMap<u16, ()>,
    pending: Pending,
    spare: Vec<Vec<u8>>,
    report: RecoverReport,
    state: State,
    metrics: Metrics,
    failed: Option<RecoverError>,
}

impl<W: Write + Seek> Recovery<W> {
    /// Starts the copy on `w`, zstd-compressed in chunks of `chunk_size`
    /// bytes.
    pub fn new(w: W, chunk_size: u64, library: &str) -> Result<Self, RecoverError> {
        let out = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(chunk_size))
            .profile("")
            .library(library)
            .create(w)?;
        Ok(Self {
            out,
            channels: BTreeMap::new(),
            schemas_seen: BTreeMap::new(),
            pending: Pending::default(),
            spare: Vec::new(),
            report: RecoverReport {
                steps: 0,
                last_step: None,
                messages: 0,
                dropped: 0,
                source_ending: String::new(),
                source_complete: false,
                run_problem: None,
            },
            state: State::default(),
            metrics: Metrics::default(),
            failed: None,
        })
    }

    /// Takes the next record of the damaged file. After a write error,
    /// everything is ignored and [`Recovery::finish`] returns the error.
    pub fn record(&mut self, rec: &Record<'_>) {
        if self.failed.is_some() {
            return;
        }
        if let Err(e) = self.copy(rec) {
            self.failed = Some(e);
        }
    }

    /// Whether a write failed: the caller may stop reading.
    pub fn failed(&self) -> bool {
        self.failed.is_some()
    }

    fn copy(&mut self, rec: &Record<'_>) -> Result<(), RecoverError> {
        match rec {
            // A schema id the file declares twice differently is left at
            // its first declaration; its channels still resolve.
            Record::Schema { header, data }
                if header.id != 0 && !self.schemas_seen.contains_key(&header.id) =>
            {
                self.out
                    .add_schema_with_id(header.id, &header.name, &header.encoding, data)?;
                self.schemas_seen.insert(header.id, ());
            }
            Record::Channel(c) => {
                if self.channels.contains_key(&c.id) {
                    return Ok(());
                }
                if c.schema_id != 0 && !self.schemas_seen.contains_key(&c.schema_id) {
                    // The writer refuses a dangling schema id; so does a
                    // reader, so the channel is useless: its messages drop.
                    return Ok(());
                }
                self.out.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )?;
                // Anything but JSON is read as protobuf: a message that
                // does not decode is dropped either way.
                let enc = MessageEncoding::from_name(&c.message_encoding)
                    .unwrap_or(MessageEncoding::Protobuf);
                let role = match c.topic.as_str() {
                    topic::STATE => Role::State { enc },
                    topic::METRICS => Role::Metrics { enc },
                    _ => Role::Other,
                };
                self.channels.insert(c.id, role);
            }
            // Copied whatever it says (a salvage keeps what it finds), but
            // read as the schema's type, so the report can say when it is
            // not one this version reads.
            Record::Metadata(m) if m.name == metadata::RUN => {
                if let Err(e) = RunMetadata::from_metadata(&m.metadata)
                    && self.report.run_problem.is_none()
                {
                    self.report.run_problem = Some(e.to_string());
                }
                self.out.write_metadata(m)?;
            }
            // A recovered file gets its own record; an older one from a
            // recovery of a recovery would contradict it.
            Record::Metadata(m) if m.name != metadata::RECOVERED => self.out.write_metadata(m)?,
            Record::Message { header, data } => self.message(header, data)?,
            _ => {}
        }
        Ok(())
    }

    fn message(&mut self, header: &MessageHeader, data: &[u8]) -> Result<(), RecoverError> {
        let Some(&role) = self.channels.get(&header.channel_id) else {
            self.report.dropped += 1;
            return Ok(());
        };
        match role {
            Role::State { enc } => {
                let step = tca_schema::decode_state(enc, data, &mut self.state)
                    .ok()
                    .map(|()| self.state.step);
                let Some(step) = step else {
                    self.report.dropped += 1;
                    return Ok(());
                };
                self.flush()?;
                self.pending.step = Some(step);
                self.pending.state = true;
            }
            Role::Metrics { enc } => {
                let step = tca_schema::decode_metrics(enc, data, &mut self.metrics)
                    .ok()
                    .map(|()| self.metrics.step);
                if step.is_none() || step != self.pending.step {
                    self.report.dropped += 1;
                    return Ok(());
                }
                self.pending.metrics = true;
            }
            Role::Other => {
                if self.pending.step.is_none() {
                    // Before the first step: nothing to wait for.
                    self.out.write_to_known_channel(header, data)?;
                    self.report.messages += 1;
                    return Ok(());
                }
            }
        }
        let mut buf = self.spare.pop().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(data);
        self.pending.messages.push((*header, buf));
        Ok(())
    }

    /// Writes the pending step if it is complete, else drops it.
    fn flush(&mut self) -> Result<(), RecoverError> {
        let complete = self.pending.state && self.pending.metrics;
        for (header, data) in self.pending.messages.drain(..) {
            if complete {
                self.out.write_to_known_channel(&header, &data)?;
                self.report.messages += 1;
            } else {
                self.report.dropped += 1;
            }
            self.spare.push(data);
        }
        if complete {
            self.report.steps += 1;
            self.report.last_step = self.pending.step;
        }
        self.pending = Pending {
            messages: std::mem::take(&mut self.pending.messages),
            ..Pending::default()
        };
        Ok(())
    }

    /// Writes the last step if complete, the `tca.recovered` metadata, the
    /// summary section and the footer; hands back the writer (flush it).
    pub fn finish(mut self, pass: &Pass) -> Result<(W, RecoverReport), RecoverError> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        self.flush()?;
        self.report.source_complete = pass.ending == Ending::Complete;
        self.report.source_ending = match &pass.ending {
            Ending::Complete => "finished file".to_string(),
            Ending::Stopped => "stopped".to_string(),
            Ending::Truncated => format!("cut short after {} bytes", pass.bytes),
            Ending::Broken(why) => format!("unreadable after {} records: {why}", pass.records),
            Ending::Io(why) => format!("read error after {} bytes: {why}", pass.bytes),
        };
        use metadata::key;
        let r = &self.report;
        let m = BTreeMap::from([
            (
                key::SCHEMA_VERSION.to_string(),
                tca_schema::SCHEMA_VERSION.to_string(),
            ),
            (key::RECOVERED_STEPS.to_string(), r.steps.to_string()),
            (
                key::LAST_STEP.to_string(),
                r.last_step.map(|s| s.to_string()).unwrap_or_default(),
            ),
            (key::DROPPED_MESSAGES.to_string(), r.dropped.to_string()),
            (key::SOURCE_ENDING.to_string(), r.source_ending.clone()),
        ]);
        self.out.write_metadata(&Metadata {
            name: metadata::RECOVERED.to_string(),
            metadata: m,
        })?;
        self.out.finish()?;
        Ok((self.out.into_inner(), self.report))
    }
}
