//! `tca bench`: vehicle updates per second of the simulation core.
//!
//! Timing lives here, in a command, rather than in tests: the machines that
//! run tests are noisy, so figures are medians of repeated runs taken side by
//! side in one process.

use std::time::Instant;

use clap::Args;
use serde::Serialize;
use tca_sim::{Config, Init, InitSpeed, Isa, Model, Schedule};

use crate::error::{CliResult, usage};

/// `tca bench` arguments.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Ring size K.
    #[arg(long, default_value_t = 1_000_000)]
    pub cells: u64,
    /// Global density k.
    #[arg(long, default_value_t = 0.2)]
    pub density: f64,
    /// Steps per timed run.
    #[arg(long, default_value_t = 200)]
    pub steps: u64,
    /// Timed runs per case; the median is reported.
    #[arg(long, default_value_t = 7)]
    pub runs: usize,
    /// Thread counts to measure (comma separated; 0 = all cores). Default: 1 and all cores.
    #[arg(long, value_delimiter = ',')]
    pub threads: Vec<usize>,
    /// Also measure every instruction set this CPU offers (portable, avx2, avx512).
    #[arg(long)]
    pub all_isas: bool,
    /// Print one JSON object per case instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One measured case.
#[derive(Debug, Serialize)]
struct Case {
    model: &'static str,
    p0: f64,
    p: f64,
    threads: usize,
    isa: &'static str,
    cells: u64,
    vehicles: u64,
    steps: u64,
    runs: usize,
    median_s: f64,
    min_s: f64,
    vehicle_updates_per_s: f64,
}

/// Runs `tca bench`.
pub fn run(args: &BenchArgs) -> CliResult {
    if args.runs == 0 || args.steps == 0 {
        return Err(usage("--runs and --steps must be at least 1"));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut threads: Vec<usize> = if args.threads.is_empty() {
        vec![1, cores]
    } else {
        args.threads.clone()
    };
    for t in &mut threads {
        if *t == 0 {
            *t = cores;
        }
    }
    threads.dedup();
    let vehicles = tca_sim::vehicles_for_density(args.density, args.cells)
        .map_err(|e| usage(e.to_string()))?;
    let cases = [(Model::Vdr, 0.5, 0.01), (Model::Stca, 0.25, 0.25)];
    let isas = if args.all_isas {
        Isa::available()
    } else {
        vec![Isa::detect()]
    };
    if !args.json {
        println!(
            "{:<6} {:>7} {:>9} {:>10} {:>12} {:>14}",
            "model", "threads", "isa", "vehicles", "median [ms]", "updates/s"
        );
    }
    for &(model, p0, p) in &cases {
        let config = Config {
            model,
            cells: args.cells,
            vehicles,
            vmax: 5,
            p0: Schedule::constant(p0),
            p: Schedule::constant(p),
            init: Init::Random,
            init_speed: InitSpeed::Zero,
            seed: 1,
            extra: tca_sim::ExtraParams::default(),
        };
        config.validate().map_err(|e| usage(e.to_string()))?;
        for &isa in &isas {
            for &t in &threads {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .map_err(|e| anyhow::anyhow!("cannot start {t} threads: {e}"))?;
                let mut ring = config.build().map_err(|e| usage(e.to_string()))?;
                ring.set_isa(isa);
                ring.set_parallel(t > 1);
                let mut times = pool.install(|| {
                    // Settle into the steady state first: the loop has no
                    // data-dependent branches, but memory traffic does vary.
                    for _ in 0..50 {
                        ring.step();
                    }
                    (0..args.runs)
                        .map(|_| {
                            let start = Instant::now();
                            let mut sum = 0u64;
                            for _ in 0..args.steps {
                                sum = sum.wrapping_add(ring.step().sum_speed);
                            }
                            std::hint::black_box(sum);
                            start.elapsed().as_secs_f64()
                        })
                        .collect::<Vec<f64>>()
                });
                times.sort_by(f64::total_cmp);
                let median = times[times.len() / 2];
                let case = Case {
                    model: model.name(),
                    p0,
                    p,
                    threads: t,
                    isa: isa.name(),
                    cells: args.cells,
                    vehicles,
                    steps: args.steps,
                    runs: args.runs,
                    median_s: median,
                    min_s: times[0],
                    vehicle_updates_per_s: (vehicles * args.steps) as f64 / median,
                };
                if args.json {
                    println!(
                        "{}",
                        serde_json::to_string(&case).map_err(anyhow::Error::from)?
                    );
                } else {
                    println!(
                        "{:<6} {:>7} {:>9} {:>10} {:>12.3} {:>14.3e}",
                        case.model,
                        t,
                        case.isa,
                        vehicles,
                        median * 1e3,
                        case.vehicle_updates_per_s
                    );
                }
            }
        }
    }
    Ok(())
}
