//! `tca`: the command line of the tca toolkit, a thin layer over its
//! libraries (simulation in `tca-sim`).

// Every `unsafe` block says why it is sound (ARCHITECTURE.md, tested by
// tca-cli's tests/architecture.rs).
#![deny(clippy::undocumented_unsafe_blocks)]

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

mod analyse;
mod analyse_batch;
mod bench;
mod check;
mod error;
mod idle;
mod init_from;
mod limits;
mod live;
mod record;
mod recover;
mod run;
mod slurm;
mod stdout;
mod stop;
mod summary;
mod sweep;
mod words;

/// The one writer of output files, a library shared with the analyser.
use tca_output as output;

/// Traffic cellular automata: simulate the VDR-TCA family exactly, record runs
/// to MCAP, and rebuild the science from recordings.
#[derive(Debug, Parser)]
#[command(name = "tca", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate one run and print (or write) its averages as JSON.
    Run(Box<run::RunArgs>),
    /// Analyse recordings: space-time diagram, histograms, detectors, fundamental diagrams
    /// (roads of several road lanes: the whole road, each road lane in OUT/lane-L/, and the lane changes).
    Analyse(Box<analyse::AnalyseArgs>),
    /// Measure the simulation core's vehicle updates per second.
    Bench(bench::BenchArgs),
    /// Run a grid of simulations over densities and parameters into fundamental.csv.
    Sweep(Box<sweep::SweepArgs>),
    /// Verify a recording: format, metadata, step continuity and the rules' invariants.
    Check(Box<check::CheckArgs>),
    /// Write a finished, indexed copy of what survived of a killed or damaged recording.
    Recover(Box<recover::RecoverArgs>),
}

/// The command tree as parsed and as `--help` shows it: clap's derived
/// tree with the defaults of the flags that a spec file may also set.
fn command() -> clap::Command {
    Cli::command().mut_subcommand("sweep", sweep::show_defaults)
}

fn main() -> ExitCode {
    let root = command();
    let (cli, matches) = match root
        .clone()
        .try_get_matches()
        .and_then(|m| Ok((Cli::from_arg_matches(&m)?, m)))
    {
        Ok(parsed) => parsed,
        Err(e) => return clap_exit(&e),
    };
    let result = idle::refuse(&root, &matches).and_then(|()| match &cli.command {
        Command::Run(args) => run::run(args),
        Command::Analyse(args) => analyse::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Check(args) => check::run(args),
        Command::Recover(args) => recover::run(args),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error::CliError::ClosedPipe) => ExitCode::from(141),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Ends the process for a clap outcome: help and version print as clap
/// formats them (status 0); every parse error becomes one line on stderr
/// with status 2, like the other usage errors.
fn clap_exit(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            // A closed stdout is no reason to fail `--help | head`.
            let _ = e.print();
            ExitCode::SUCCESS
        }
        _ => {
            let argv: Vec<String> = std::env::args().collect();
            eprintln!("error: {}", one_line(e, &argv));
            ExitCode::from(2)
        }
    }
}

/// A clap error as one line: its message, then its tips and lists of
/// possible values, then which `--help` to read. clap renders several
/// lines (a blank line, tips, the usage); every part but the usage is kept.
fn one_line(e: &clap::Error, argv: &[String]) -> String {
    use clap::error::ErrorKind;
    let mut text = if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
        // clap's "error" is the whole help text here.
        let names: Vec<_> = Cli::command()
            .get_subcommands()
            .map(|c| c.get_name().to_string())
            .collect();
        format!("a command is required: {}", names.join(", "))
    } else {
        let rendered = e.render().to_string();
        let mut text = String::new();
        for line in rendered.lines().map(str::trim).filter(|l| !l.is_empty()) {
            if line.starts_with("Usage:") || line.starts_with("For more information") {
                break;
            }
            let line = line.strip_prefix("error: ").unwrap_or(line);
            let line = line.trim_start_matches('[').trim_end_matches(']');
            if !text.is_empty() {
                // "...not provided:" runs on into its list.
                text.push_str(if text.ends_with(':') { " " } else { "; " });
            }
            text.push_str(line);
        }
        text
    };
    let sub = argv
        .get(1)
        .filter(|a| Cli::command().find_subcommand(a.as_str()).is_some())
        .map(|a| format!(" {a}"))
        .unwrap_or_default();
    text.push_str(&format!("; see 'tca{sub} --help'"));
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::error::ErrorKind;

    /// Every command of the tree (clap's own `help` aside) with its path
    /// from the root, so a new subcommand is covered as soon as it exists.
    fn commands() -> Vec<(Vec<String>, clap::Command)> {
        fn walk(
            path: Vec<String>,
            cmd: &clap::Command,
            out: &mut Vec<(Vec<String>, clap::Command)>,
        ) {
            out.push((path.clone(), cmd.clone()));
            for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
                let mut p = path.clone();
                p.push(sub.get_name().to_string());
                walk(p, sub, out);
            }
        }
        let mut out = Vec::new();
        let mut root = command();
        root.build();
        walk(Vec::new(), &root, &mut out);
        out
    }

    /// `tca PATH... FLAG` as clap answers it: the rendered text, or the
    /// error if it is not help.
    fn help(path: &[String], flag: &str) -> String {
        let argv = std::iter::once("tca".to_string())
            .chain(path.iter().cloned())
            .chain(std::iter::once(flag.to_string()));
        let e = command().try_get_matches_from(argv).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::DisplayHelp, "{path:?} {flag}: {e}");
        assert_eq!(e.exit_code(), 0, "{path:?} {flag}");
        e.render().to_string()
    }

    #[test]
    fn every_help_prints_every_flag_with_its_default() {
        let all = commands();
        assert!(all.len() >= 7, "tca and its six commands: {}", all.len());
        for (path, cmd) in &all {
            for flag in ["--help", "-h"] {
                let text = help(path, flag);
                for arg in cmd.get_arguments().filter(|a| !a.is_hide_set()) {
                    let id = arg.get_id().as_str();
                    if id == "help" || id == "version" {
                        continue;
                    }
                    assert!(
                        arg.get_help().is_some(),
                        "tca {} --{id} has no help text",
                        path.join(" ")
                    );
                    if let Some(long) = arg.get_long() {
                        assert!(
                            text.contains(&format!("--{long}")),
                            "{path:?} {flag}: --{long}"
                        );
                    }
                    let defaults = arg.get_default_values();
                    if !arg.get_action().takes_values() || defaults.is_empty() {
                        continue;
                    }
                    let shown: Vec<_> = defaults.iter().map(|d| d.to_string_lossy()).collect();
                    let want = format!("[default: {}]", shown.join(","));
                    assert!(
                        text.contains(&want) && !arg.is_hide_default_value_set(),
                        "tca {} {flag}: --{id} should show {want}",
                        path.join(" ")
                    );
                }
            }
        }
    }

    /// The sweep's grid flags default to the spec file's values, which
    /// clap does not know: the help shows `Study::default()`'s.
    #[test]
    fn sweep_help_shows_the_defaults_of_the_study() {
        let text = help(&["sweep".to_string()], "--help");
        let d = tca_study::Study::default();
        for want in [
            format!("[default: {}]", d.cells),
            format!("[default: {}", tca_study::default_densities(1, d.cells)),
            format!("[default: {}]", d.warmup),
            format!("[default: {}]", d.steps),
            "[default: vdr]".to_string(),
            "[default: random]".to_string(),
            "[default: zero]".to_string(),
        ] {
            assert!(
                text.contains(&want),
                "tca sweep --help lacks {want}:\n{text}"
            );
        }
        let grid_flags = "models cells densities vmax p init init_speed ps pac pdc h pb horizon security_gap length seeds warmup steps";
        let cmd = command();
        let sweep = cmd.find_subcommand("sweep").unwrap();
        for id in grid_flags.split(' ') {
            let arg = sweep.get_arguments().find(|a| a.get_id() == id).unwrap();
            let h = arg.get_help().unwrap().to_string();
            assert!(h.contains("[default: "), "--{id}: {h}");
        }
    }

    #[test]
    fn clap_errors_are_one_line_with_a_pointer_to_the_help() {
        let cases: [&[&str]; 6] = [
            &["tca", "run", "--cels", "3"],
            &["tca", "run", "--cells", "x"],
            &["tca", "run", "--model", "nope"],
            &["tca", "nope"],
            &["tca"],
            &["tca", "recover", "x.mcap"],
        ];
        for argv in cases {
            let e = command().try_get_matches_from(argv).unwrap_err();
            let owned: Vec<String> = argv.iter().map(|s| s.to_string()).collect();
            let line = one_line(&e, &owned);
            assert!(!line.contains('\n'), "{argv:?}: {line}");
            assert!(!line.starts_with("error"), "{argv:?}: {line}");
            assert!(!line.contains("Usage"), "{argv:?}: {line}");
            let sub = argv.get(1).filter(|s| ["run", "recover"].contains(s));
            let pointer = match sub {
                Some(s) => format!("; see 'tca {s} --help'"),
                None => "; see 'tca --help'".to_string(),
            };
            assert!(line.ends_with(&pointer), "{argv:?}: {line}");
        }
        // What the line must name: the unknown flag and the one meant; the
        // catalogue's parser names the value and lists every model.
        let named: [(&[&str], &[&str]); 2] = [
            (&["tca", "run", "--cels", "3"], &["'--cels'", "'--cells'"]),
            (
                &["tca", "run", "--model", "nope"],
                &["unknown model 'nope'", "expected one of vdr, stca"],
            ),
        ];
        for (argv, words) in named {
            let line = one_line(&command().try_get_matches_from(argv).unwrap_err(), &[]);
            for w in words {
                assert!(line.contains(w), "{argv:?}: {w} not in {line}");
            }
        }
    }
}
