//! Wording shared by messages: counts ("1 point", "2 points") and what a
//! shard run did.

use tca_study::shard::ShardRun;

/// `n` and `word`, plural (with an `s`) unless `n` is 1.
pub fn count(n: u64, word: &str) -> String {
    if n == 1 {
        format!("1 {word}")
    } else {
        format!("{n} {word}s")
    }
}

/// What shard `i` of `n` did, counting its items as `noun`s: the line
/// sweeps and batch analyses print alike.
pub fn shard_outcome(outcome: &ShardRun, (i, n): (usize, usize), noun: &str) -> String {
    match outcome {
        ShardRun::Skipped(path) => {
            format!(
                "shard {i}/{n} already complete ({}); skipping",
                path.display()
            )
        }
        ShardRun::Done(done, path) => format!(
            "shard {i}/{n}: {} into {}",
            count(*done as u64, noun),
            path.display()
        ),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn one_is_singular_every_other_count_plural() {
        assert_eq!(super::count(1, "point"), "1 point");
        assert_eq!(super::count(0, "point"), "0 points");
        assert_eq!(super::count(2, "parameter set"), "2 parameter sets");
    }
}
