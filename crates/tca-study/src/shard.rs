//! Shards, partial results and merges, shared by sweeps (points) and batch
//! analyses (recordings).
//!
//! A job of P items splits into N shards: shard I takes items I, I + N,
//! I + 2N, ... (round robin, so every shard gets a similar mix of cheap and
//! expensive items) and writes their results, each tagged with its item's
//! index, to `OUT/partials/FINGERPRINT-shard-I-of-N.json`. The merge puts
//! them back in item order and hands them to the code a local run ends in,
//! so the merged outputs are byte-identical to a local run's. The
//! fingerprint names what decides the results (a study, a list of
//! recordings and a window), so partials of another job never mix in, and
//! a shard whose partial exists is complete and skipped.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{Result, failed, usage};

/// FNV-1a 64 of a text, as 16 hex digits: short, stable across builds and
/// platforms (unlike `std`'s hasher), enough to tell jobs apart.
pub fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    format!("{h:016x}")
}

/// One shard's results, as written to its partial file.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Partial<T> {
    format: String,
    fingerprint: String,
    shard: usize,
    shards: usize,
    /// Items in the whole job.
    items: usize,
    results: Vec<Indexed<T>>,
}

/// An item's result and its place in the job.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Indexed<T> {
    index: usize,
    result: T,
}

/// A sharded job: where its partials go and what they must say they are.
#[derive(Debug, Clone)]
pub struct Shards {
    /// Output folder; partials go to its `partials/`.
    pub out: PathBuf,
    /// What every partial file says it is, e.g. `tca sweep partial 2`.
    pub format: &'static str,
    /// The fingerprint of what decides the results.
    pub fingerprint: String,
    /// Items in the whole job.
    pub items: usize,
    /// What the job is and what its items are called in messages, e.g.
    /// (`study`, `points`).
    pub names: (&'static str, &'static str),
}

/// What running a shard did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardRun {
    /// Its partial file was there: nothing done.
    Skipped(PathBuf),
    /// It ran this many items into its partial file.
    Done(usize, PathBuf),
}

impl Shards {
    /// The partial file of shard `i` of `n`.
    pub fn path(&self, i: usize, n: usize) -> PathBuf {
        self.out
            .join("partials")
            .join(format!("{}-shard-{i}-of-{n}.json", self.fingerprint))
    }

    /// Runs shard `i` of `n`: `work` gets its items' indices and returns
    /// their results in that order. A shard whose partial file exists is
    /// complete and skipped unless `force`.
    pub fn run<T: Serialize>(
        &self,
        (i, n): (usize, usize),
        force: bool,
        work: impl FnOnce(&[usize]) -> Result<Vec<T>>,
    ) -> Result<ShardRun> {
        let path = self.path(i, n);
        if path.exists() && !force {
            return Ok(ShardRun::Skipped(path));
        }
        let partials = path.parent().expect("partials folder");
        std::fs::create_dir_all(partials)
            .map_err(|e| tca_output::io_error("cannot create folder", partials, &e))?;
        // Claimed before the work: a second run of this shard fails at once.
        let (target, file) = tca_output::Output::create(&path, true)?;
        remove_dead_partials(&path);
        let mine: Vec<usize> = (i..self.items).step_by(n).collect();
        let results = work(&mine)?;
        if results.len() != mine.len() {
            return Err(failed(format!(
                "shard {i}/{n}: {} results for {} {}",
                results.len(),
                mine.len(),
                self.names.1
            )));
        }
        let partial = Partial {
            format: self.format.into(),
            fingerprint: self.fingerprint.clone(),
            shard: i,
            shards: n,
            items: self.items,
            results: mine
                .into_iter()
                .zip(results)
                .map(|(index, result)| Indexed { index, result })
                .collect(),
        };
        let text = serde_json::to_vec(&partial).map_err(|e| failed(e.to_string()))?;
        target.write_and_commit(file, &text)?;
        Ok(ShardRun::Done(partial.results.len(), path))
    }

    /// The shards of `0..n` whose partial files are missing.
    pub fn missing(&self, n: usize) -> Vec<usize> {
        (0..n).filter(|&i| !self.path(i, n).exists()).collect()
    }

    /// Partial files in the folder that belong to another job: the likely
    /// reason the wanted ones are missing.
    pub fn others(&self) -> usize {
        let Ok(dir) = std::fs::read_dir(self.out.join("partials")) else {
            return 0;
        };
        dir.filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|name| {
                name.ends_with(".json")
                    && name.contains("-shard-")
                    && !name.starts_with(&self.fingerprint)
            })
            .count()
    }

    /// Checks that `n` shards can merge into this job.
    pub fn check_merge(&self, n: usize) -> Result {
        let (whole, noun) = self.names;
        if n == 0 {
            return Err(usage("--merge needs at least 1 shard"));
        }
        if n > self.items {
            return Err(usage(format!(
                "--merge {n}: more shards than the {whole}'s {} {noun}",
                self.items
            )));
        }
        Ok(())
    }

    /// Reads the partials of `n` shards and returns every item's result in
    /// item order; refuses, naming them, if shards are missing (`hint`
    /// follows the list) and names the first items without a result
    /// (`name` of an index) if any.
    pub fn merge<T: DeserializeOwned>(
        &self,
        n: usize,
        hint: &str,
        name: impl Fn(usize) -> String,
    ) -> Result<Vec<T>> {
        self.check_merge(n)?;
        let (whole, noun) = self.names;
        let missing = self.missing(n);
        if !missing.is_empty() {
            let list: Vec<String> = missing.iter().map(ToString::to_string).collect();
            return Err(failed(format!(
                "cannot merge: {} of {n} shards missing (shards {}); rerun them with --shard I/{n}{hint}",
                missing.len(),
                list.join(", ")
            )));
        }
        let mut slots: Vec<Option<T>> = (0..self.items).map(|_| None).collect();
        for i in 0..n {
            let path = self.path(i, n);
            let bad = |why: String| failed(format!("{}: {why}", path.display()));
            let text = std::fs::read(&path).map_err(|e| bad(format!("cannot read: {e}")))?;
            let p: Partial<T> = serde_json::from_slice(&text)
                .map_err(|e| bad(format!("not a partial result of {}: {e}", self.format)))?;
            if p.format != self.format
                || p.fingerprint != self.fingerprint
                || (p.shard, p.shards, p.items) != (i, n, self.items)
            {
                return Err(bad(format!(
                    "belongs to another {whole} (shard {}/{} of {} {noun}, fingerprint {})",
                    p.shard, p.shards, p.items, p.fingerprint
                )));
            }
            for r in p.results {
                if r.index >= self.items || r.index % n != i || slots[r.index].is_some() {
                    return Err(bad(format!("unexpected index {}", r.index)));
                }
                slots[r.index] = Some(r.result);
            }
        }
        let absent: Vec<String> = slots
            .iter()
            .enumerate()
            .filter(|(_, r)| r.is_none())
            .map(|(k, _)| name(k))
            .collect();
        if !absent.is_empty() {
            return Err(failed(format!(
                "cannot merge: {} {noun} have no result (first: {})",
                absent.len(),
                absent[..absent.len().min(5)].join(", ")
            )));
        }
        Ok(slots.into_iter().flatten().collect())
    }
}

/// Removes the unfinished `.NAME.partial-PID` files of a shard's file that
/// killed runs of it left: called with the name's lock held, so their
/// writers are gone (the process check guards a file system without
/// locks). An unfinished shard holds nothing to resume: it is run again.
fn remove_dead_partials(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    for (entry, pid) in tca_output::partials(dir, name) {
        if pid != std::process::id() && !tca_output::pid_alive(pid) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(dir: &std::path::Path, fingerprint: &str, items: usize) -> Shards {
        Shards {
            out: dir.to_path_buf(),
            format: "test partial 1",
            fingerprint: fingerprint.into(),
            items,
            names: ("study", "points"),
        }
    }

    #[test]
    fn shards_merge_back_in_item_order_and_skip_when_done() {
        let dir = tempfile::tempdir().unwrap();
        let s = job(dir.path(), "f00d", 7);
        let square = |idx: &[usize]| Ok(idx.iter().map(|&i| i * i).collect());
        assert_eq!(
            s.run((0, 3), false, square).unwrap(),
            ShardRun::Done(3, s.path(0, 3))
        );
        let err = s.merge::<usize>(3, "", |i| i.to_string()).unwrap_err();
        assert!(
            err.to_string()
                .contains("2 of 3 shards missing (shards 1, 2)"),
            "{err}"
        );
        s.run((2, 3), false, square).unwrap();
        s.run((1, 3), false, square).unwrap();
        assert_eq!(
            s.run((1, 3), false, |_| -> Result<Vec<usize>> {
                panic!("a complete shard is not run again")
            })
            .unwrap(),
            ShardRun::Skipped(s.path(1, 3))
        );
        let merged: Vec<usize> = s.merge(3, "", |i| i.to_string()).unwrap();
        assert_eq!(merged, vec![0, 1, 4, 9, 16, 25, 36]);
        // Another job's fingerprint sees none of these partials.
        let other = job(dir.path(), "beef", 7);
        assert_eq!(other.missing(3), vec![0, 1, 2]);
        assert_eq!(other.others(), 3);
    }

    #[test]
    fn a_partial_of_another_job_under_the_right_name_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let s = job(dir.path(), "f00d", 4);
        let ones = |idx: &[usize]| Ok(vec![1u8; idx.len()]);
        s.run((0, 2), false, ones).unwrap();
        s.run((1, 2), false, ones).unwrap();
        // A job of other size whose file names collide with this one's.
        let bigger = job(dir.path(), "f00d", 5);
        let err = bigger.merge::<u8>(2, "", |i| i.to_string()).unwrap_err();
        assert!(
            err.to_string().contains("belongs to another study"),
            "{err}"
        );
        assert!(matches!(
            s.check_merge(5),
            Err(crate::StudyError::Usage(m)) if m.contains("more shards than the study's 4 points")
        ));
    }
}
