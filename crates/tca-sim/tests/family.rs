//! The models beyond the VDR family, through the engine: exact next states
//! of hand-built rings, the update schemes, invariants over random
//! parameters, and known results.

mod common;

use proptest::prelude::*;
use tca_sim::{
    Averages, Bjh, BrakeLight, Config, EmmerichRank, ExtraParams, Fi, Follower, Hs, Init,
    InitSpeed, Isa, Kkw, Measurement, Model, OpenRoad, Ring, RingVisitor, RuleSet, Schedule,
    Scheme, T2, T2Modified, Tasep, Toca, TrafficLight, Vdr, run,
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
    common::assert_counts_within(&seen, &[60..140, 150..250, 60..140]);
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

/// Whether `R` moves into room its leader is sure to leave (the
/// brake-light model), so its move may exceed its own gap.
fn anticipates<R: RuleSet>() -> bool {
    std::any::type_name::<R>().ends_with("BrakeLight")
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
                        // The brake-light model anticipates: it may move
                        // into the room its leader leaves, never beyond
                        // its leader's gap as well (no overlap is checked
                        // above).
                        let room = if anticipates::<R>() && before.len() > 1 {
                            gaps[i] + gaps[(i + 1) % before.len()]
                        } else {
                            gaps[i]
                        };
                        assert!(v <= room, "moved {v} with gap {}", gaps[i]);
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
        ring in common::ring(300),
        model in other_model(),
        ps in common::probability(),
        pac in 0.0f64..=1.0,
        pdc in 0.0f64..=1.0,
        h in prop_oneof![Just(0.0), Just(1.0), 0.0f64..=4.0, Just(64.0)],
    ) -> Config {
        Config {
            model,
            extra: ExtraParams { ps, pac, pdc, h, ..ExtraParams::default() },
            ..ring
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
    // TOCA and BJH take two draws per vehicle, T2 none, FI one; KKW reads
    // its leader through a path of its own.
    for model in [Model::Toca, Model::Bjh, Model::T2, Model::Fi, Model::Kkw] {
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
        common::assert_deterministic_flow(&a, n as f64 / 1000.0, "");
    }
}

/// The configuration after `steps` steps of `config`.
fn final_state(config: &Config, steps: usize) -> (Vec<u32>, Vec<u8>) {
    config.with_ring(Trajectory { steps, isa: None }).unwrap()
}

/// A ring of `model` with explicit vmax, initial condition and extra
/// parameters (p = p0 = 0).
fn start(
    model: Model,
    (cells, vehicles, vmax): (u64, u64, u32),
    (init, init_speed): (Init, InitSpeed),
    extra: ExtraParams,
) -> Config {
    Config {
        model,
        cells,
        vehicles,
        vmax,
        p0: c(0.0),
        p: c(0.0),
        init,
        init_speed,
        seed: 1,
        extra,
    }
}

#[test]
fn t2_has_a_jammed_branch_half_of_one_minus_k_beside_free_flow_q_equals_k() {
    // Original T2, vmax = 1 (slow-to-start Rule 184), deterministic. The
    // front vehicle of a jam starts once its gap is 2, two steps after its
    // leader did, so the jam's front recedes one cell every two steps and
    // emits vehicles 3 cells apart at speed 1. A jam of L_J cells and an
    // outflow of L_F cells at density 1/3 fill the ring: L_J + L_F = K,
    // L_J + L_F / 3 = N, so (K - N) / 2 vehicles move and q = (1 - k) / 2.
    // Below k = 1/3 the outflow is denser than the ring and the jam
    // dissolves into free flow, q = k. A homogeneous start at speed 1 with
    // every gap >= 1 (k <= 1/2) never stops anyone: q = k. Between 1/3 and
    // 1/2 both branches exist (the model's metastability).
    let t2 = |vmax, n, init| start(Model::T2, (1000, n, vmax), init, ExtraParams::default());
    for n in [100, 200, 300, 333, 334, 350, 400, 450, 500, 600, 800, 900] {
        let k = n as f64 / 1000.0;
        let jam = average(&t2(1, n, (Init::Jam, InitSpeed::Zero)), 3000, 1000);
        let expected = k.min((1.0 - k) / 2.0);
        assert!(
            (jam.means.flow - expected).abs() < 1e-9 && jam.means.flow_std < 1e-9,
            "k = {k}: q = {} vs {expected}",
            jam.means.flow
        );
        // Speeds never rise above their start: from rest, vmax = 5 is vmax = 1.
        let jam5 = average(&t2(5, n, (Init::Jam, InitSpeed::Zero)), 3000, 1000);
        assert_eq!(jam5.means.flow, jam.means.flow, "k = {k}");
        if n <= 500 {
            let free = average(&t2(1, n, (Init::Homogeneous, InitSpeed::Max)), 3000, 1000);
            common::assert_near(free.means.flow, k, 1e-9, &format!("k = {k}: q"));
        }
    }
}

#[test]
fn t2_modified_with_certain_hesitation_has_the_jammed_branch_half_of_one_minus_k() {
    // p_s = 1, p = 0: a stopped vehicle with g = 1 never starts, one with
    // g >= 2 always does, so again each vehicle leaves the jam two steps
    // after its leader (whose second move takes the gap from 1 to at least
    // 3) and the flux argument of original T2 gives q = (1 - k) / 2 whatever
    // vmax. The outflow, vehicles 2 vmax + 1 cells apart at vmax, is denser
    // than the ring below k = 1 / (2 vmax + 1), where the jam dissolves into
    // free flow, q = vmax k: the two meet there, so q = min(vmax k, (1 - k) / 2).
    // At vmax = 5 the departures every other step make q alternate with
    // period 2, so the measured steps are even in number. At vmax = 1 the
    // rule is original T2.
    let hesitant = ExtraParams {
        ps: 1.0,
        ..ExtraParams::default()
    };
    let jam = (Init::Jam, InitSpeed::Zero);
    for vmax in [1, 2, 5] {
        for n in [50, 100, 150, 300, 500, 700, 900] {
            let k = n as f64 / 1000.0;
            let config = start(Model::T2Modified, (1000, n, vmax), jam, hesitant);
            let a = average(&config, 5000, 1000);
            let expected = (f64::from(vmax) * k).min((1.0 - k) / 2.0);
            common::assert_near(
                a.means.flow,
                expected,
                1e-9,
                &format!("vmax = {vmax}, k = {k}: q"),
            );
            if vmax == 1 {
                let t2 = start(Model::T2, (1000, n, 1), jam, ExtraParams::default());
                assert_eq!(final_state(&config, 500), final_state(&t2, 500));
            }
        }
    }
}

#[test]
fn t2_modified_without_hesitation_or_noise_is_deterministic_nasch() {
    // p_s = 0 starts every stopped vehicle with g = 1 at speed 1, which is
    // what min(v + 1, g, vmax) gives: with p = 0 the rule is NaSch's, so
    // q = min(vmax k, 1 - k) from a random start.
    let eager = ExtraParams {
        ps: 0.0,
        ..ExtraParams::default()
    };
    for n in [50, 100, 160, 166, 167, 170, 250, 500, 900] {
        let config = start(
            Model::T2Modified,
            (1000, n, 5),
            (Init::Random, InitSpeed::Random),
            eager,
        );
        let a = average(&config, 2000, 500);
        common::assert_deterministic_flow(&a, n as f64 / 1000.0, "");
    }
}

#[test]
fn t2_modified_jammed_branch_is_one_minus_k_over_one_plus_ps() {
    // p = 0, 0 < p_s < 1: the vehicle at a jam's front has g = 1 the step
    // after its leader leaves and starts with probability 1 - p_s; if it
    // stays, its leader's second move gives it g >= 3 and it starts next
    // step. Departures are a renewal process with intervals 1 or 2 (mean
    // mu = 1 + p_s, variance p_s (1 - p_s)): the front recedes 1 / mu cells
    // per step, and the flux argument gives q = (1 - k) / (1 + p_s). Over T
    // steps the departures' standard deviation makes that of q
    // (1 - k) sqrt(p_s (1 - p_s) / (mu^3 T)), at most 7e-4 here; the bound
    // is 5 of them, while at p_s = 1/4 and 3/4 taking p_s for the start
    // probability would be off by more than 0.06.
    let steps = 100_000;
    for (ps, seed) in [(0.25, 1), (0.5, 2), (0.75, 3)] {
        for n in [300, 500, 700] {
            let k = n as f64 / 1000.0;
            let config = Config {
                seed,
                ..start(
                    Model::T2Modified,
                    (1000, n, 5),
                    (Init::Jam, InitSpeed::Zero),
                    ExtraParams {
                        ps,
                        ..ExtraParams::default()
                    },
                )
            };
            let a = average(&config, 5000, steps);
            let mu: f64 = 1.0 + ps;
            let expected = (1.0 - k) / mu;
            let sigma = (1.0 - k) * (ps * (1.0 - ps) / (mu.powi(3) * steps as f64)).sqrt();
            assert!(
                (a.means.flow - expected).abs() < 5.0 * sigma,
                "p_s = {ps}, k = {k}: q = {} vs {expected} (sigma {sigma:.1e})",
                a.means.flow
            );
        }
    }
}

/// TOCA's time headway H and probabilities p_ac, p_dc (the other models'
/// parameters at their defaults).
fn toca_params(h: f64, pac: f64, pdc: f64) -> ExtraParams {
    ExtraParams {
        h,
        pac,
        pdc,
        ..ExtraParams::default()
    }
}

#[test]
fn toca_with_unit_headway_and_certain_acceleration_is_deterministic_nasch() {
    // H = 1, p_ac = 1: g > v H is g >= v + 1, so v <- min(v + 1, g, vmax)
    // exactly; and after v <- min(v, g), g < v H never holds, so p_dc has
    // no effect. Same trajectories as NaSch (p = p0 = 0) from the same
    // start, hence q = min(vmax k, 1 - k).
    for pdc in [0.0, 0.5, 1.0] {
        let toca = toca_params(1.0, 1.0, pdc);
        let random = (Init::Random, InitSpeed::Random);
        for n in [50, 100, 160, 166, 167, 170, 250, 500, 900] {
            let config = start(Model::Toca, (1000, n, 5), random, toca);
            let a = average(&config, 2000, 500);
            common::assert_deterministic_flow(&a, n as f64 / 1000.0, &format!("p_dc = {pdc}, "));
        }
        let nasch = start(Model::Stca, (1000, 300, 5), random, ExtraParams::default());
        assert_eq!(
            final_state(&start(Model::Toca, (1000, 300, 5), random, toca), 300),
            final_state(&nasch, 300),
            "p_dc = {pdc}"
        );
    }
}

#[test]
fn toca_homogeneous_flow_keeps_the_time_headway() {
    // p_ac = p_dc = 1 on a homogeneous ring with every gap g, from rest:
    // all vehicles stay alike. From v a vehicle accelerates when g > v H and
    // then brakes back unless g >= (v + 1) H, so it climbs while (v + 1) H
    // <= g and settles at v* = min(vmax, floor(g / H)) (at most g for
    // H >= 1): q = v* / (g + 1). The time headway H caps every speed at
    // g / H; at g = v H exactly it neither accelerates nor brakes.
    for h in [1.12, 1.5, 2.0] {
        let toca = toca_params(h, 1.0, 1.0);
        // The rule's own H (resolved to 2^-16), for the expected value.
        let resolved = Toca::new(5, h, 1.0, 1.0).h();
        for g in 0..=13u64 {
            let n = 60;
            let config = start(
                Model::Toca,
                (n * (g + 1), n, 5),
                (Init::Homogeneous, InitSpeed::Zero),
                toca,
            );
            let a = average(&config, 20, 100);
            let v = (g as f64 / resolved).floor().min(5.0);
            let expected = v / (g + 1) as f64;
            assert!(
                (a.means.flow - expected).abs() < 1e-12 && a.means.flow_std == 0.0,
                "H = {h}, g = {g}: q = {} vs {expected}",
                a.means.flow
            );
        }
    }
}

#[test]
fn toca_free_vehicles_accelerate_binomially_and_never_slow_down() {
    // A vehicle far from others (g > vmax H) accelerates by one with
    // probability p_ac per step and never brakes: from rest its speed at
    // step t is min(vmax, B) with B ~ Binomial(t, p_ac), and once at vmax
    // it stays there (TOCA has no noise in free flow, unlike STCA's
    // vmax - p). 10^5 vehicles 100 cells apart cannot meet within 10 steps;
    // the bound on each step's mean speed is 5 standard errors of it.
    let m = 100_000;
    for pac in [0.3, 0.9] {
        let config = start(
            Model::Toca,
            (100 * m, m, 5),
            (Init::Homogeneous, InitSpeed::Zero),
            ExtraParams {
                pac,
                ..ExtraParams::default()
            },
        );
        let means = config.with_ring(MeanSpeeds { steps: 10 }).unwrap();
        for (t, &got) in (1u32..).zip(&means) {
            // min(5, B): its mean and variance from the binomial law.
            let (mut mean, mut square, mut choose) = (0.0, 0.0, 1.0);
            for j in 0..=t {
                if j > 0 {
                    choose *= f64::from(t - j + 1) / f64::from(j);
                }
                let prob = choose * pac.powi(j as i32) * (1.0 - pac).powi((t - j) as i32);
                let v = f64::from(j.min(5));
                mean += prob * v;
                square += prob * v * v;
            }
            let se = ((square - mean * mean) / m as f64).sqrt();
            assert!(
                (got - mean).abs() < 5.0 * se,
                "p_ac = {pac}, t = {t}: v_s = {got} vs {mean} (se {se:.1e})"
            );
        }
        let free = start(
            Model::Toca,
            (10_000, 20, 5),
            (Init::Homogeneous, InitSpeed::Zero),
            ExtraParams {
                pac,
                ..ExtraParams::default()
            },
        );
        assert_eq!(
            average(&free, 500, 5000).means.mean_speed,
            5.0,
            "p_ac = {pac}"
        );
    }
}

/// The space-mean speed after each of the first `steps` steps.
struct MeanSpeeds {
    steps: usize,
}

impl RingVisitor for MeanSpeeds {
    type Output = Vec<f64>;
    fn visit<R: RuleSet>(self, mut ring: Ring<R>) -> Vec<f64> {
        (0..self.steps).map(|_| ring.step().mean_speed()).collect()
    }
}

#[test]
fn free_flow_speed_is_vmax_minus_p_for_fi_and_emmerich_rank() {
    // 20 vehicles on 10^4 cells barely interact; each speed is 5 or 4 with
    // probabilities 1 - p and p (statistical error about 1e-3).
    for model in [Model::Fi, Model::EmmerichRank] {
        for (seed, p) in [(1, 0.25), (2, 0.5)] {
            let a = average(&ring(model, 10_000, 20, p, seed), 100, 10_000);
            common::assert_near(
                a.means.mean_speed,
                5.0 - p,
                6e-3,
                &format!("{model:?} p = {p}: v_s"),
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
        common::assert_near(a.means.flow, expected, 3e-3, &format!("N = {n}: q"));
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
        (a.means.mean_speed - b.means.mean_speed).abs() < 0.03
            && (a.means.stopped_fraction - b.means.stopped_fraction).abs() < 0.01,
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
    assert!(average(&stca, 2000, 5000).means.flow > a.means.flow + 0.05);
}

#[test]
fn hs_homogeneous_ring_from_rest_settles_one_below_the_optimal_velocity() {
    // Deterministic HS (p = 0) on the paper's lattice (vmax 15, vehicles of
    // two cells): every vehicle sees the same gap d, and from rest
    // v <- v + floor(10 (V(d) - v) / 13) climbs to V(d) - 1 and stops there
    // (the increment floors to 0 at V - v = 1, and never lands on V), so the
    // flow is k (V(d) - 1): 14, 11, 4, 2 and 0 cells/s for d = 38, 18, 8, 6, 3.
    let extra = ExtraParams {
        length: 2,
        ..ExtraParams::default()
    };
    for (n, settled) in [(10, 14), (20, 11), (40, 4), (50, 2), (80, 0)] {
        let config = start(
            Model::Hs,
            (400, n, 15),
            (Init::Homogeneous, InitSpeed::Zero),
            extra,
        );
        let (_, v) = final_state(&config, 30);
        assert!(v.iter().all(|&s| s == settled), "N = {n}: {v:?}");
        let a = average(&config, 30, 20);
        let k = n as f64 / 400.0;
        assert!(
            (a.means.flow - k * f64::from(settled)).abs() < 1e-12,
            "N = {n}"
        );
    }
}

#[test]
fn hs_moves_by_the_relaxed_speed_through_the_engine() {
    // Gaps 37 and 3 (one-cell vehicles, vmax 15): the free vehicle jumps
    // from rest to floor(150 / 13) = 11; the one at 4 cells/s behind its
    // leader with g = 3 (V = 1) slows to 4 + floor(-30 / 13) = 1.
    let (x, v) = step(Hs::new(15, c(0.0)), 42, &[0, 38], &[0, 4]);
    assert_eq!((x, v), (vec![11, 39], vec![11, 1]));
}

/// VDR driven through the engine's path for rules that read their leader
/// ([`RuleSet::LEADER`]), ignoring the leader: must give exactly the
/// trajectory of VDR through the vectorised kernel.
#[derive(Clone)]
struct ViaLeader(Vdr);

impl RuleSet for ViaLeader {
    const LEADER: bool = true;
    fn vmax(&self) -> u32 {
        self.0.vmax()
    }
    fn prepare(&mut self, t: u64) {
        self.0.prepare(t);
    }
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        self.0.next_speed(v, g, xi)
    }
}

#[test]
fn the_leader_path_draws_and_gaps_as_the_kernel_does() {
    // More than one segment, a ragged last block, a ring and an open road,
    // with and without a light, one-cell and long vehicles.
    let n = tca_sim::SEGMENT + 21;
    let cells = (3 * n + 40) as u64;
    let x: Vec<u32> = (0..n as u32).map(|i| 3 * i + (i % 2)).collect();
    let v: Vec<u8> = (0..n).map(|i| (i * 7 % 6) as u8).collect();
    let vdr = Vdr::new(5, c(0.4), c(0.2), false);
    let light = TrafficLight {
        cell: 3 * 16_000 + 2,
        green: 3,
        red: 4,
    };
    for (open, lit, length) in [
        (false, false, 1),
        (true, false, 1),
        (false, true, 1),
        (true, true, 2),
    ] {
        let mut a = Ring::new(cells, x.clone(), v.clone(), vdr.clone(), 9).unwrap();
        let mut b = Ring::new(cells, x.clone(), v.clone(), ViaLeader(vdr.clone()), 9).unwrap();
        if open {
            let road = OpenRoad {
                alpha: 0.7,
                beta: 0.5,
            };
            a.set_open(road);
            b.set_open(road);
        }
        if lit {
            a.set_light(light);
            b.set_light(light);
        }
        a.set_length(length).unwrap();
        b.set_length(length).unwrap();
        for t in 0..12 {
            assert_eq!(a.step(), b.step(), "step {t} {open} {lit} {length}");
            assert_eq!(a.view().positions, b.view().positions);
            assert_eq!(a.view().speeds, b.view().speeds);
        }
        assert_eq!(a.generators(), b.generators());
    }
}

#[test]
fn kkw_reads_its_leaders_speed_through_the_engine() {
    // Three vehicles on 200 cells with the draws of segment 0's first
    // round: vehicle 0 (v = 10, g = 19 <= 25.5) synchronises with a slower
    // leader (v = 4), vehicle 1 (v = 4, g = 9 <= 10.2) with a faster one
    // (v = 8), vehicle 2 (v = 8, g = 169) is free.
    let rule = Kkw::new(60, c(0.425), c(0.04));
    let (x, v) = ([0u32, 20, 30], [10u8, 4, 8]);
    let xi = tca_sim::rng::LaneRng::new(5, 0).round();
    let seen = [(10, 19, 4), (4, 9, 8), (8, 169, 10)];
    let mut want_x = Vec::new();
    let mut want_v = Vec::new();
    for (j, &(v, g, leader_v)) in seen.iter().enumerate() {
        let me = Follower {
            v,
            g,
            leader_v,
            ..Follower::default()
        };
        let (vn, _) = rule.follow(me, xi[j]);
        want_x.push(x[j] + vn);
        want_v.push(vn as u8);
    }
    // Without the noise's draw the deterministic speeds are 9, 5 and 9.
    for (j, &d) in [9u32, 5, 9].iter().enumerate() {
        assert!(u32::from(want_v[j]).abs_diff(d) <= 1, "{j}");
    }
    assert_eq!(step(rule, 200, &x, &v), (want_x, want_v));
}

#[test]
fn kkw_without_random_deceleration_reaches_vmax_in_free_flow() {
    // p = p0 = 0 on the published lattice (vmax 60, vehicles of 15 cells):
    // gaps of 235 cells are beyond the synchronization distance at every
    // speed (k vmax = 153), speeds only grow (+1, or +2 with p_a) and stop
    // at vmax, so after 60 steps the flow is exactly k vmax.
    let config = start(
        Model::Kkw,
        (1000, 4, 60),
        (Init::Homogeneous, InitSpeed::Zero),
        ExtraParams {
            length: 15,
            ..ExtraParams::default()
        },
    );
    let a = average(&config, 60, 20);
    assert_eq!(a.means.flow, 4.0 * 60.0 / 1000.0);
    assert_eq!(a.means.mean_speed, 60.0);
}

#[test]
fn brake_lights_are_carried_by_the_engine_and_anticipation_moves_past_the_gap() {
    // No noise, vmax 20, h 6, security gap 7, vehicles of 5 cells on 200.
    // Step 1: vehicle 1 (v 12) must brake to its gap 8 behind the standing
    // vehicle 2 and lights up; vehicle 0 (v 16, gap 15) anticipates that
    // its leader moves min(8, 12) - 7 = 1 cell more than nothing and keeps
    // 16, beyond its gap. Step 2: vehicle 0 sees its leader's light within
    // its horizon, so does not accelerate, and brakes to its gap 7 (its
    // leader's anticipated speed min(1, 8) is below the security gap):
    // lit. Vehicle 1, lit itself and close, brakes to 1: lit again.
    let rule = BrakeLight::new(20, 6, 7, (0.0, 0.0, 0.0));
    let mut ring = Ring::new(200, vec![0, 20, 33], vec![16, 12, 0], rule, 5).unwrap();
    ring.set_length(5).unwrap();
    assert_eq!(ring.states(), [0, 0, 0]);
    ring.step();
    assert_eq!(ring.view().positions, [16, 28, 34]);
    assert_eq!(ring.view().speeds, [16, 8, 1]);
    assert_eq!(ring.states(), [0, 1, 0]);
    ring.step();
    assert_eq!(ring.view().positions, [23, 29, 36]);
    assert_eq!(ring.view().speeds, [7, 1, 2]);
    assert_eq!(ring.states(), [1, 1, 0]);
    // Rules that do not read their leader keep no state.
    let vdr = Ring::new(10, vec![0], vec![0], Vdr::new(5, c(0.0), c(0.0), false), 1).unwrap();
    assert!(vdr.states().is_empty());
}

/// The brake-light model's three regimes on its published lattice (vmax 20,
/// vehicles 5 cells long on 1.5 m cells, p_b 0.94, p_0 0.5, p_d 0.1, h 6,
/// security gap 7), on a ring of 2000 cells (3 km) from random positions:
/// free flow at 10 vehicles/km runs at vmax - p_d (19.9 cells/s, 107
/// km/h) with nobody standing; at 30/km the speed falls to a third to
/// three quarters of it while hardly anyone stands (the synchronized-like
/// regime: slow, but moving); at 53/km a quarter of the vehicles stand in
/// jams. Measured with seed 1: 19.90, 7.76 (0.7 % standing), 3.57 (24.8 %).
#[test]
fn brake_light_fundamental_diagram_has_its_three_regimes() {
    let at = |vehicles: u64| {
        let resolved = Model::BrakeLight
            .resolve(&tca_sim::Given::default())
            .unwrap();
        let config = Config {
            model: Model::BrakeLight,
            cells: 2000,
            vehicles,
            vmax: 20,
            p0: resolved.p0,
            p: resolved.p,
            init: Init::Random,
            init_speed: InitSpeed::Zero,
            seed: 1,
            extra: ExtraParams {
                length: 5,
                ..resolved.extra
            },
        };
        config
            .with_ring(Average {
                warmup: 2000,
                steps: 3000,
            })
            .unwrap()
    };
    let free = at(30);
    assert!((free.means.mean_speed - 19.9).abs() < 0.1, "{free:?}");
    assert_eq!(free.means.stopped_fraction, 0.0);
    let synchronized = at(90);
    assert!(
        (20.0 / 3.0..15.0).contains(&synchronized.means.mean_speed)
            && synchronized.means.stopped_fraction < 0.05,
        "{synchronized:?}"
    );
    let jam = at(160);
    assert!(
        jam.means.mean_speed < 5.0 && jam.means.stopped_fraction > 0.15,
        "{jam:?}"
    );
    // Free flow's q = k v is exact; the flow at 30/km exceeds both ends'.
    assert!((free.means.flow - 0.015 * free.means.mean_speed).abs() < 1e-12);
    assert!(synchronized.means.flow > free.means.flow && synchronized.means.flow > jam.means.flow);
}
