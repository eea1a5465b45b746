//! TASEP (vmax = 1) on an open road against what is exact in its phase
//! diagram for the update and boundary this engine uses.
//!
//! The convention: a step is random-sequential in the bulk (N picks with
//! replacement among the N vehicles present at its start; a picked vehicle
//! hops if the next cell is free), so every vehicle attempts one hop per
//! step on average, as in continuous-time TASEP with hopping rate 1. The
//! boundaries act once per step: the exit is open with probability beta for
//! the whole step (the front vehicle in cell K - 1 leaves when picked while
//! it is open), and after the picks a vehicle enters cell 0 with
//! probability alpha if it is free. The exact phase diagram of Derrida,
//! Domany and Mukamel (1992) and Schütz and Domany (1993) assumes
//! continuous-time boundaries (entry at rate alpha, exit at rate beta), so
//! its currents alpha (1 - alpha) and beta (1 - beta) and its transition
//! lines at alpha, beta = 1/2 and alpha = beta do not carry over to these
//! per-step boundaries (measured here: J = 0.17 at alpha = 0.2, beta = 1,
//! where alpha (1 - alpha) = 0.16, and 0.13 at alpha = 1, beta = 0.2).
//! What does carry over is what the bulk dynamics alone decide, whatever
//! the boundaries (the extremal-current principle of Krug 1991 and Popkov
//! and Schütz 1999):
//!
//! - maximal current: for large enough alpha and beta, J = max rho (1 -
//!   rho) = 1/4 at bulk density 1/2;
//! - low density: the bulk density rho < 1/2 is set by the entry alone,
//!   J = rho (1 - rho), and J does not change with beta;
//! - high density: rho > 1/2 is set by the exit alone, J = rho (1 - rho),
//!   and J does not change with alpha.
//!
//! The exact currents of this boundary on one and two cells are tested in
//! `road.rs`, and on three and four cells against the enumerated chain
//! below. Here the road is K = 100 cells, 2000 warm-up and 20 000
//! measured steps (under 0.1 s each in the test build). The current is
//! measured in the bulk: the cells moved per step over K cells, times
//! K / (K - 1) (a hop off the end or into cell 0 is no cell moved on the
//! road, so the sum counts the K - 1 inner bonds), which is J exactly in
//! the stationary state. Its standard error by batch means is 0.6e-3 to
//! 3e-3 over 20 000 steps (every bound below held for each of seeds 1 to
//! 14); the finite-size shift of J in the maximal-current phase is O(1/K) (Derrida et al.'s (L + 2) / (4 L + 2) for alpha = beta
//! = 1 is 0.2537 at L = 100), and the bulk density over cells 30..70
//! differs from the infinite road's by O(1/sqrt(distance to the ends))
//! there. The bounds below add these to four standard errors.

use tca_sim::{OpenRoad, Ring, Tasep};

const CELLS: u32 = 100;
const WARMUP: u64 = 2000;
const STEPS: u64 = 20_000;

/// What one run measures.
struct Run {
    /// The current J: inner hops per step and bond.
    j: f64,
    /// Its standard error (batch means).
    j_se: f64,
    /// Vehicles entering and leaving per step.
    inflow: f64,
    outflow: f64,
    /// Mean density over cells 30..70.
    bulk: f64,
}

fn run(alpha: f64, beta: f64, seed: u64) -> Run {
    let mut ring = Ring::new(u64::from(CELLS), vec![], vec![], Tasep::new(1), seed).unwrap();
    ring.set_open(OpenRoad { alpha, beta }).unwrap();
    let (mut left, mut bulk_fronts, mut first_id) = (0u64, 0u64, 0u64);
    let averages = tca_sim::run(&mut ring, WARMUP, STEPS, |ring, _| {
        let t = ring.step_count();
        if t == WARMUP {
            first_id = ring.next_id();
        }
        if t > WARMUP {
            left += ring.exited().len() as u64;
            bulk_fronts += ring
                .view()
                .positions
                .iter()
                .filter(|&&x| (30..70).contains(&x))
                .count() as u64;
        }
        true
    });
    let bonds = f64::from(CELLS) / f64::from(CELLS - 1);
    Run {
        j: averages.means.flow * bonds,
        j_se: averages.flow_se.unwrap() * bonds,
        inflow: (ring.next_id() - first_id) as f64 / STEPS as f64,
        outflow: left as f64 / STEPS as f64,
        bulk: bulk_fronts as f64 / (40 * STEPS) as f64,
    }
}

/// Every current of a run agrees: the inner hops, the entries and the
/// exits per step (N changes by at most K over the run, so the counts
/// differ by at most K / T = 0.005, plus their own noise).
fn consistent(r: &Run, what: &str) {
    for (name, q) in [("inflow", r.inflow), ("outflow", r.outflow)] {
        assert!(
            (q - r.j).abs() < 0.012,
            "{what}: {name} {q} vs bulk current {}",
            r.j
        );
    }
    assert!(r.j_se < 0.005, "{what}: standard error {}", r.j_se);
}

#[test]
fn maximal_current_phase_carries_one_quarter_at_half_density() {
    for (alpha, beta) in [(1.0, 1.0), (0.9, 0.8)] {
        let r = run(alpha, beta, 1);
        let what = format!("alpha {alpha} beta {beta}");
        consistent(&r, &what);
        // 1/4 plus the O(1/K) shift (0.004 for DDM's boundaries at
        // alpha = beta = 1) and four standard errors.
        assert!(
            (r.j - 0.25).abs() < 0.006 + 4.0 * r.j_se,
            "{what}: J = {} +- {}",
            r.j,
            r.j_se
        );
        assert!(
            (r.bulk - 0.5).abs() < 0.04,
            "{what}: bulk density {}",
            r.bulk
        );
    }
}

/// Two runs of one boundary-set phase, `label`led by their other
/// boundary's value `other` (1.0 and 0.7): the bulk is dilute (or dense),
/// J follows rho (1 - rho), does not depend on the other boundary, and
/// stays below the maximal current.
fn one_boundary_phase(runs: &[Run], label: impl Fn(f64) -> String, dense: bool, other: &str) {
    for (r, v) in runs.iter().zip([1.0, 0.7]) {
        let what = label(v);
        consistent(r, &what);
        if dense {
            assert!(r.bulk > 0.7, "{what}: bulk density {}", r.bulk);
        } else {
            assert!(r.bulk < 0.3, "{what}: bulk density {}", r.bulk);
        }
        let bulk_law = r.bulk * (1.0 - r.bulk);
        assert!(
            (r.j - bulk_law).abs() < 0.004 + 4.0 * r.j_se,
            "{what}: J = {} but rho (1 - rho) = {bulk_law}",
            r.j
        );
    }
    // Independent runs: their difference has sqrt(2) standard errors.
    let se = runs[0].j_se.hypot(runs[1].j_se);
    assert!(
        (runs[0].j - runs[1].j).abs() < 4.0 * se,
        "J depends on {other}: {} vs {} (+- {se})",
        runs[0].j,
        runs[1].j
    );
    // Below the maximal current: a phase of its own.
    assert!(runs[0].j < 0.25 - 0.05, "J = {}", runs[0].j);
}

#[test]
fn low_density_phase_is_set_by_the_entry_alone() {
    let runs: Vec<Run> = [1.0, 0.7].iter().map(|&beta| run(0.2, beta, 2)).collect();
    let label = |beta| format!("alpha 0.2 beta {beta}");
    one_boundary_phase(&runs, label, false, "beta in the low-density phase");
}

#[test]
fn high_density_phase_is_set_by_the_exit_alone() {
    let runs: Vec<Run> = [1.0, 0.7].iter().map(|&alpha| run(alpha, 0.2, 3)).collect();
    let label = |alpha| format!("alpha {alpha} beta 0.2");
    one_boundary_phase(&runs, label, true, "alpha in the high-density phase");
}

/// The stationary current and mean occupancy of each cell (at the end of a
/// step) of this engine's open-road TASEP on `cells` cells, exactly: the
/// one-step transition of every configuration is enumerated (exit open or
/// not; every sequence of the N picks among the vehicles present at the
/// step's start, an idle pick for one that has left; the entry), and the
/// stationary distribution found by iterating it.
fn exact(cells: u32, alpha: f64, beta: f64) -> (f64, Vec<f64>) {
    let states = 1usize << cells;
    // Per state: (next state, probability, vehicles that left).
    let mut moves: Vec<Vec<(usize, f64, u32)>> = vec![Vec::new(); states];
    for (s, out) in moves.iter_mut().enumerate() {
        let start: Vec<u32> = (0..cells).filter(|&c| s >> c & 1 == 1).collect();
        let n = start.len();
        let sequences = n.pow(n as u32).max(1);
        for (open, p_gate) in [(true, beta), (false, 1.0 - beta)] {
            for seq in 0..sequences {
                let mut x = start.clone();
                let mut left = 0;
                let mut rest = seq;
                for _ in 0..n {
                    let i = rest % n;
                    rest /= n;
                    if i >= x.len() {
                        continue;
                    }
                    if i + 1 < x.len() {
                        if x[i] + 1 < x[i + 1] {
                            x[i] += 1;
                        }
                    } else if open && x[i] == cells - 1 {
                        x.pop();
                        left += 1;
                    } else if x[i] < cells - 1 {
                        x[i] += 1;
                    }
                }
                let p = p_gate / sequences as f64;
                let mask = |x: &[u32]| x.iter().fold(0usize, |m, &c| m | 1 << c);
                if x.first() == Some(&0) {
                    out.push((mask(&x), p, left));
                } else {
                    out.push((mask(&x) | 1, p * alpha, left));
                    out.push((mask(&x), p * (1.0 - alpha), left));
                }
            }
        }
    }
    let mut pi = vec![1.0 / states as f64; states];
    for _ in 0..20_000 {
        let mut next = vec![0.0; states];
        for (s, out) in moves.iter().enumerate() {
            for &(t, p, _) in out {
                next[t] += pi[s] * p;
            }
        }
        pi = next;
    }
    let j = moves
        .iter()
        .enumerate()
        .map(|(s, out)| pi[s] * out.iter().map(|&(_, p, l)| p * f64::from(l)).sum::<f64>())
        .sum();
    let occupancy = (0..cells)
        .map(|c| (0..states).filter(|s| s >> c & 1 == 1).map(|s| pi[s]).sum())
        .collect();
    (j, occupancy)
}

#[test]
fn short_roads_carry_the_exact_current_of_their_chain() {
    // K = 3 and 4 cells, up to 4 vehicles and 256 pick sequences a step,
    // against 200 000 simulated steps. The bound is five standard errors of
    // the simulated means (100 batches of 2000 steps; the chain forgets
    // its state within a few steps, so the batches are independent).
    // On two cells road.rs checks the closed form. Here J is 0.23 to 0.40
    // with a standard error of about 6e-4 (bound 3e-3); the same chain with
    // the entry needing cell 0 free at the step's start instead of after the
    // picks gives 0.222 instead of 0.254 at K = 3, alpha = 0.3, beta = 0.8,
    // and 0.341 instead of 0.346 at K = 4, alpha = beta = 0.9.
    for (cells, alpha, beta) in [(3, 1.0, 1.0), (3, 0.3, 0.8), (4, 0.6, 0.4), (4, 0.9, 0.9)] {
        let (j, occupancy) = exact(cells, alpha, beta);
        let mut ring = Ring::new(u64::from(cells), vec![], vec![], Tasep::new(1), 7).unwrap();
        ring.set_open(OpenRoad { alpha, beta }).unwrap();
        let (batches, len) = (100, 2000);
        let mut left = vec![0u64; batches];
        let mut full = vec![vec![0u64; batches]; cells as usize];
        for b in 0..batches {
            for _ in 0..len {
                ring.step();
                left[b] += ring.exited().len() as u64;
                for &x in ring.view().positions {
                    full[x as usize][b] += 1;
                }
            }
        }
        let check = |what: String, counts: &[u64], want: f64| {
            let means: Vec<f64> = counts.iter().map(|&c| c as f64 / len as f64).collect();
            let m = means.iter().sum::<f64>() / batches as f64;
            let var = means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (batches - 1) as f64;
            let se = (var / batches as f64).sqrt();
            assert!(
                (m - want).abs() < 5.0 * se.max(1e-4),
                "{what}: {m} +- {se}, exactly {want}"
            );
        };
        let at = format!("K {cells} alpha {alpha} beta {beta}");
        check(format!("{at}: current"), &left, j);
        for (c, counts) in full.iter().enumerate() {
            check(format!("{at}: cell {c}"), counts, occupancy[c]);
        }
    }
}
