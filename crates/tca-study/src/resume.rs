//! Resuming a recorded run that was killed or interrupted (`tca run
//! --resume`): the recording's last checkpoint (`/tca/checkpoint`, the
//! random streams' state) with the `/tca/state` of the same step puts a
//! fresh ring exactly where the run was, the messages up to that step are
//! copied into a new recording, and the run goes on to the steps it was
//! asked for. The finished file holds the messages an uninterrupted run
//! writes, and its averages are the uninterrupted ones: the measured steps
//! before the checkpoint are rebuilt from their `/tca/metrics`.
//!
//! Two passes over the source, each through `tca-check`'s bounded reader
//! (a chunk cut by the kill contributes nothing): [`Partial::read`] finds
//! the last usable checkpoint, [`Partial::resume`] copies up to it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Seek, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use mcap::records::Record;
use tca_check::{ReadOptions, read_records};
use tca_record::{Identities, Outcome, RecordError, Recorder, RoadOutcome};
use tca_schema::run::RunMetadata;
use tca_schema::{MessageEncoding, Metrics, State, metadata, topic};
use tca_sim::{
    Accumulator, Config, Generators, LaneAccumulator, Measurement, MultiLane, Ring, RuleSet,
    SavedLane, SavedOpen,
};

use crate::{Result, StudyError, failed, usage};

/// Where a resumed run reads from and what it writes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Source {
    /// The recording to continue: a partial file a killed run left, or an
    /// interrupted recording under its final name.
    pub file: PathBuf,
    /// The name the finished recording gets (the killed run's `--out`).
    pub out: PathBuf,
}

/// The process id in a partial file's name `.NAME.partial-PID`, and NAME.
fn partial_name(name: &str) -> Option<(&str, u32)> {
    let rest = name.strip_prefix('.')?;
    let (base, pid) = rest.rsplit_once(".partial-")?;
    Some((base, pid.parse().ok()?)).filter(|(b, _)| !b.is_empty())
}

/// The recording `given` names: the partial file itself, or a name given
/// with `--out` (its newest partial file left by a process no longer
/// running, else the file of that name, which must then be an
/// interrupted recording).
pub fn find_source(given: &Path) -> Result<Source> {
    let name = given
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = match given.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if let Some((base, _)) = partial_name(&name) {
        if !given.is_file() {
            return Err(usage(format!("--resume: cannot open {}", given.display())));
        }
        return Ok(Source {
            file: given.to_path_buf(),
            out: given.with_file_name(base),
        });
    }
    let mut partials = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for e in entries.flatten() {
            let file = e.file_name().to_string_lossy().into_owned();
            let Some((base, pid)) = partial_name(&file) else {
                continue;
            };
            if base != name {
                continue;
            }
            if pid != std::process::id() && tca_output::pid_alive(pid) {
                return Err(usage(format!(
                    "--resume: {} is still being written by process {pid}",
                    given.display()
                )));
            }
            let modified = e.metadata().and_then(|m| m.modified()).ok();
            partials.push((modified, e.path()));
        }
    }
    partials.sort();
    if let Some((_, file)) = partials.pop() {
        return Ok(Source {
            file,
            out: given.to_path_buf(),
        });
    }
    if given.is_file() {
        return Ok(Source {
            file: given.to_path_buf(),
            out: given.to_path_buf(),
        });
    }
    if given.exists() {
        return Err(usage(format!(
            "--resume: {} is not a regular file",
            given.display()
        )));
    }
    Err(usage(format!(
        "--resume: neither {} nor a partial file of it (.{name}.partial-PID) exists",
        given.display()
    )))
}

/// The configuration at the checkpoint a run continues from.
#[derive(Debug, Clone)]
struct Restart {
    step: u64,
    positions: Vec<u32>,
    speeds: Vec<u8>,
    next_id: u64,
    exited: Vec<u8>,
    /// The brake lights at the step (brake-light model; empty otherwise).
    brake: Vec<u8>,
    generators: Generators,
    /// A ring of several road lanes: the rest of its state (positions and
    /// speeds above are then in identity order).
    road: Option<RoadRestart>,
}

/// What a checkpoint of a ring of several road lanes adds, with the road
/// lane of each vehicle of its step.
#[derive(Debug, Clone)]
struct RoadRestart {
    /// Each vehicle's road lane, in identity order.
    lanes: Vec<u8>,
    /// Each road lane's generators.
    generators: Vec<Generators>,
    /// The lane-change stream's state.
    lane_change: [u64; 4],
    /// Per road lane, the identity its ring order starts with (on an open
    /// road, the index of its first vehicle in the state).
    first: Vec<u32>,
    /// An open road (schema version 7): what its state adds.
    open: Option<OpenRestart>,
}

/// What the state of an open road of several road lanes adds to its
/// configuration for a restart.
#[derive(Debug, Clone)]
struct OpenRestart {
    /// Each vehicle's identity, in the state's order.
    ids: Vec<u64>,
    /// Per road lane, its next identity.
    next_ids: Vec<u64>,
    /// Leavers' speeds and road lanes.
    exited: Vec<u8>,
    exit_lanes: Vec<u8>,
}

/// Each road lane's identities, next identity and latest leavers of an
/// open-road restart, the road lanes' vehicles given as indices into the
/// state in ring order; `None` unless they fit.
fn saved_open(open: &OpenRestart, lanes: &[Vec<u32>]) -> Option<Vec<SavedOpen>> {
    if open.next_ids.len() != lanes.len() || open.exit_lanes.len() != open.exited.len() {
        return None;
    }
    lanes
        .iter()
        .enumerate()
        .map(|(l, lane)| {
            let ids = lane
                .iter()
                .map(|&i| open.ids.get(i as usize).copied())
                .collect::<Option<Vec<_>>>()?;
            let exited = open
                .exited
                .iter()
                .zip(&open.exit_lanes)
                .filter(|&(_, &el)| usize::from(el) == l)
                .map(|(&v, _)| v)
                .collect();
            Some(SavedOpen {
                ids,
                next_id: open.next_ids[l],
                exited,
            })
        })
        .collect()
}

/// A recording read for resuming.
#[derive(Debug, Clone)]
pub struct Partial {
    /// The file read.
    pub file: PathBuf,
    /// Its `tca.run`.
    pub run: RunMetadata,
    /// The simulator's configuration it records.
    pub config: Config,
    /// The last complete step in the file (state and metrics), if any.
    pub last_step: Option<u64>,
    restart: Option<Restart>,
}

/// What a message's channel is, by topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    State(MessageEncoding),
    Metrics(MessageEncoding),
    Checkpoint(MessageEncoding),
    Other,
}

fn role_of(c: &mcap::records::Channel) -> Role {
    let enc = MessageEncoding::from_name(&c.message_encoding).unwrap_or(MessageEncoding::Protobuf);
    match c.topic.as_str() {
        topic::STATE => Role::State(enc),
        topic::METRICS => Role::Metrics(enc),
        topic::CHECKPOINT => Role::Checkpoint(enc),
        _ => Role::Other,
    }
}

/// Positions in driving order from a state's first position and gaps.
fn positions_of(s: &State, out: &mut Vec<u32>) {
    out.clear();
    let cells = u64::from(s.cells.max(1));
    let mut at = u64::from(s.first_position);
    for &g in &s.gap {
        out.push((at % cells) as u32);
        at += u64::from(g) + 1;
    }
}

/// Bytes of one segment stream's state in a checkpoint.
const STREAM_BYTES: usize = 4 * tca_sim::rng::LANES * 8;

/// The segment streams of `bytes` (a whole number of streams).
fn streams_of(bytes: &[u8]) -> Vec<[[u64; tca_sim::rng::LANES]; 4]> {
    const LANES: usize = tca_sim::rng::LANES;
    let word = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    bytes
        .chunks_exact(STREAM_BYTES)
        .map(|s| {
            let mut state = [[0u64; LANES]; 4];
            for (i, w) in s.chunks_exact(8).enumerate() {
                state[i / LANES][i % LANES] = word(w);
            }
            state
        })
        .collect()
}

/// Four little-endian state words from 32 bytes.
fn words_of(bytes: &[u8]) -> [u64; 4] {
    let mut words = [0u64; 4];
    for (i, w) in bytes.chunks_exact(8).take(4).enumerate() {
        words[i] = u64::from_le_bytes(w.try_into().expect("8 bytes"));
    }
    words
}

/// The generators a checkpoint holds, if it is well formed.
fn generators_of(c: &tca_schema::Checkpoint) -> Option<Generators> {
    if c.lanes as usize != tca_sim::rng::LANES
        || !c.streams.len().is_multiple_of(STREAM_BYTES)
        || c.sequential.len() != 32
    {
        return None;
    }
    Some(Generators {
        streams: streams_of(&c.streams),
        sequential: words_of(&c.sequential),
    })
}

/// The generators of each of `road_lanes` road lanes and the lane-change
/// stream a multi-lane checkpoint holds, if it is well formed.
fn road_generators_of(
    c: &tca_schema::Checkpoint,
    road_lanes: usize,
) -> Option<(Vec<Generators>, [u64; 4])> {
    let counts = &c.road_lane_streams;
    let total: u64 = counts.iter().map(|&n| u64::from(n)).sum();
    if c.lanes as usize != tca_sim::rng::LANES
        || counts.len() != road_lanes
        || c.road_lane_first.len() != road_lanes
        || c.sequential.len() != 32 * road_lanes
        || c.lane_change.len() != 32
        || c.streams.len() as u64 != total * STREAM_BYTES as u64
    {
        return None;
    }
    let mut at = 0;
    let generators = counts
        .iter()
        .zip(c.sequential.chunks_exact(32))
        .map(|(&n, seq)| {
            let end = at + n as usize * STREAM_BYTES;
            let g = Generators {
                streams: streams_of(&c.streams[at..end]),
                sequential: words_of(seq),
            };
            at = end;
            g
        })
        .collect();
    Some((generators, words_of(&c.lane_change)))
}

/// Each road lane's vehicles of a multi-lane restart as the road's rings
/// hold them (ring order, starting with the identity the checkpoint names),
/// and their identities; `None` if the step does not describe such a road.
fn saved_lanes<R: RuleSet>(
    restart: &Restart,
    road: &RoadRestart,
) -> Option<(Vec<SavedLane>, Vec<Vec<u32>>)> {
    let n = restart.positions.len();
    let count = road.generators.len();
    if road.lanes.len() != n || (R::STATEFUL && restart.brake.len() != n) {
        return None;
    }
    let mut ids: Vec<Vec<u32>> = vec![Vec::new(); count];
    for (i, &l) in road.lanes.iter().enumerate() {
        ids.get_mut(usize::from(l))?.push(i as u32);
    }
    let mut saved = Vec::with_capacity(count);
    for (l, lane) in ids.iter_mut().enumerate() {
        lane.sort_by_key(|&i| restart.positions[i as usize]);
        if !lane.is_empty() {
            let start = lane.iter().position(|&i| i == road.first[l])?;
            lane.rotate_left(start);
        }
        let of = |i: &u32| *i as usize;
        saved.push(SavedLane {
            positions: lane.iter().map(|i| restart.positions[of(i)]).collect(),
            speeds: lane.iter().map(|i| restart.speeds[of(i)]).collect(),
            states: if R::STATEFUL {
                lane.iter().map(|i| restart.brake[of(i)]).collect()
            } else if R::LEADER {
                vec![0; lane.len()]
            } else {
                Vec::new()
            },
            generators: road.generators[l].clone(),
        });
    }
    Some((saved, ids))
}

fn open(path: &Path) -> Result<(BufReader<File>, ReadOptions)> {
    let file = File::open(path)
        .map_err(|e| usage(format!("--resume: cannot open {}: {e}", path.display())))?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    Ok((
        BufReader::with_capacity(1 << 20, file),
        ReadOptions::for_len(len),
    ))
}

impl Partial {
    /// Reads `path` up to where it can be read: its `tca.run`, whether a
    /// finished file is marked interrupted (a complete one has nothing to
    /// resume), and its last checkpoint that follows a complete step.
    pub fn read(path: &Path) -> Result<Self> {
        let (src, opts) = open(path)?;
        let mut run = None;
        let mut run_error = None;
        let mut interrupted = None;
        let mut roles = BTreeMap::new();
        let mut state = State::default();
        let mut metrics = Metrics::default();
        let (mut state_step, mut metrics_step) = (None, None);
        let mut restart: Option<Restart> = None;
        let mut positions = Vec::new();
        read_records(src, &opts, |rec| {
            match rec {
                Record::Metadata(m) if m.name == metadata::RUN => {
                    match RunMetadata::from_metadata(&m.metadata) {
                        Ok(r) => run = Some(r),
                        Err(e) => run_error = Some(e.to_string()),
                    }
                }
                Record::Metadata(m) if m.name == metadata::SUMMARY => {
                    interrupted = m.metadata.get(metadata::key::INTERRUPTED).cloned();
                }
                Record::Channel(c) => {
                    roles.insert(c.id, role_of(&c));
                }
                Record::Message { header, data } => match roles.get(&header.channel_id) {
                    Some(&Role::State(enc)) => {
                        state_step = tca_schema::decode_state(enc, &data, &mut state)
                            .ok()
                            .map(|()| state.step);
                    }
                    Some(&Role::Metrics(enc)) => {
                        metrics_step = tca_schema::decode_metrics(enc, &data, &mut metrics)
                            .ok()
                            .map(|()| metrics.step);
                    }
                    Some(&Role::Checkpoint(enc)) => {
                        let c = tca_schema::decode_checkpoint(enc, &data).ok();
                        let road_lanes = run
                            .as_ref()
                            .map_or(1, |r: &RunMetadata| r.config.road_lanes() as usize);
                        let (g, road) = if road_lanes > 1 {
                            let road = c.as_ref().and_then(|c| {
                                road_generators_of(c, road_lanes).map(|(generators, lc)| {
                                    RoadRestart {
                                        lanes: state.lane.clone(),
                                        generators,
                                        lane_change: lc,
                                        first: c.road_lane_first.clone(),
                                        open: state.open.then(|| OpenRestart {
                                            ids: state.id.clone(),
                                            next_ids: state.lane_next_id.clone(),
                                            exited: state.exit_speed.clone(),
                                            exit_lanes: state.exit_lane.clone(),
                                        }),
                                    }
                                })
                            });
                            let unused = Generators {
                                streams: Vec::new(),
                                sequential: [0; 4],
                            };
                            (road.as_ref().map(|_| unused), road)
                        } else {
                            (c.as_ref().and_then(generators_of), None)
                        };
                        if let (Some(c), Some(generators)) = (c, g)
                            && state_step == Some(c.step)
                            && metrics_step == Some(c.step)
                        {
                            positions_of(&state, &mut positions);
                            restart = Some(Restart {
                                step: c.step,
                                positions: positions.clone(),
                                speeds: state.speed.clone(),
                                next_id: state.next_id,
                                exited: state.exit_speed.clone(),
                                brake: state.brake.clone(),
                                generators,
                                road,
                            });
                        }
                    }
                    _ => {}
                },
                _ => {}
            }
            ControlFlow::Continue(())
        });
        // Not a tca recording (not MCAP, another tool's, cut before its
        // tca.run): the file, not the request, is at fault.
        let Some(run) = run else {
            return Err(failed(match run_error {
                Some(e) => format!("--resume: {}: {e}", path.display()),
                None => format!(
                    "--resume: {} holds no tca.run record: not a tca recording, or cut before it",
                    path.display()
                ),
            }));
        };
        if interrupted.as_deref() == Some("false") {
            return Err(usage(format!(
                "--resume: {} is a complete recording; there is nothing to resume",
                path.display()
            )));
        }
        if run.rng_algorithm != tca_sim::RNG_ALGORITHM {
            return Err(usage(format!(
                "--resume: {} was recorded with other random streams ({}); this tca cannot continue it",
                path.display(),
                run.rng_algorithm
            )));
        }
        let config = tca_record::sim_config(&run.config).ok_or_else(|| {
            usage(format!(
                "--resume: {} records a configuration this tca does not run (model `{}`)",
                path.display(),
                run.config.model
            ))
        })?;
        Ok(Self {
            file: path.to_path_buf(),
            run,
            config,
            last_step: state_step.filter(|&s| metrics_step == Some(s)),
            restart,
        })
    }

    /// The step the run continues from: its last checkpoint, or 0 (a run
    /// started again) when the file has none.
    pub fn step(&self) -> u64 {
        self.restart.as_ref().map_or(0, |r| r.step)
    }

    /// The steps the resumed recording's `tca.run` lists as resumed from:
    /// the source's, and this one.
    pub fn resumed(&self) -> Vec<u64> {
        let mut r = self.run.resumed.clone();
        r.push(self.step());
        r
    }

    /// Continues the run into `rec` (started with
    /// [`Recorder::resuming`] and the source's options): copies the
    /// source's messages up to the checkpoint, moves `ring` (fresh from
    /// [`Partial::config`]) there and records the remaining steps, as
    /// `tca_record::record_run` would have.
    pub fn resume<W: Write + Seek + Send + 'static, R: RuleSet>(
        &self,
        rec: &mut Recorder<W>,
        ring: &mut Ring<R>,
        stop: &AtomicBool,
        progress: impl FnMut(u64),
    ) -> Result<Outcome> {
        let (warmup, steps) = (self.run.warmup, self.run.steps);
        let recording = |e: RecordError| failed(format!("recording: {e}"));
        let Some(restart) = &self.restart else {
            return tca_record::record_run(rec, ring, warmup, steps, stop, progress)
                .map_err(recording);
        };
        let (acc, _) = self.copy(rec, restart)?;
        let unrestorable = |why: &dyn std::fmt::Display| self.unrestorable(restart, why);
        ring.restore(
            restart.step,
            (restart.positions.clone(), restart.speeds.clone()),
            (restart.next_id, restart.exited.clone()),
            &restart.generators,
        )
        .and_then(|()| {
            // The brake lights, for the model that has them (a recording of
            // it without them does not restore: they are half its state).
            if R::STATEFUL {
                ring.restore_states(restart.brake.clone())
            } else {
                Ok(())
            }
        })
        .map_err(|e| unrestorable(&e))?;
        tca_record::continue_run(rec, ring, acc, (warmup, steps), stop, progress, |r| {
            (r.rule().current_p(), r.rule().current_p0())
        })
        .map_err(recording)
    }

    /// Continues a run of several road lanes into `rec` as
    /// [`Partial::resume`] does for one ring: `road` fresh from
    /// [`Partial::config`].
    pub fn resume_road<W: Write + Seek + Send + 'static, R: RuleSet>(
        &self,
        rec: &mut Recorder<W>,
        road: &mut MultiLane<R>,
        stop: &AtomicBool,
        mut progress: impl FnMut(u64),
    ) -> Result<RoadOutcome> {
        let (warmup, steps) = (self.run.warmup, self.run.steps);
        let each = |road: &MultiLane<R>| progress(road.step_count());
        let recording = |e: RecordError| failed(format!("recording: {e}"));
        let Some(restart) = &self.restart else {
            return tca_record::record_road(rec, road, (warmup, steps), stop, each)
                .map_err(recording);
        };
        let unrestorable = |why: &dyn std::fmt::Display| self.unrestorable(restart, why);
        let road_restart = restart.road.as_ref().ok_or_else(|| {
            unrestorable(&"its checkpoint is not of a road of several road lanes")
        })?;
        let (saved, ids) = saved_lanes::<R>(restart, road_restart)
            .ok_or_else(|| unrestorable(&"its road lanes do not match its checkpoint"))?;
        let open = match &road_restart.open {
            Some(o) => Some(
                saved_open(o, &ids)
                    .ok_or_else(|| unrestorable(&"its identities do not match its road lanes"))?,
            ),
            None => None,
        };
        let acc = self.copy(rec, restart)?;
        match open {
            Some(open) => road.restore_open(restart.step, saved, open, road_restart.lane_change),
            None => road.restore(restart.step, saved, road_restart.lane_change),
        }
        .map_err(|e| unrestorable(&e))?;
        let ids = Identities::with_ids(road, ids)
            .ok_or_else(|| unrestorable(&"its vehicles are not numbered once each"))?;
        tca_record::continue_road(rec, road, ids, acc, (warmup, steps), stop, each)
            .map_err(recording)
    }

    /// The error of a checkpoint that does not restore, and why.
    fn unrestorable(&self, restart: &Restart, why: &dyn std::fmt::Display) -> StudyError {
        failed(format!(
            "--resume: step {} of {} does not restore: {why}",
            restart.step,
            self.file.display()
        ))
    }

    /// Copies every message up to the checkpoint of `restart` into `rec`
    /// and returns the measured steps so far, of the whole road and (on a
    /// ring of several road lanes) of each road lane.
    fn copy<W: Write + Seek + Send + 'static>(
        &self,
        rec: &mut Recorder<W>,
        restart: &Restart,
    ) -> Result<(Accumulator, LaneAccumulator)> {
        let (src, opts) = open(&self.file)?;
        let road_lanes = self.config.extra.road_lanes.max(1) as usize;
        // Density and flow are per road lane on average: the road has R K
        // cells.
        let cells = self.config.cells * road_lanes as u64;
        let mut lanes = LaneAccumulator::default();
        let mut per_lane = vec![Measurement::default(); road_lanes];
        let mut lane_before: Vec<u8> = Vec::new();
        // An open road: each vehicle's identity and road lane at the
        // step before, sorted by identity.
        let mut id_lanes: Vec<(u64, u8)> = Vec::new();
        let mut id_scratch: Vec<(u64, u8)> = Vec::new();
        let warmup = self.run.warmup;
        let mut topics: BTreeMap<u16, (String, Role)> = BTreeMap::new();
        let mut state = State::default();
        let mut metrics = Metrics::default();
        let mut positions = Vec::new();
        let mut acc = None;
        let mut error: Option<StudyError> = None;
        let mut reached = false;
        let bad = |what: &str, step: u64| {
            failed(format!(
                "--resume: {}: a {what} message before step {step} no longer decodes",
                self.file.display()
            ))
        };
        read_records(src, &opts, |r| {
            let (header, data) = match r {
                Record::Channel(c) => {
                    topics.insert(c.id, (c.topic.clone(), role_of(&c)));
                    return ControlFlow::Continue(());
                }
                Record::Message { header, data } => (header, data),
                _ => return ControlFlow::Continue(()),
            };
            let Some((topic, role)) = topics.get(&header.channel_id) else {
                return ControlFlow::Continue(());
            };
            match *role {
                Role::State(enc) => {
                    if tca_schema::decode_state(enc, &data, &mut state).is_err() {
                        error = Some(bad(topic::STATE, restart.step));
                        return ControlFlow::Break(());
                    }
                    positions_of(&state, &mut positions);
                    rec.copy_row(state.step, &positions);
                    if road_lanes > 1 {
                        if state.step > warmup {
                            for m in &mut per_lane {
                                *m = Measurement {
                                    step: state.step,
                                    cells: self.config.cells,
                                    ..Measurement::default()
                                };
                            }
                            for (&l, &v) in state.lane.iter().zip(&state.speed) {
                                if let Some(m) = per_lane.get_mut(usize::from(l)) {
                                    m.vehicles += 1;
                                    m.sum_speed += u64::from(v);
                                    m.stopped += u64::from(v == 0);
                                }
                            }
                            let changes = if state.open {
                                // Identities name the vehicles; a leaver
                                // may have changed before it left.
                                let moved = |(id, l): (&u64, &u8)| {
                                    id_lanes
                                        .binary_search_by_key(id, |&(i, _)| i)
                                        .is_ok_and(|j| id_lanes[j].1 != *l)
                                };
                                state
                                    .id
                                    .iter()
                                    .zip(&state.lane)
                                    .filter(|&p| moved(p))
                                    .count()
                                    + state
                                        .exit_id
                                        .iter()
                                        .zip(&state.exit_lane)
                                        .filter(|&p| moved(p))
                                        .count()
                            } else {
                                state
                                    .lane
                                    .iter()
                                    .zip(&lane_before)
                                    .filter(|(a, b)| a != b)
                                    .count()
                            };
                            lanes.push_measured(&per_lane, changes as u64);
                        }
                        lane_before.clone_from(&state.lane);
                        if state.open {
                            id_scratch.clear();
                            id_scratch
                                .extend(state.id.iter().copied().zip(state.lane.iter().copied()));
                            id_scratch.sort_unstable();
                            std::mem::swap(&mut id_lanes, &mut id_scratch);
                        }
                    }
                }
                Role::Metrics(enc) => {
                    if tca_schema::decode_metrics(enc, &data, &mut metrics).is_err() {
                        error = Some(bad(topic::METRICS, restart.step));
                        return ControlFlow::Break(());
                    }
                    let m = Measurement {
                        step: metrics.step,
                        vehicles: u64::from(metrics.vehicles),
                        cells,
                        // The flow is the exact quotient sum / K of integers
                        // far below 2^52, so this gives the sum back.
                        sum_speed: (metrics.flow * cells as f64).round() as u64,
                        stopped: u64::from(metrics.stopped),
                    };
                    let acc = acc.get_or_insert_with(|| Accumulator::starting_at(&m));
                    if m.step > warmup {
                        acc.push(&m);
                    }
                }
                Role::Checkpoint(_) | Role::Other => {}
            }
            if let Err(e) = rec.copy(topic, header.log_time, &data) {
                error = Some(failed(format!("recording: {e}")));
                return ControlFlow::Break(());
            }
            if let Role::Checkpoint(enc) = *role
                && tca_schema::decode_checkpoint(enc, &data).is_ok_and(|c| c.step == restart.step)
            {
                reached = true;
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        });
        if let Some(e) = error {
            return Err(e);
        }
        match (reached, acc) {
            (true, Some(acc)) => Ok((acc, lanes)),
            _ => Err(failed(format!(
                "--resume: {} changed while it was read (its checkpoint at step {} is gone)",
                self.file.display(),
                restart.step
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::partial_name;

    #[test]
    fn partial_names_give_the_output_and_the_process() {
        assert_eq!(partial_name(".a.mcap.partial-12"), Some(("a.mcap", 12)));
        assert_eq!(
            partial_name(".a.partial-x.partial-3"),
            Some(("a.partial-x", 3))
        );
        assert_eq!(partial_name("a.mcap.partial-12"), None);
        assert_eq!(partial_name(".a.mcap.partial-"), None);
        assert_eq!(partial_name("..partial-4"), None);
    }
}
