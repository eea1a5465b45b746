//! The models beyond the VDR family, through the engine: exact next states
//! of hand-built rings, the update schemes, invariants over random
//! parameters, and known results.

use proptest::prelude::*;
use tca_sim::{
    Averages, Bjh, Config, EmmerichRank, ExtraParams, Fi, Init, InitSpeed, Isa, Measurement, Model,
    Ring, RingVisitor, RuleSet, Schedule, Scheme, T2, T2Modified, Tasep, Toca, run,
};

fn c(p: f64) -> Schedule {
    Schedule::constant(p)
}

/// One step of `rule` from (x, v) on `cells` cells: the new (x, v).
fn step<R: RuleSet>(rule: R, cells: u64, x: &[u32], v: &[u8]) -> (Vec<u32>, Vec<u8>) {
    let mut ring = Ring::new(cells, x.to_vec(), v.to_vec(), rule, 5).unwrap();
    let m = ring.step();
    assert_eq!(m, ring.measure());
    let view = ring.view();
    (view.positions.to_vec(), view.speeds.to_vec())
}

#[test]
fn fi_moves_each_vehicle_up_to_its_gap_at_once() {
    // Gaps 2, 8 and 7 (across the end of the ring).
    let (x, v) = ([0, 3, 12], [0, 0, 0]);
    assert_eq!(
        step(Fi::new(5, c(0.0)), 20, &x, &v),
        (vec![2, 8, 17], vec![2, 5, 5])
    );
    // p = 1: only the vehicles that reached vmax lose one.
    assert_eq!(
        step(Fi::new(5, c(1.0)), 20, &x, &v),
        (vec![2, 7, 16], vec![2, 4, 4])
    );
}

#[test]
fn t2_needs_two_free_cells_to_start() {
    // vmax = 1: vehicles 0 and 2 stand with g = 0, vehicle 1 moves into g = 1.
    assert_eq!(
        step(T2::new(1), 10, &[0, 1, 3, 4], &[0, 1, 0, 1]),
        (vec![0, 2, 3, 5], vec![0, 1, 0, 1])
    );
    // Stopped with g = 1 stays, with g = 2 or 4 starts.
    assert_eq!(
        step(T2::new(1), 10, &[0, 2, 5], &[0, 0, 0]),
        (vec![0, 3, 6], vec![0, 1, 1])
    );
}

#[test]
fn t2_modified_start_at_gap_one_depends_on_ps_only() {
    let (x, v) = ([0, 2, 5], [0, 0, 0]);
    assert_eq!(
        step(T2Modified::new(5, 1.0, c(0.0)), 10, &x, &v),
        (vec![0, 3, 6], vec![0, 1, 1])
    );
    assert_eq!(
        step(T2Modified::new(5, 0.0, c(0.0)), 10, &x, &v),
        (vec![1, 3, 6], vec![1, 1, 1])
    );
    // p = 1 stops every other starter; the g = 1 one still starts at p_s = 0.
    assert_eq!(
        step(T2Modified::new(5, 0.0, c(1.0)), 10, &x, &v),
        (vec![1, 2, 5], vec![1, 0, 0])
    );
}

#[test]
fn toca_brakes_inside_its_time_headway() {
    // Gaps 2, 6, 9 with p_ac = p_dc = 1, H = 1.12: vehicle 0 brakes
    // (2 < 2 H), vehicle 1 accelerates (6 > 2 H) without braking (6 > 3 H),
    // vehicle 2 holds vmax (9 > 5 H).
    assert_eq!(
        step(Toca::new(5, 1.12, 1.0, 1.0), 20, &[0, 3, 10], &[2, 2, 5]),
        (vec![1, 6, 15], vec![1, 3, 5])
    );
    // p_ac = p_dc = 0: v = min(v, g) only.
    assert_eq!(
        step(Toca::new(5, 1.12, 0.0, 0.0), 20, &[0, 3, 10], &[4, 2, 5]),
        (vec![2, 5, 15], vec![2, 2, 5])
    );
}

#[test]
fn bjh_keeps_a_stopped_vehicle_waiting() {
    let (x, v) = ([0, 5], [0, 3]);
    assert_eq!(
        step(Bjh::new(5, 1.0, c(0.0)), 20, &x, &v),
        (vec![0, 9], vec![0, 4])
    );
    assert_eq!(
        step(Bjh::new(5, 0.0, c(0.0)), 20, &x, &v),
        (vec![1, 9], vec![1, 4])
    );
}

#[test]
fn emmerich_rank_updates_upstream_into_freed_space() {
    // Vehicle 2 has the largest gap and goes first; its followers then see
    // the cell it left and follow in the same step (under parallel update
    // only vehicle 2 could move).
    assert_eq!(
        step(EmmerichRank::new(5, c(0.0)), 20, &[0, 1, 2], &[0, 0, 0]),
        (vec![1, 2, 3], vec![1, 1, 1])
    );
    // Vehicle 0 has the largest gap (5): it sees its leader's old position,
    // then vehicle 2 sees vehicle 0's new one across the end of the ring,
    // and vehicle 1 vehicle 2's.
    assert_eq!(
        step(EmmerichRank::new(5, c(0.0)), 12, &[0, 6, 7], &[0, 0, 0]),
        (vec![1, 7, 8], vec![1, 1, 1])
    );
    // The table: from v = 5 with g = 7, at most 4.
    assert_eq!(
        step(EmmerichRank::new(5, c(0.0)), 30, &[0, 8], &[5, 0]),
        (vec![4, 9], vec![4, 1])
    );
}

#[test]
fn tasep_sub_steps_pick_vehicles_with_replacement() {
    // Two vehicles on three cells, vmax = 1: of the four equally likely
    // pick sequences, (0, 0) moves nobody, (0, 1) and (1, 1) move vehicle 1,
    // (1, 0) moves both.
    let mut seen = [0u32; 3];
    for seed in 0..400 {
        let mut ring = Ring::new(3, vec![0, 1], vec![0, 0], Tasep::new(1), seed).unwrap();
        let m = ring.step();
        let x = ring.view().positions.to_vec();
        let (outcome, moved, stopped) = match x.as_slice() {
            [0, 1] => (0, 0, 2),
            [0, 2] => (1, 1, 1),
            [1, 2] => (2, 2, 0),
            other => panic!("impossible state {other:?}"),
        };
        seen[outcome] += 1;
        assert_eq!((m.sum_speed, m.stopped), (moved, stopped));
    }
    // Expected 100, 200, 100 of 400.
    assert!((60..140).contains(&seen[0]), "{seen:?}");
    assert!((150..250).contains(&seen[1]), "{seen:?}");
    assert!((60..140).contains(&seen[2]), "{seen:?}");
}

#[test]
fn tasep_alone_moves_once_per_step_and_a_full_ring_never() {
    let mut ring = Ring::new(10, vec![3], vec![0], Tasep::new(1), 1).unwrap();
    let m = ring.step();
    assert_eq!(
        (ring.view().positions, m.sum_speed, m.stopped),
        (&[4][..], 1, 0)
    );
    let mut full = Ring::new(4, vec![0, 1, 2, 3], vec![0; 4], Tasep::new(1), 1).unwrap();
    let m = full.step();
    assert_eq!(
        (full.view().positions, m.sum_speed, m.stopped),
        (&[0, 1, 2, 3][..], 0, 4)
    );
}

#[test]
fn models_name_their_schemes() {
    assert_eq!(<Tasep as RuleSet>::SCHEME, Scheme::RandomSequential);
    assert_eq!(<EmmerichRank as RuleSet>::SCHEME, Scheme::Sequential);
    assert_eq!(<Toca as RuleSet>::SCHEME, Scheme::Parallel);
    for model in Model::ALL {
        let config = Config {
            model,
            ..Config::normal_conditions()
        };
        assert_eq!(config.with_ring(SchemeOf).unwrap(), model.scheme());
        assert_eq!(config.build().is_ok(), model.is_vdr_family());
    }
}

struct SchemeOf;
impl RingVisitor for SchemeOf {
    type Output = Scheme;
    fn visit<R: RuleSet>(self, _: Ring<R>) -> Scheme {
        R::SCHEME
    }
}

/// Runs `steps` steps checking every invariant after each.
struct Invariants {
    steps: usize,
}

impl RingVisitor for Invariants {
    type Output = ();
    fn visit<R: RuleSet>(self, mut ring: Ring<R>) {
        let vmax = ring.rule().vmax();
        for _ in 0..self.steps {
            let before: Vec<u32> = ring.view().positions.to_vec();
            let gaps: Vec<u32> = ring.view().gaps().collect();
            let m: Measurement = ring.step();
            let view = ring.view();
            let k = u64::from(view.cells);
            assert_eq!(view.positions.len(), before.len(), "N is conserved");
            if before.is_empty() {
                continue;
            }
            let total: u64 = view.gaps().map(|g| u64::from(g) + 1).sum();
            assert_eq!(total, k, "vehicles overlap or overtook");
            let mut moved_total = 0;
            let mut unmoved = 0;
            for (i, &x) in view.positions.iter().enumerate() {
                let v = u32::from(view.speeds[i]);
                assert!(u64::from(x) < k && v <= vmax);
                let moved = ((u64::from(x) + k - u64::from(before[i])) % k) as u32;
                moved_total += u64::from(moved);
                unmoved += u64::from(moved == 0);
                match R::SCHEME {
                    Scheme::Parallel => {
                        assert_eq!(moved, v);
                        assert!(v <= gaps[i], "moved {v} with gap {}", gaps[i]);
                    }
                    Scheme::Sequential => assert_eq!(moved, v),
                    Scheme::RandomSequential => {}
                }
            }
            assert_eq!(m.sum_speed, moved_total);
            assert_eq!(m.stopped, unmoved);
        }
    }
}

/// The final state after `steps` steps.
struct Trajectory {
    steps: usize,
    isa: Option<Isa>,
}

impl RingVisitor for Trajectory {
    type Output = (Vec<u32>, Vec<u8>);
    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Self::Output {
        if let Some(isa) = self.isa {
            ring.set_isa(isa).unwrap();
        }
        ring.set_parallel(true);
        for _ in 0..self.steps {
            ring.step();
        }
        (ring.view().positions.to_vec(), ring.view().speeds.to_vec())
    }
}

fn other_model() -> impl Strategy<Value = Model> {
    prop::sample::select(Model::ALL[4..].to_vec())
}

prop_compose! {
    fn config()(
        model in other_model(),
        cells in 1u64..300,
        fill in 0.0f64..=1.0,
        vmax in prop_oneof![1u32..=8, Just(255u32)],
        p in prop_oneof![Just(0.0), Just(1.0), 0.0f64..=1.0],
        ps in prop_oneof![Just(0.0), Just(1.0), 0.0f64..=1.0],
        pac in 0.0f64..=1.0,
        pdc in 0.0f64..=1.0,
        h in prop_oneof![Just(0.0), Just(1.0), 0.0f64..=4.0, Just(64.0)],
        init in prop_oneof![Just(Init::Homogeneous), Just(Init::Jam), Just(Init::Random)],
        init_speed in prop_oneof![Just(InitSpeed::Zero), Just(InitSpeed::Max), Just(InitSpeed::Random)],
        seed in any::<u64>(),
    ) -> Config {
        Config {
            model,
            cells,
            vehicles: (fill * cells as f64).round() as u64,
            vmax,
            p0: c(p),
            p: c(p),
            init,
            init_speed,
            seed,
            extra: ExtraParams { ps, pac, pdc, h, ..ExtraParams::default() },
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn every_model_keeps_every_invariant(config in config(), steps in 1usize..40) {
        config.with_ring(Invariants { steps }).unwrap();
    }

    #[test]
    fn every_model_is_reproducible(config in config()) {
        let a = config.with_ring(Trajectory { steps: 20, isa: None }).unwrap();
        let b = config.with_ring(Trajectory { steps: 20, isa: None }).unwrap();
        prop_assert_eq!(a, b);
    }
}

#[test]
fn threads_and_instruction_sets_do_not_change_other_models() {
    // TOCA and BJH take two draws per vehicle, T2 none, FI one.
    for model in [Model::Toca, Model::Bjh, Model::T2, Model::Fi] {
        let config = Config {
            model,
            cells: 200_003,
            vehicles: 2 * tca_sim::SEGMENT as u64 + 37,
            vmax: 5,
            p0: c(0.3),
            p: c(0.3),
            init: Init::Random,
            init_speed: InitSpeed::Random,
            seed: 3,
            extra: ExtraParams::default(),
        };
        let reference = config
            .with_ring(Trajectory {
                steps: 30,
                isa: Some(Isa::Portable),
            })
            .unwrap();
        for isa in Isa::available() {
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let got = pool.install(|| {
                    config.with_ring(Trajectory {
                        steps: 30,
                        isa: Some(isa),
                    })
                });
                assert!(got.unwrap() == reference, "{model:?} {isa:?} x{threads}");
            }
        }
    }
}

/// Averages of `config` after `warmup`, over `steps`.
struct Average {
    warmup: u64,
    steps: u64,
}

impl RingVisitor for Average {
    type Output = Averages;
    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Averages {
        run(&mut ring, self.warmup, self.steps, |_, _| true)
    }
}

fn ring(model: Model, cells: u64, vehicles: u64, p: f64, seed: u64) -> Config {
    Config {
        model,
        cells,
        vehicles,
        p0: c(p),
        p: c(p),
        seed,
        ..Config::normal_conditions()
    }
}

fn average(config: &Config, warmup: u64, steps: u64) -> Averages {
    config.with_ring(Average { warmup, steps }).unwrap()
}

#[test]
fn deterministic_fi_flow_is_min_of_vmax_k_and_one_minus_k() {
    for n in [50, 100, 160, 166, 167, 170, 250, 500, 900] {
        let a = average(&ring(Model::Fi, 1000, n, 0.0, 3), 2000, 500);
        let k = n as f64 / 1000.0;
        let expected = (5.0 * k).min(1.0 - k);
        assert!(
            (a.flow - expected).abs() < 1e-9,
            "k = {k}: q = {} vs {expected}",
            a.flow
        );
        assert!(a.flow_std < 1e-9, "k = {k}: the steady state is stationary");
    }
}

#[test]
fn free_flow_speed_is_vmax_minus_p_for_fi_and_emmerich_rank() {
    // 20 vehicles on 10^4 cells barely interact; each speed is 5 or 4 with
    // probabilities 1 - p and p (statistical error about 1e-3).
    for model in [Model::Fi, Model::EmmerichRank] {
        for (seed, p) in [(1, 0.25), (2, 0.5)] {
            let a = average(&ring(model, 10_000, 20, p, seed), 100, 10_000);
            assert!(
                (a.mean_speed - (5.0 - p)).abs() < 6e-3,
                "{model:?} p = {p}: v_s = {}",
                a.mean_speed
            );
        }
    }
}

#[test]
fn tasep_flow_matches_its_uniform_stationary_state() {
    // On a ring the TASEP's stationary measure is uniform, so a picked
    // vehicle can hop with probability (K - N) / (K - 1): per step of N
    // sub-steps, q = N (K - N) / (K (K - 1)).
    for (n, seed) in [(30, 1), (50, 2), (80, 3)] {
        let config = Config {
            vmax: 1,
            ..ring(Model::Tasep, 100, n, 0.0, seed)
        };
        let a = average(&config, 1000, 40_000);
        let expected = (n * (100 - n)) as f64 / (100.0 * 99.0);
        assert!(
            (a.flow - expected).abs() < 3e-3,
            "N = {n}: q = {} vs {expected}",
            a.flow
        );
    }
}

#[test]
fn bjh_behaves_like_vdr_with_the_combined_start_probability() {
    // A BJH vehicle stopped with room stays stopped with probability
    // p_s + (1 - p_s) p, which is VDR's p0: the two models share their
    // distribution of trajectories though not their draws.
    let (ps, p) = (0.5, 0.1);
    let bjh = Config {
        extra: ExtraParams {
            ps,
            ..ExtraParams::default()
        },
        ..ring(Model::Bjh, 2000, 500, p, 1)
    };
    let vdr = Config {
        p0: c(ps + (1.0 - ps) * p),
        ..ring(Model::Vdr, 2000, 500, p, 2)
    };
    let (a, b) = (average(&bjh, 2000, 5000), average(&vdr, 2000, 5000));
    assert!(
        (a.mean_speed - b.mean_speed).abs() < 0.03
            && (a.stopped_fraction - b.stopped_fraction).abs() < 0.01,
        "BJH {a:?} vs VDR {b:?}"
    );
    // And with p_s = 0 BJH is STCA: its flow is well above the slow-to-start one.
    let stca = Config {
        extra: ExtraParams {
            ps: 0.0,
            ..ExtraParams::default()
        },
        ..bjh.clone()
    };
    assert!(average(&stca, 2000, 5000).flow > a.flow + 0.05);
}
