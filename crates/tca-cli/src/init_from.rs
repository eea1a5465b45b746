//! `tca run --init-from FILE[@STEP]`: a run that starts from the
//! configuration recorded at a step of an earlier run, with vehicles added
//! or removed to reach the requested N, so a script can walk the density up
//! and down a hysteresis loop.

use std::path::{Path, PathBuf};

use serde::Serialize;
use tca_analyse::source::{self, Flow};
use tca_schema::metadata;
use tca_sim::{Config, MultiLane, Ring, RuleSet, init};

use crate::error::{CliError, CliResult, usage};

/// Where a run started, as named in its summary and recording.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Source {
    /// The recording.
    pub file: String,
    /// Its step whose configuration is the run's step 0.
    pub step: u64,
    /// Vehicles in that configuration (before adding or removing).
    pub vehicles: u64,
}

/// A recorded configuration: positions in ring order and speeds; on a
/// ring of several road lanes, positions, speeds and road lanes in
/// identity order (as `tca.State` lists them).
#[derive(Debug, Clone)]
pub struct Start {
    /// Where it came from.
    pub source: Source,
    /// Ring size K of the recording.
    pub cells: u32,
    /// Positions, ring order (at most one wrap); identity order on
    /// several road lanes.
    pub x: Vec<u32>,
    /// Speeds.
    pub v: Vec<u8>,
    /// Road lanes R of the recording (1: a single-lane ring).
    pub road_lanes: u32,
    /// Each vehicle's road lane, in identity order (empty on one road
    /// lane).
    pub lanes: Vec<u8>,
}

/// Step, K, open road, first position, gaps and speeds of a recorded state.
/// Splits `FILE[@STEP]`; an `@` followed by anything but a step number
/// belongs to the file name.
fn parse(text: &str) -> (PathBuf, Option<u64>) {
    match text.rsplit_once('@') {
        Some((file, step)) if !file.is_empty() => match step.parse() {
            Ok(s) => (PathBuf::from(file), Some(s)),
            Err(_) => (PathBuf::from(text), None),
        },
        _ => (PathBuf::from(text), None),
    }
}

/// The last step a finished recording's summary names, if any, and its
/// road lanes R, once its `tca.run` has been read as the schema's type: a
/// recording of a newer schema version, or with a malformed `tca.run`, is
/// refused.
fn last_step(path: &Path) -> CliResult<(Option<u64>, u32)> {
    let records = source::read_metadata(path).map_err(|e| anyhow::anyhow!("--init-from: {e}"))?;
    let info = source::RunInfo::from_metadata(&records, path)
        .map_err(|e| anyhow::anyhow!("--init-from: {e}"))?;
    let road_lanes = info.meta.as_ref().map_or(1, |m| m.config.road_lanes());
    let last = records
        .get(metadata::SUMMARY)
        .and_then(|s| s.get(metadata::key::LAST_STEP))
        .and_then(|s| s.parse().ok());
    Ok((last, road_lanes))
}

/// Reads the configuration at `STEP` of `FILE` (default: its last step).
pub fn load(text: &str) -> CliResult<Start> {
    let (path, step) = parse(text);
    // Missing or not a regular file: the same words and status as every
    // other input path.
    crate::error::input_path(&path, false).map_err(|e| usage(format!("--init-from: {e}")))?;
    // A finished recording names its last step; otherwise (cut short) every
    // step is read and the last one kept.
    let (last, road_lanes) = last_step(&path)?;
    let from = step.or(last).unwrap_or(0);
    let mut found: Option<tca_schema::State> = None;
    source::stream_states(&path, from, step, source::Decoding::Inline, |s| {
        if step.is_none_or(|t| t == s.step) {
            found.get_or_insert_default().clone_from(s);
        }
        Ok::<_, std::convert::Infallible>(Flow::Continue)
    })
    .map_err(|e| anyhow::anyhow!("--init-from: {e}"))?
    .map_err(|e| -> CliError { match e {} })?;
    let Some(state) = found else {
        return Err(usage(match step {
            Some(t) => format!("--init-from: {} has no step {t}", path.display()),
            None => format!("--init-from: {} holds no configuration", path.display()),
        }));
    };
    let step = state.step;
    if state.open {
        return Err(usage(format!(
            "--init-from: step {step} of {} is an open road; only ring configurations can start a run",
            path.display()
        )));
    }
    if state.lane.is_empty() != (road_lanes == 1)
        || state.lane.iter().any(|&l| u32::from(l) >= road_lanes)
    {
        return Err(usage(format!(
            "--init-from: step {step} of {} does not give each vehicle one of its {road_lanes} road lanes",
            path.display()
        )));
    }
    // The cells, by the schema's rules of a valid ring (StateView).
    let invalid = |e: tca_schema::StateError| {
        usage(format!(
            "--init-from: step {step} of {} is not a valid ring configuration ({e})",
            path.display()
        ))
    };
    let x = if state.lane.is_empty() {
        state.positions().map_err(invalid)?
    } else {
        let mut x = Vec::new();
        state.view().lane_positions_into(&mut x).map_err(invalid)?;
        x
    };
    let (cells, v, lanes) = (state.cells, state.speed, state.lane);
    Ok(Start {
        source: Source {
            file: path.display().to_string(),
            step,
            vehicles: v.len() as u64,
        },
        cells,
        x,
        v,
        road_lanes,
        lanes,
    })
}

impl Start {
    /// Checks the start against the run's K, vmax, vehicle length and road
    /// lanes and brings it to `n` vehicles (one-cell vehicles on one road
    /// lane only: the placement of added ones knows nothing of lengths or
    /// road lanes).
    pub fn fit(
        mut self,
        (cells, vmax, n, length): (u64, u32, u64, u32),
        road_lanes: u32,
    ) -> CliResult<Self> {
        if self.road_lanes != road_lanes {
            let what = |r: u32| match r {
                1 => "a single-lane ring".to_string(),
                r => format!("a ring of {r} road lanes"),
            };
            return Err(usage(format!(
                "--init-from: the recording is {}, the run {} (pass --lanes {})",
                what(self.road_lanes),
                what(road_lanes),
                self.road_lanes
            )));
        }
        if u64::from(self.cells) != cells {
            return Err(usage(format!(
                "--init-from: the recording's ring has K = {} cells, the run {cells} (pass --cells {})",
                self.cells, self.cells
            )));
        }
        if let Some(v) = self.v.iter().find(|&&v| u32::from(v) > vmax) {
            return Err(usage(format!(
                "--init-from: a recorded speed {v} exceeds --vmax {vmax}"
            )));
        }
        if road_lanes > 1 {
            if n != self.x.len() as u64 {
                return Err(usage(format!(
                    "--init-from: adding or removing vehicles on several road lanes is not supported; pass --vehicles {}",
                    self.x.len()
                )));
            }
            for (l, lane) in self.lane_order().iter().enumerate() {
                let x: Vec<u32> = lane.iter().map(|&i| self.x[i as usize]).collect();
                close_pair(&x, self.cells, length)
                    .map_or(Ok(()), |(a, b)| Err(too_close(a, b, length, Some(l))))?;
            }
            return Ok(self);
        }
        if length > 1 {
            if n != self.x.len() as u64 {
                return Err(usage(format!(
                    "--init-from: adding or removing vehicles of --length {length} is not supported; pass --vehicles {}",
                    self.x.len()
                )));
            }
            if let Some((a, b)) = close_pair(&self.x, self.cells, length) {
                return Err(too_close(a, b, length, None));
            }
        }
        if n != self.x.len() as u64 {
            (self.x, self.v) = init::resize(&self.x, &self.v, self.cells, n as usize);
        }
        Ok(self)
    }

    /// `ring` (fresh from its configuration) moved to this configuration,
    /// with the same rule, seed and traffic light.
    pub fn apply<R: RuleSet>(
        &self,
        ring: Ring<R>,
        seed: u64,
        light: Option<tca_sim::TrafficLight>,
    ) -> Ring<R> {
        let mut out = Ring::new(
            u64::from(self.cells),
            self.x.clone(),
            self.v.clone(),
            ring.rule().clone(),
            seed,
        )
        .expect("a checked recorded configuration is a valid state");
        out.set_length(ring.length())
            .expect("fit checked the recorded vehicles against the length");
        if let Some(l) = light {
            out.set_light(l);
        }
        out
    }
    /// Per road lane, the identities of its vehicles from cell 0 up.
    pub fn lane_order(&self) -> Vec<Vec<u32>> {
        let mut ids = vec![Vec::new(); self.road_lanes.max(1) as usize];
        for (i, &l) in self.lanes.iter().enumerate() {
            if let Some(lane) = ids.get_mut(usize::from(l)) {
                lane.push(i as u32);
            }
        }
        for lane in &mut ids {
            lane.sort_by_key(|&i| self.x[i as usize]);
        }
        ids
    }

    /// `road` (fresh from the run's multi-lane `config`) moved to this
    /// configuration of as many road lanes, with the same rule, seeds, vehicle
    /// length and traffic light, and each road lane's identities in its
    /// ring order (cell 0 up), the recorded ones: vehicle i of the
    /// recording is vehicle i of the run.
    pub fn apply_road<R: RuleSet>(
        &self,
        road: MultiLane<R>,
        config: &Config,
    ) -> (MultiLane<R>, Vec<Vec<u32>>) {
        let order = self.lane_order();
        let rings = road
            .lanes()
            .iter()
            .zip(&order)
            .enumerate()
            .map(|(l, (ring, ids))| {
                let c = tca_sim::multilane::road_lane_config(config, l as u32);
                let x = ids.iter().map(|&i| self.x[i as usize]).collect();
                let v = ids.iter().map(|&i| self.v[i as usize]).collect();
                let mut out = Ring::new(u64::from(self.cells), x, v, ring.rule().clone(), c.seed)
                    .expect("a checked recorded configuration is a valid state");
                out.set_length(ring.length())
                    .expect("fit checked the recorded vehicles against the length");
                if let Some(light) = config.extra.light {
                    out.set_light(light);
                }
                out
            })
            .collect();
        (
            MultiLane::new(rings, &config.extra.lane_change, config.seed),
            order,
        )
    }
}

/// The first two neighbours of a ring of `cells` cells whose fronts `x`
/// (ring order) are fewer than `length` cells apart, if any.
fn close_pair(x: &[u32], cells: u32, length: u32) -> Option<(u32, u32)> {
    let (k, m) = (u64::from(cells), x.len());
    if m < 2 {
        return None;
    }
    (0..m).find_map(|i| {
        let (a, b) = (x[i], x[(i + 1) % m]);
        let d = (u64::from(b) + k - u64::from(a)) % k;
        (d < u64::from(length)).then_some((a, b))
    })
}

/// The usage error of recorded vehicles closer than their length.
fn too_close(a: u32, b: u32, length: u32, lane: Option<usize>) -> CliError {
    let lane = lane.map_or(String::new(), |l| format!(" of road lane {l}"));
    usage(format!(
        "--init-from: recorded vehicles at cells {a} and {b}{lane} are closer than --length {length}"
    ))
}

#[cfg(test)]
mod tests {
    use super::parse;
    use std::path::PathBuf;

    #[test]
    fn file_and_step() {
        assert_eq!(parse("a.mcap@12"), (PathBuf::from("a.mcap"), Some(12)));
        assert_eq!(parse("a.mcap"), (PathBuf::from("a.mcap"), None));
        assert_eq!(parse("me@host.mcap"), (PathBuf::from("me@host.mcap"), None));
        assert_eq!(parse("@5"), (PathBuf::from("@5"), None));
    }
}
