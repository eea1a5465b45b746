//! Flags typed in a mode where they do nothing are refused (status 2), not
//! silently ignored: `tca analyse --gap-rows` without `--batch`, `--colour`
//! with it, `--partition` without `--engine slurm`. Many of them have
//! defaults, which clap's `requires` and `conflicts_with` cannot tell from
//! a typed value; a flag counts here only when its value came from the
//! command line. A flag that only skips something the mode does not do
//! anyway (`--no-order` or `--no-spacetime` with `--batch`, `--quiet` with
//! `--engine slurm`) is taken: the outcome is what it asks for.

use clap::ArgMatches;
use clap::parser::ValueSource;

use crate::error::{CliResult, usage};
use crate::slurm::Engine;

/// Flags of one command that do nothing while `idle` holds, and why.
struct Rule {
    /// The subcommand (`analyse`, `sweep`).
    command: &'static str,
    /// Whether the command line puts the command in the mode where the
    /// flags do nothing.
    idle: fn(&ArgMatches) -> bool,
    /// The flags' ids (clap's, the field names).
    ids: &'static [&'static str],
    /// The rest of the message after the flag, e.g. `is for --batch only`.
    why: &'static str,
}

/// Whether the user typed the flag `id` (a default does not count).
fn typed(m: &ArgMatches, id: &str) -> bool {
    m.value_source(id) == Some(ValueSource::CommandLine)
}

fn engine(m: &ArgMatches) -> Engine {
    m.get_one::<Engine>("engine")
        .copied()
        .unwrap_or(Engine::Local)
}

/// The options of `--engine slurm` (`slurm::SlurmArgs`).
const SLURM: &[&str] = &[
    "shards",
    "array_limit",
    "partition",
    "time",
    "mem",
    "account",
    "sbatch_args",
    "dry_run",
    "tca_bin",
];

/// The analysis options of one recording that a batch does not use: how
/// the space-time diagram, the order parameters, the detectors and the
/// jams of each recording are made, and `--no-plots` (a batch draws its
/// diagrams and heat maps whatever it says). `--no-spacetime`,
/// `--no-order` and `--no-jams` are not here: a batch skips those parts
/// anyway, as they ask.
const ONE_RECORDING: &[&str] = &[
    "colour",
    "st_max_width",
    "st_max_height",
    "order_every",
    "segment",
    "max_offset",
    "period",
    "jam_min",
    "jam_min_lifetime",
    "no_plots",
];

/// Every rule, in the order they are tried: the first that refuses a
/// typed flag names it.
const RULES: &[Rule] = &[
    Rule {
        command: "run",
        idle: |m| typed(m, "init_from"),
        ids: &["init", "init_speed"],
        why: "is refused with --init-from, which starts from the recorded configuration (added vehicles at rest)",
    },
    Rule {
        command: "analyse",
        idle: |m| typed(m, "batch"),
        ids: ONE_RECORDING,
        why: "is for one recording; a --batch analysis does not use it",
    },
    Rule {
        command: "analyse",
        idle: |m| !typed(m, "batch"),
        ids: &["gap_rows", "time_max"],
        why: "is for --batch only (the heat maps of a batch)",
    },
    Rule {
        command: "analyse",
        idle: |m| engine(m) != Engine::Slurm,
        ids: SLURM,
        why: "is for --engine slurm only",
    },
    Rule {
        command: "analyse",
        idle: |m| engine(m) == Engine::Slurm,
        ids: &["shard", "merge"],
        why: "is refused with --engine slurm, which submits every shard and the merge",
    },
    Rule {
        command: "analyse",
        idle: |m| !m.get_flag("bench"),
        ids: &["repeat"],
        why: "is for --bench only",
    },
    Rule {
        command: "analyse",
        idle: |m| m.get_flag("bench"),
        ids: &["out", "force"],
        why: "is refused with --bench, which writes no files",
    },
    Rule {
        command: "analyse",
        idle: |m| m.get_flag("no_spacetime"),
        ids: &["colour", "st_max_width", "st_max_height"],
        why: "is refused with --no-spacetime, which skips the space-time diagram",
    },
    Rule {
        command: "analyse",
        idle: |m| m.get_flag("no_order"),
        ids: &["order_every", "segment", "max_offset"],
        why: "is refused with --no-order, which skips the order parameters",
    },
    Rule {
        command: "analyse",
        idle: |m| m.get_flag("no_jams"),
        ids: &["jam_min", "jam_min_lifetime"],
        why: "is refused with --no-jams, which skips jam detection",
    },
    Rule {
        command: "analyse",
        idle: |m| !typed(m, "detectors"),
        ids: &["period"],
        why: "is for --detector only",
    },
    Rule {
        command: "sweep",
        idle: |m| engine(m) != Engine::Slurm,
        ids: SLURM,
        why: "is for --engine slurm only",
    },
    Rule {
        command: "sweep",
        idle: |m| engine(m) == Engine::Slurm,
        ids: &[
            "shard",
            "merge",
            "record",
            "ring_every",
            "spacetime_every",
            "threads",
        ],
        why: "is for --engine local only; the Slurm jobs run without it",
    },
    Rule {
        command: "sweep",
        idle: |m| typed(m, "merge"),
        // Not --threads or --quiet: the Slurm merge job is given the
        // shards' command line, and they are harmless there.
        ids: &["record", "ring_every", "spacetime_every"],
        why: "is refused with --merge, which runs no points",
    },
];

/// The flag as the user types it: `--gap-rows` for the id `gap_rows`.
fn flag(command: &clap::Command, id: &str) -> String {
    let long = command
        .get_arguments()
        .find(|a| a.get_id() == id)
        .and_then(|a| a.get_long());
    match long {
        Some(l) => format!("--{l}"),
        None => id.to_string(),
    }
}

/// Refuses the first flag typed where it does nothing (see [`RULES`]);
/// `matches` are the whole command line's.
pub fn refuse(root: &clap::Command, matches: &ArgMatches) -> CliResult {
    let Some((name, m)) = matches.subcommand() else {
        return Ok(());
    };
    let Some(command) = root.find_subcommand(name) else {
        return Ok(());
    };
    for rule in RULES.iter().filter(|r| r.command == name) {
        if !(rule.idle)(m) {
            continue;
        }
        if let Some(id) = rule.ids.iter().find(|id| typed(m, id)) {
            return Err(usage(format!("{} {}", flag(command, id), rule.why)));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every id a rule names is a flag of its command, so a renamed field
    /// cannot turn a rule off unnoticed.
    #[test]
    fn every_rule_names_flags_of_its_command() {
        let root = crate::command();
        for rule in RULES {
            let command = root.find_subcommand(rule.command).unwrap();
            for id in rule.ids {
                assert!(
                    command.get_arguments().any(|a| a.get_id() == *id),
                    "tca {} has no flag {id}",
                    rule.command
                );
            }
        }
    }

    fn refused(line: &str) -> Option<String> {
        let argv = std::iter::once("tca").chain(line.split_whitespace());
        let root = crate::command();
        let m = root.clone().try_get_matches_from(argv).unwrap();
        refuse(&root, &m).err().map(|e| e.to_string())
    }

    /// A flag left at its default is never refused, even where a typed
    /// one would be: the same value given by hand is.
    #[test]
    fn defaults_do_not_count_as_typed() {
        assert_eq!(refused("analyse r.mcap --out o"), None);
        assert_eq!(refused("analyse --batch d --out o"), None);
        assert_eq!(refused("sweep --engine slurm"), None);
        assert_eq!(
            refused("analyse r.mcap --out o --gap-rows 11").as_deref(),
            Some("--gap-rows is for --batch only (the heat maps of a batch)")
        );
        assert_eq!(
            refused("analyse --batch d --out o --colour stopped").as_deref(),
            Some("--colour is for one recording; a --batch analysis does not use it")
        );
    }
}
