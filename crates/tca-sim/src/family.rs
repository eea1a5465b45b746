//! Rule sets of the rest of the traffic CA family: Fukui-Ishibashi,
//! Takayasu-Takayasu (original and modified), TOCA, BJH slow-to-start,
//! TASEP, Emmerich-Rank, Helbing-Schreckenberg, Kerner-Klenov-Wolf and
//! the brake-light model of Knospe et al.
//!
//! Each one only says how a vehicle's speed changes; the engine
//! ([`crate::Ring`]) supplies gaps and draws and moves the vehicles in the
//! [`Scheme`] the rule names. As in [`crate::Vdr`], the parallel rules are
//! written with masks rather than branches so that the engine's loop stays
//! vectorised.

use crate::catalogue::FromConfig;
use crate::model::Config;
use crate::params::Schedule;
use crate::rng::Threshold;
use crate::rule::{Follower, RuleSet, Scheduled, Scheme, rule_accessors};

/// Resolution of the time headway H of TOCA: H is used as
/// `round(H 2^16) / 2^16`, so the comparisons `g > v H` are exact integer
/// arithmetic and the same on every machine.
pub const H_SCALE: f64 = 65_536.0;
/// Largest time headway H accepted by [`Toca`]: keeps `g 2^16` and
/// `v H 2^16` within 32 bits for every vmax.
pub const MAX_H: f64 = 64.0;

/// Fukui-Ishibashi: `v <- min(vmax, g)`; if `v = vmax`, with probability p,
/// `v <- v - 1`. p = 0 is the deterministic FI model. Speeds may jump from
/// 0 to vmax in one step.
#[derive(Clone, Debug)]
pub struct Fi {
    vmax: u32,
    p: Scheduled,
}

impl Fi {
    /// The FI rule set with slowdown probability p (of vehicles at vmax).
    pub fn new(vmax: u32, p: Schedule) -> Self {
        Self {
            vmax,
            p: Scheduled::new(p),
        }
    }
}

impl FromConfig for Fi {
    fn from_config(c: &Config) -> Self {
        Fi::new(c.vmax, c.p)
    }
}

impl RuleSet for Fi {
    rule_accessors!(vmax, scheduled p);

    #[inline(always)]
    fn next_speed(&self, _v: u32, g: u32, xi: u32) -> u32 {
        let a = g.min(self.vmax);
        a - (self.p.hit(xi) & u32::from(a == self.vmax))
    }
}

/// Takayasu-Takayasu, original: `v <- min(v, g)`; a stopped vehicle with
/// `g >= 2` starts (`v <- 1`); no noise. This is the slow-to-start Rule 184
/// when vmax = 1; with a larger vmax speeds never rise above their initial
/// values, as the rule says. Deterministic: it takes no draws.
#[derive(Clone, Debug)]
pub struct T2 {
    vmax: u32,
}

impl T2 {
    /// The original T2 rule set.
    pub fn new(vmax: u32) -> Self {
        Self { vmax }
    }
}

impl FromConfig for T2 {
    fn from_config(c: &Config) -> Self {
        T2::new(c.vmax)
    }
}

impl RuleSet for T2 {
    const DRAWS: usize = 0;

    rule_accessors!(vmax, no noise);

    /// The start rule must tell g = 1 from g >= 2 even when vmax = 1.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax.max(2)
    }

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, _xi: u32) -> u32 {
        let start = u32::from(g >= 2);
        let stopped = u32::from(v == 0).wrapping_neg();
        // Select without a branch: `stopped` is all ones or all zeros.
        (v.min(g) & !stopped) | (start & stopped)
    }
}

/// Takayasu-Takayasu, modified (stochastic): a stopped vehicle with `g = 1`
/// starts (`v <- 1`) with probability `1 - p_s` and stays otherwise; every
/// other vehicle follows STCA, `v <- min(v + 1, g, vmax)` then with
/// probability p `v <- max(0, v - 1)`. The hesitant start replaces the STCA
/// noise for that vehicle, so one draw per vehicle suffices.
#[derive(Clone, Debug)]
pub struct T2Modified {
    vmax: u32,
    ps: Threshold,
    p: Scheduled,
}

impl T2Modified {
    /// The modified T2 rule set with start probability `1 - ps` at g = 1 and
    /// slowdown probability p.
    pub fn new(vmax: u32, ps: f64, p: Schedule) -> Self {
        Self {
            vmax,
            ps: Threshold::new(ps),
            p: Scheduled::new(p),
        }
    }
}

impl FromConfig for T2Modified {
    fn from_config(c: &Config) -> Self {
        T2Modified::new(c.vmax, c.extra.ps, c.p)
    }
}

impl RuleSet for T2Modified {
    rule_accessors!(vmax, scheduled p);

    /// g = 1 must stay distinguishable from longer gaps when vmax = 1.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax.max(2)
    }

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        let a = (v + 1).min(g).min(self.vmax);
        let stca = self.p.slow_down(a, xi);
        let start = 1 - self.ps.hit(xi);
        let hesitant = u32::from((v == 0) & (g == 1)).wrapping_neg();
        (stca & !hesitant) | (start & hesitant)
    }
}

/// TOCA, the time-oriented CA: if `v < vmax` and `g > v H`, with
/// probability p_ac `v <- v + 1`; `v <- min(v, g)`; if `v > 0` and
/// `g < v H`, with probability p_dc `v <- v - 1`. Two independent draws per
/// vehicle: the first for p_ac, the second for p_dc. H is resolved to
/// 2^-16 (see [`H_SCALE`]).
#[derive(Clone, Debug)]
pub struct Toca {
    vmax: u32,
    h: u32,
    cap: u32,
    pac: Threshold,
    pdc: Threshold,
}

impl Toca {
    /// The TOCA rule set with time headway `h` (H, in steps, within
    /// `[0, MAX_H]`) and probabilities `pac`, `pdc`.
    pub fn new(vmax: u32, h: f64, pac: f64, pdc: f64) -> Self {
        let h = (h.clamp(0.0, MAX_H) * H_SCALE).round() as u32;
        // The largest gap either comparison can tell apart: g < v H is
        // decided for every g up to ceil(vmax H), g > v H (v < vmax) below it.
        let reach = (u64::from(vmax) * u64::from(h)).div_ceil(1 << 16) as u32;
        Self {
            vmax,
            h,
            cap: vmax.max(reach + 1),
            pac: Threshold::new(pac),
            pdc: Threshold::new(pdc),
        }
    }

    /// The time headway H as resolved by the rule.
    pub fn h(&self) -> f64 {
        f64::from(self.h) / H_SCALE
    }
}

impl FromConfig for Toca {
    fn from_config(c: &Config) -> Self {
        Toca::new(c.vmax, c.extra.h, c.extra.pac, c.extra.pdc)
    }
}

impl RuleSet for Toca {
    const DRAWS: usize = 2;

    rule_accessors!(vmax, no noise);

    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.cap
    }

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        self.next_speed2(v, g, xi, u32::MAX)
    }

    #[inline(always)]
    fn next_speed2(&self, v: u32, g: u32, xi: u32, xi2: u32) -> u32 {
        // g and v H in units of 2^-16 cells: both below 2^31 by MAX_H.
        let g16 = g << 16;
        let accelerate = self.pac.hit(xi) & u32::from((v < self.vmax) & (g16 > v * self.h));
        let a = (v + accelerate).min(g);
        let brake = self.pdc.hit(xi2) & u32::from((a > 0) & (g16 < a * self.h));
        a - brake
    }
}

/// BJH (Benjamin-Johnson-Hui) slow-to-start: a vehicle that was stopped
/// (`v(t - 1) = 0`) and may now move (`g > 0`) waits one more step with
/// probability p_s; otherwise STCA, `v <- min(v + 1, g, vmax)` then with
/// probability p `v <- max(0, v - 1)`. Two independent draws per vehicle:
/// the first for p_s, the second for p.
#[derive(Clone, Debug)]
pub struct Bjh {
    vmax: u32,
    ps: Threshold,
    p: Scheduled,
}

impl Bjh {
    /// The BJH rule set with slow-to-start probability `ps` and slowdown
    /// probability p.
    pub fn new(vmax: u32, ps: f64, p: Schedule) -> Self {
        Self {
            vmax,
            ps: Threshold::new(ps),
            p: Scheduled::new(p),
        }
    }
}

impl FromConfig for Bjh {
    fn from_config(c: &Config) -> Self {
        Bjh::new(c.vmax, c.extra.ps, c.p)
    }
}

impl RuleSet for Bjh {
    const DRAWS: usize = 2;

    rule_accessors!(vmax, scheduled p);

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        self.next_speed2(v, g, xi, u32::MAX)
    }

    #[inline(always)]
    fn next_speed2(&self, v: u32, g: u32, xi: u32, xi2: u32) -> u32 {
        let waits = self.ps.hit(xi) & u32::from((v == 0) & (g > 0));
        let a = (v + 1).min(g).min(self.vmax) * (1 - waits);
        self.p.slow_down(a, xi2)
    }
}

/// TASEP under random-sequential update: each sub-step applies
/// `v <- min(v + 1, g, vmax)` to one randomly picked vehicle, which moves at
/// once (the engine does the picking). vmax = 1 is the classic exclusion
/// process. No draws of its own.
#[derive(Clone, Debug)]
pub struct Tasep {
    vmax: u32,
}

impl Tasep {
    /// The TASEP rule set.
    pub fn new(vmax: u32) -> Self {
        Self { vmax }
    }
}

impl FromConfig for Tasep {
    fn from_config(c: &Config) -> Self {
        Tasep::new(c.vmax)
    }
}

impl RuleSet for Tasep {
    const SCHEME: Scheme = Scheme::RandomSequential;
    const DRAWS: usize = 0;

    rule_accessors!(vmax, no noise);

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, _xi: u32) -> u32 {
        (v + 1).min(g).min(self.vmax)
    }
}

/// Emmerich-Rank, under sequential update (upstream from the vehicle with
/// the largest gap): accelerate by one if `v < vmax` and `v < g`; for
/// `g <= 10` replace v by the table `M[g][v]` (`min(v, g)` for `g <= 4`,
/// `min(v, 4)` for `5 <= g <= 9`, `v` for `g = 10`); then with probability
/// p, `v <- max(0, v - 1)`. The table was made for vmax = 5; for vmax > 10,
/// where it is silent about speeds above the gap, `v <- min(v, g)` keeps
/// vehicles from colliding (it never acts when vmax <= 10).
#[derive(Clone, Debug)]
pub struct EmmerichRank {
    vmax: u32,
    p: Scheduled,
}

impl EmmerichRank {
    /// The Emmerich-Rank rule set with slowdown probability p.
    pub fn new(vmax: u32, p: Schedule) -> Self {
        Self {
            vmax,
            p: Scheduled::new(p),
        }
    }

    /// The table `M[g][v]` applied after acceleration (`g <= 10`), and the
    /// identity beyond.
    #[inline(always)]
    pub fn table(g: u32, v: u32) -> u32 {
        match g {
            0..=4 => v.min(g),
            5..=9 => v.min(4),
            _ => v,
        }
    }
}

impl FromConfig for EmmerichRank {
    fn from_config(c: &Config) -> Self {
        EmmerichRank::new(c.vmax, c.p)
    }
}

impl RuleSet for EmmerichRank {
    const SCHEME: Scheme = Scheme::Sequential;

    rule_accessors!(vmax, scheduled p);

    /// The table distinguishes gaps up to 10.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax.max(10)
    }

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        let a = v + u32::from((v < self.vmax) & (v < g));
        let m = Self::table(g, a).min(g);
        self.p.slow_down(m, xi)
    }
}

/// The optimal velocity V(d) of Helbing-Schreckenberg, in cells of 2.5 m
/// per second, for gaps d = 0..=37 cells; every gap beyond 37 has V = 15.
/// The published table (a discretised optimal-velocity function fitted to
/// motorway data), as TCA+ also tabulates it.
pub const HS_OPTIMAL_VELOCITY: [u8; 38] = [
    0, 0, 1, 1, 2, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 11, 12, 12, 12, 13, 13, 13, 13, 13, 14, 14, 14,
    14, 14, 14, 14, 14, 14, 14, 14, 14, 14, 15,
];

/// Helbing-Schreckenberg's sensitivity lambda = 1 / 1.3 (a time step of
/// 1 s over a relaxation time of 1.3 s), as the exact fraction 10 / 13 so
/// that `floor(lambda (V - v))` is integer arithmetic.
pub const HS_LAMBDA: (i32, i32) = (10, 13);

/// Helbing-Schreckenberg (Phys. Rev. E 59, R2505, 1999), a CA form of the
/// optimal velocity model: `v <- max(0, v + floor(lambda (V(g) - v)))`
/// with the table [`HS_OPTIMAL_VELOCITY`] (capped at vmax) and lambda =
/// 10/13; then with probability p `v <- max(0, v - 1)`. The paper's update
/// alone does not keep `v <= g` (a vehicle at 15 that finds g = 0 would
/// keep 3), so `v <- min(v, g)` comes before the noise, as every rule of
/// this engine must be collision-free. With the floor, a free vehicle
/// starting at rest settles at 14, not 15 (0, 11, 14, 14, ...): the
/// increment is 0 once `V - v = 1`.
#[derive(Clone, Debug)]
pub struct Hs {
    vmax: u32,
    p: Scheduled,
}

impl Hs {
    /// The Helbing-Schreckenberg rule set with noise p; `vmax` caps the
    /// table (15 and above: the published one).
    pub fn new(vmax: u32, p: Schedule) -> Self {
        Self {
            vmax,
            p: Scheduled::new(p),
        }
    }

    /// V(g) of the table, capped at `vmax`.
    #[inline(always)]
    pub fn optimal_velocity(&self, g: u32) -> u32 {
        let last = HS_OPTIMAL_VELOCITY.len() - 1;
        u32::from(HS_OPTIMAL_VELOCITY[(g as usize).min(last)]).min(self.vmax)
    }
}

impl FromConfig for Hs {
    fn from_config(c: &Config) -> Self {
        Hs::new(c.vmax, c.p)
    }
}

impl RuleSet for Hs {
    rule_accessors!(vmax, scheduled p);

    /// The table tells gaps apart up to 37 cells.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax.max(HS_OPTIMAL_VELOCITY.len() as u32 - 1)
    }

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        let (num, den) = HS_LAMBDA;
        let dv = (self.optimal_velocity(g) as i32 - v as i32) * num;
        // div_euclid by a positive divisor is the floor, also below zero.
        let a = (v as i32 + dv.div_euclid(den)).max(0) as u32;
        let a = a.min(g).min(self.vmax);
        self.p.slow_down(a, xi)
    }
}

/// The synchronization coefficient k of Kerner-Klenov-Wolf's distance
/// D(v) = d + k v tau, in hundredths (k = 2.55): a follower synchronises
/// when `100 g <= KKW_K100 v`, exact integer arithmetic.
pub const KKW_K100: u32 = 255;
/// KKW's acceleration probability below the speed [`KKW_VP`].
pub const KKW_PA1: f64 = 0.2;
/// KKW's acceleration probability at and above [`KKW_VP`].
pub const KKW_PA2: f64 = 0.052;
/// The speed (cells of 0.5 m per second, 14 m/s) from which the
/// acceleration probability drops from [`KKW_PA1`] to [`KKW_PA2`].
pub const KKW_VP: u32 = 28;

/// Kerner-Klenov-Wolf (J. Phys. A 35, 9971, 2002), the variant with the
/// linear synchronization distance D(v) = d + k v tau (d the vehicle length,
/// tau one step), a = b = 1 cell/s per step. Deterministic part: within the
/// synchronization distance (`g <= k v`) the vehicle moves towards its
/// leader's speed, `v_c = v + sgn(v_l - v)`, outside it accelerates,
/// `v_c = v + 1`; then `v~ = max(0, min(vmax, g, v_c))`. Stochastic part:
/// one draw gives eta = -1 with probability p_b (p0 if v = 0, p
/// otherwise), +1 with probability p_a (p_a1 below v_p, p_a2 from v_p on)
/// and 0 otherwise; `v <- max(0, min(v~ + eta, vmax, g))`. p_b and p_a
/// depend on the speed of the previous step, v. k = 2.55, p_a1 = 0.2,
/// p_a2 = 0.052, v_p = 28 are fixed; p (0.04) and p0 (0.425) are the
/// catalogue's. Needs the leader's speed ([`RuleSet::LEADER`]).
#[derive(Clone, Debug)]
pub struct Kkw {
    vmax: u32,
    p0: Schedule,
    p: Schedule,
    /// eta = -1 for a stopped / a moving vehicle.
    brake0: Threshold,
    brake: Threshold,
    /// eta = -1 or +1 (the draw below p_b + p_a): stopped (v < v_p
    /// always), moving below v_p, moving from v_p on.
    either0: Threshold,
    either1: Threshold,
    either2: Threshold,
}

impl Kkw {
    /// The KKW rule set with the probabilities of random deceleration p0
    /// (stopped) and p (moving).
    pub fn new(vmax: u32, p0: Schedule, p: Schedule) -> Self {
        let mut r = Self {
            vmax,
            p0,
            p,
            brake0: Threshold::new(0.0),
            brake: Threshold::new(0.0),
            either0: Threshold::new(0.0),
            either1: Threshold::new(0.0),
            either2: Threshold::new(0.0),
        };
        r.prepare(1);
        r
    }
}

impl FromConfig for Kkw {
    fn from_config(c: &Config) -> Self {
        Kkw::new(c.vmax, c.p0, c.p)
    }
}

impl RuleSet for Kkw {
    const LEADER: bool = true;

    #[inline(always)]
    fn vmax(&self) -> u32 {
        self.vmax
    }

    /// Synchronization is decided for every gap up to k vmax.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax.max((self.vmax * KKW_K100).div_ceil(100) + 1)
    }

    fn prepare(&mut self, t: u64) {
        let (p0, p) = (self.p0.at(t), self.p.at(t));
        self.brake0 = Threshold::new(p0);
        self.brake = Threshold::new(p);
        self.either0 = Threshold::new((p0 + KKW_PA1).min(1.0));
        self.either1 = Threshold::new((p + KKW_PA1).min(1.0));
        self.either2 = Threshold::new((p + KKW_PA2).min(1.0));
    }

    /// The probability of random deceleration of a moving vehicle.
    fn current_p(&self) -> f64 {
        self.brake.probability()
    }

    /// That of a stopped vehicle.
    fn current_p0(&self) -> f64 {
        self.brake0.probability()
    }

    /// Without a leader's speed (never called by the engine, which calls
    /// [`RuleSet::follow`]): a leader at the same speed.
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        self.follow(
            Follower {
                v,
                g,
                leader_v: v,
                ..Follower::default()
            },
            xi,
        )
        .0
    }

    #[inline(always)]
    fn follow(&self, me: Follower, xi: u32) -> (u32, u8) {
        let Follower { v, g, leader_v, .. } = me;
        // Deterministic part: synchronise within D(v) - d = k v. As 0/1
        // steps rather than branches, which the leader's speed makes
        // unpredictable; `down` implies v > leader_v >= 0, so no underflow.
        let sync = 100 * g <= KKW_K100 * v;
        let up = u32::from(!sync | (leader_v > v));
        let down = u32::from(sync & (leader_v < v));
        let vc = v + up - down;
        let det = vc.min(g).min(self.vmax);
        // Stochastic part: one draw, eta = -1 below p_b, +1 below p_b + p_a,
        // the thresholds of the vehicle's speed chosen by masks.
        let brake = pick(v == 0, self.brake0, self.brake);
        let either = pick(
            v == 0,
            self.either0,
            pick(v < KKW_VP, self.either1, self.either2),
        );
        let slower = brake.hit(xi);
        let faster = either.hit(xi) & (slower ^ 1);
        let raised = (det + 1).min(g).min(self.vmax);
        let vn = det - (slower & u32::from(det > 0)) + (faster & (raised - det));
        (vn, 0)
    }
}

/// `a` if `c`, else `b`, by a mask rather than a branch.
#[inline(always)]
fn select(c: bool, a: u32, b: u32) -> u32 {
    b ^ ((a ^ b) & u32::from(c).wrapping_neg())
}

/// The threshold `a` if `c`, else `b`, without a branch (see [`select`]).
#[inline(always)]
fn pick(c: bool, a: Threshold, b: Threshold) -> Threshold {
    Threshold {
        below: select(c, a.below, b.below),
        always: (c & a.always) | (!c & b.always),
    }
}

/// The brake light's bit in the per-vehicle state of [`BrakeLight`].
pub const BRAKE_LIGHT: u8 = 1;

/// The brake-light (comfortable driving) model of Knospe, Santen,
/// Schadschneider and Schreckenberg (J. Phys. A 33, L477, 2000), on cells
/// of 1.5 m with vehicles 5 cells long. Each vehicle carries a brake light
/// b (state bit [`BRAKE_LIGHT`]). With the time headway t_h = g / v and
/// the interaction horizon t_s = min(v, h):
///
/// 0. p = p_b if the leader's light is on and t_h < t_s; else p_0 if
///    v = 0; else p_d.
/// 1. If (neither light is on) or t_h >= t_s: `v' = min(v + 1, vmax)`,
///    else `v' = v`.
/// 2. `v' = min(v', g_eff)` with the effective gap `g_eff = g + max(v_anti
///    - gap, 0)`, the leader's anticipated speed `v_anti = min(g_l, v_l)`
///    and the security gap `gap`; if `v' < v`, the light goes on.
/// 3. With probability p, `v' = max(v' - 1, 0)`, and if p = p_b the light
///    goes on.
///
/// The light is off unless rule 2 or 3 turns it on in the step. Because
/// of the anticipation a vehicle may move beyond its gap g (never beyond
/// its leader's rear: the leader moves at least v_anti - 1 cells), so the
/// checks that a vehicle moves at most its gap do not apply to it.
#[derive(Clone, Debug)]
pub struct BrakeLight {
    vmax: u32,
    h: u32,
    security: u32,
    pb: Threshold,
    p0: Threshold,
    pd: Threshold,
    /// The schedules of p_0 and p_d (`--p0-ramp`, `--p-ramp`), applied by
    /// [`RuleSet::prepare`].
    p0_schedule: Schedule,
    pd_schedule: Schedule,
}

impl BrakeLight {
    /// The brake-light rule set: interaction horizon `h` (steps), security
    /// gap `security` (cells), probabilities `pb`, `p0`, `pd`.
    pub fn new(vmax: u32, h: u32, security: u32, (pb, p0, pd): (f64, f64, f64)) -> Self {
        Self::scheduled(
            vmax,
            h,
            security,
            pb,
            Schedule::constant(p0),
            Schedule::constant(pd),
        )
    }

    /// As [`BrakeLight::new`] with schedules of p_0 and p_d.
    pub fn scheduled(
        vmax: u32,
        h: u32,
        security: u32,
        pb: f64,
        p0: Schedule,
        pd: Schedule,
    ) -> Self {
        let mut r = Self {
            vmax,
            h,
            security,
            pb: Threshold::new(pb),
            p0: Threshold::new(0.0),
            pd: Threshold::new(0.0),
            p0_schedule: p0,
            pd_schedule: pd,
        };
        r.prepare(1);
        r
    }

    /// The published parameters: vmax = 20, h = 6, security gap 7,
    /// p_b = 0.94, p_0 = 0.5, p_d = 0.1.
    pub fn published() -> Self {
        Self::new(20, 6, 7, (0.94, 0.5, 0.1))
    }
}

impl FromConfig for BrakeLight {
    /// p is p_d and p0 is p_0; p_b, h and the security gap are the
    /// configuration's own.
    fn from_config(c: &Config) -> Self {
        let e = &c.extra;
        BrakeLight::scheduled(c.vmax, e.horizon, e.security_gap, e.pb, c.p0, c.p)
    }
}

impl RuleSet for BrakeLight {
    const LEADER: bool = true;
    const STATEFUL: bool = true;

    #[inline(always)]
    fn vmax(&self) -> u32 {
        self.vmax
    }

    /// t_h < t_s compares the gap with v min(v, h), up to vmax h.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax.max(self.vmax * self.vmax.min(self.h) + 1)
    }

    fn prepare(&mut self, t: u64) {
        self.p0 = Threshold::new(self.p0_schedule.at(t));
        self.pd = Threshold::new(self.pd_schedule.at(t));
    }

    fn current_p(&self) -> f64 {
        self.pd.probability()
    }

    fn current_p0(&self) -> f64 {
        self.p0.probability()
    }

    /// Without a leader (never called by the engine, which calls
    /// [`RuleSet::follow`]): a leader standing with its light off.
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        self.follow(
            Follower {
                v,
                g,
                ..Follower::default()
            },
            xi,
        )
        .0
    }

    #[inline(always)]
    fn follow(&self, me: Follower, xi: u32) -> (u32, u8) {
        let Follower { v, g, .. } = me;
        // The rules with masks and selects rather than branches: the lights
        // and gaps of neighbours make every branch unpredictable.
        let lit = me.state & BRAKE_LIGHT != 0;
        let leader_lit = me.leader_state & BRAKE_LIGHT != 0;
        // t_h < t_s, that is g / v < min(v, h), only for a moving vehicle.
        let close = (v > 0) & (g < v * v.min(self.h));
        // Rule 0.
        let braking = leader_lit & close;
        let p = pick(braking, self.pb, pick(v == 0, self.p0, self.pd));
        // Rule 1.
        let accelerate = (!leader_lit & !lit) | !close;
        let mut vn = select(accelerate, (v + 1).min(self.vmax), v);
        // Rule 2, with the leader's anticipated speed.
        let anticipated = me.leader_g.min(me.leader_v);
        let effective = g + anticipated.saturating_sub(self.security);
        vn = vn.min(effective);
        let slowed = vn < v;
        // Rule 3.
        let hit = p.hit(xi);
        vn -= hit & u32::from(vn > 0);
        let light = slowed | ((hit == 1) & braking);
        (vn, u8::from(light) * BRAKE_LIGHT)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A draw that triggers every event of probability > 0.
    const HIT: u32 = 0;
    /// A draw that triggers only events of probability 1.
    const MISS: u32 = u32::MAX;

    fn c(p: f64) -> Schedule {
        Schedule::constant(p)
    }

    #[test]
    fn fi_jumps_to_the_gap_and_slows_only_at_vmax() {
        let r = Fi::new(5, c(0.5));
        assert_eq!(r.next_speed(0, 5, MISS), 5);
        assert_eq!(r.next_speed(0, 5, HIT), 4);
        assert_eq!(r.next_speed(4, 3, HIT), 3);
        assert_eq!(r.next_speed(5, 0, HIT), 0);
        // Below vmax there is no noise even when the draw would hit.
        assert_eq!(r.next_speed(1, 4, HIT), 4);
        let det = Fi::new(5, c(0.0));
        assert_eq!(det.next_speed(0, 5, HIT), 5);
    }

    #[test]
    fn t2_starts_only_with_two_free_cells_and_never_accelerates() {
        let r = T2::new(1);
        assert_eq!(r.next_speed(0, 1, 0), 0);
        assert_eq!(r.next_speed(0, 2, 0), 1);
        assert_eq!(r.next_speed(1, 1, 0), 1);
        assert_eq!(r.next_speed(1, 0, 0), 0);
        assert_eq!(r.gap_cap(), 2);
        let r = T2::new(5);
        assert_eq!(r.next_speed(3, 5, 0), 3);
        assert_eq!(r.next_speed(3, 2, 0), 2);
        assert_eq!(r.next_speed(0, 5, 0), 1);
    }

    #[test]
    fn t2_modified_hesitates_at_gap_one_and_is_stca_elsewhere() {
        let r = T2Modified::new(5, 0.25, c(0.5));
        // Stopped with g = 1: stays if the draw is below p_s, starts otherwise.
        assert_eq!(r.next_speed(0, 1, HIT), 0);
        assert_eq!(r.next_speed(0, 1, MISS), 1);
        // A draw between p_s and p: starts at g = 1, but STCA noise elsewhere.
        let between = (0.4 * 4_294_967_296.0) as u32;
        assert_eq!(r.next_speed(0, 1, between), 1);
        assert_eq!(r.next_speed(0, 3, between), 0);
        assert_eq!(r.next_speed(2, 5, between), 2);
        assert_eq!(r.next_speed(2, 5, MISS), 3);
        assert_eq!(r.next_speed(5, 5, MISS), 5);
        assert_eq!(r.next_speed(4, 2, MISS), 2);
        // A moving vehicle with g = 1 is not hesitant.
        assert_eq!(r.next_speed(1, 1, MISS), 1);
        // With vmax = 1 the gap must still be told apart from 1.
        let r = T2Modified::new(1, 1.0, c(0.0));
        assert_eq!(r.gap_cap(), 2);
        assert_eq!(r.next_speed(0, 1, MISS), 0);
        assert_eq!(r.next_speed(0, 2, MISS), 1);
    }

    #[test]
    fn toca_accelerates_and_brakes_on_time_headway() {
        let r = Toca::new(5, 1.12, 0.9, 0.9);
        // v = 2: v H = 2.24. g = 3 > 2.24 lets it accelerate to 3, then
        // g = 3 < 3 H = 3.36 makes it brake back to 2 (both draws hit).
        assert_eq!(r.next_speed2(2, 3, HIT, HIT), 2);
        assert_eq!(r.next_speed2(2, 3, HIT, MISS), 3);
        assert_eq!(r.next_speed2(2, 3, MISS, MISS), 2);
        // g = 4 > 3.36: accelerated to 3 and no braking.
        assert_eq!(r.next_speed2(2, 4, HIT, HIT), 3);
        // g = 2 < 2.24: no acceleration, braking from 2 to 1.
        assert_eq!(r.next_speed2(2, 2, HIT, HIT), 1);
        assert_eq!(r.next_speed2(2, 2, HIT, MISS), 2);
        // Capped by the gap, then braked: 4 -> min(4, 1) = 1 -> 0.
        assert_eq!(r.next_speed2(4, 1, HIT, HIT), 0);
        // At vmax no acceleration; g = 6 >= 5 H = 5.6 means no braking.
        assert_eq!(r.next_speed2(5, 6, HIT, HIT), 5);
        assert_eq!(r.next_speed2(5, 5, HIT, HIT), 4);
        // A stopped vehicle: 0 H = 0 < g, so it may start, but then
        // g = 1 < 1 H brakes it again.
        assert_eq!(r.next_speed2(0, 1, HIT, MISS), 1);
        assert_eq!(r.next_speed2(0, 1, HIT, HIT), 0);
        assert_eq!(r.next_speed2(0, 2, HIT, HIT), 1);
        assert_eq!(r.next_speed2(0, 0, HIT, HIT), 0);
        // The engine's cap keeps every comparison exact: ceil(5 H) + 1 = 7.
        assert_eq!(r.gap_cap(), 7);
        assert!((r.h() - 1.12).abs() < 1.0 / H_SCALE);
    }

    #[test]
    fn toca_headway_comparisons_are_exact_at_integers() {
        // H = 1: g > v and g < v, with no rounding near equality.
        let r = Toca::new(5, 1.0, 0.5, 0.5);
        assert_eq!(r.next_speed2(3, 3, MISS, MISS), 3);
        assert_eq!(r.next_speed2(3, 4, MISS, MISS), 3);
        assert_eq!(r.next_speed2(3, 4, HIT, HIT), 4);
        assert_eq!(r.next_speed2(3, 3, HIT, HIT), 3);
    }

    #[test]
    fn bjh_waits_only_when_stopped_with_room() {
        let r = Bjh::new(5, 0.5, c(0.5));
        assert_eq!(r.next_speed2(0, 3, HIT, MISS), 0);
        assert_eq!(r.next_speed2(0, 3, MISS, MISS), 1);
        assert_eq!(r.next_speed2(0, 3, MISS, HIT), 0);
        // A moving vehicle ignores p_s: STCA.
        assert_eq!(r.next_speed2(2, 5, HIT, MISS), 3);
        assert_eq!(r.next_speed2(2, 5, HIT, HIT), 2);
        assert_eq!(r.next_speed2(4, 2, MISS, MISS), 2);
        assert_eq!(r.next_speed2(0, 0, MISS, MISS), 0);
    }

    #[test]
    fn tasep_steps_up_to_the_gap() {
        let r = Tasep::new(1);
        assert_eq!(r.next_speed(0, 3, 0), 1);
        assert_eq!(r.next_speed(1, 0, 0), 0);
        let r = Tasep::new(3);
        assert_eq!(r.next_speed(2, 9, 0), 3);
        assert_eq!(r.next_speed(2, 1, 0), 1);
    }

    #[test]
    fn emmerich_rank_table_and_noise() {
        let r = EmmerichRank::new(5, c(0.0));
        // g <= 4: min(v + 1, g).
        assert_eq!(r.next_speed(2, 4, MISS), 3);
        assert_eq!(r.next_speed(4, 2, MISS), 2);
        // 5 <= g <= 9: at most 4, even from vmax.
        assert_eq!(r.next_speed(5, 9, MISS), 4);
        assert_eq!(r.next_speed(3, 6, MISS), 4);
        assert_eq!(r.next_speed(1, 6, MISS), 2);
        // g = 10 and beyond: the accelerated speed.
        assert_eq!(r.next_speed(4, 10, MISS), 5);
        assert_eq!(r.next_speed(5, 10, MISS), 5);
        assert_eq!(r.gap_cap(), 10);
        let r = EmmerichRank::new(5, c(0.5));
        assert_eq!(r.next_speed(4, 10, HIT), 4);
        assert_eq!(r.next_speed(0, 0, HIT), 0);
        assert_eq!(EmmerichRank::table(7, 2), 2);
        // Beyond the table's vmax: never faster than the gap.
        let r = EmmerichRank::new(20, c(0.0));
        assert_eq!(r.next_speed(15, 10, MISS), 10);
        assert_eq!(r.next_speed(15, 12, MISS), 12);
        assert_eq!(r.next_speed(11, 20, MISS), 12);
    }

    #[test]
    fn hs_optimal_velocity_table_is_the_published_one() {
        let r = Hs::new(15, c(0.0));
        // (gap range, V) as published.
        let rows: [(u32, u32, u32); 16] = [
            (0, 1, 0),
            (2, 3, 1),
            (4, 5, 2),
            (6, 6, 3),
            (7, 7, 4),
            (8, 8, 5),
            (9, 9, 6),
            (10, 10, 7),
            (11, 11, 8),
            (12, 12, 9),
            (13, 13, 10),
            (14, 15, 11),
            (16, 18, 12),
            (19, 23, 13),
            (24, 36, 14),
            (37, 1000, 15),
        ];
        for (lo, hi, v) in rows {
            for g in [lo, hi] {
                assert_eq!(r.optimal_velocity(g), v, "g = {g}");
            }
        }
        assert_eq!(r.gap_cap(), 37);
        // vmax caps the table.
        assert_eq!(Hs::new(5, c(0.0)).optimal_velocity(20), 5);
    }

    #[test]
    fn hs_relaxes_by_floor_of_lambda_times_the_difference() {
        let r = Hs::new(15, c(0.0));
        // Free road: 0 + floor(15 * 10/13) = 11, 11 + floor(4 * 10/13) = 14,
        // then floor(10/13) = 0: 14 for ever.
        assert_eq!(r.next_speed(0, 100, MISS), 11);
        assert_eq!(r.next_speed(11, 100, MISS), 14);
        assert_eq!(r.next_speed(14, 100, MISS), 14);
        assert_eq!(r.next_speed(15, 100, MISS), 15);
        // Slowing down floors towards lower speeds: V(9) = 6,
        // 10 + floor(-4 * 10/13) = 10 - 4 = 6; V(12) = 9, 14 + floor(-50/13) = 10.
        assert_eq!(r.next_speed(10, 9, MISS), 6);
        assert_eq!(r.next_speed(14, 12, MISS), 10);
        // Small differences: V(2) = 1 from 0 stays 0; V(4) = 2 from 0 gives 1.
        assert_eq!(r.next_speed(0, 2, MISS), 0);
        assert_eq!(r.next_speed(0, 4, MISS), 1);
        // Never beyond the gap: 15 + floor(-150/13) = 3, capped at g = 0 and 2.
        assert_eq!(r.next_speed(15, 0, MISS), 0);
        assert_eq!(r.next_speed(15, 2, MISS), 2);
        // Noise: one less, never below zero.
        let r = Hs::new(15, c(0.5));
        assert_eq!(r.next_speed(11, 100, HIT), 13);
        assert_eq!(r.next_speed(0, 2, HIT), 0);
        assert_eq!(r.next_speed(0, 100, HIT), 10);
    }

    /// A draw at probability `q`: below every threshold above `q`.
    fn at(q: f64) -> u32 {
        (q * 4_294_967_296.0) as u32
    }

    fn kkw(v: u32, g: u32, leader_v: u32) -> Follower {
        Follower {
            v,
            g,
            leader_v,
            ..Follower::default()
        }
    }

    #[test]
    fn kkw_accelerates_outside_and_synchronises_inside_its_distance() {
        let r = Kkw::new(60, c(0.425), c(0.04));
        // v = 10: the synchronization distance is k v = 25.5 cells of gap.
        // g = 26 lies beyond it: accelerate whatever the leader does.
        assert_eq!(r.follow(kkw(10, 26, 0), MISS), (11, 0));
        // g = 25 lies within: towards the leader's speed by one.
        assert_eq!(r.follow(kkw(10, 25, 12), MISS), (11, 0));
        assert_eq!(r.follow(kkw(10, 25, 10), MISS), (10, 0));
        assert_eq!(r.follow(kkw(10, 25, 3), MISS), (9, 0));
        // Never beyond the safe speed g nor vmax.
        assert_eq!(r.follow(kkw(10, 3, 20), MISS), (3, 0));
        assert_eq!(r.follow(kkw(60, 500, 60), MISS), (60, 0));
        // Exact at the boundary: 100 g <= 255 v. v = 20: 51 in, 52 out.
        assert_eq!(r.follow(kkw(20, 51, 20), MISS), (20, 0));
        assert_eq!(r.follow(kkw(20, 52, 20), MISS), (21, 0));
        // A stopped vehicle with room is outside (0 < g), with none stays.
        assert_eq!(r.follow(kkw(0, 1, 0), MISS), (1, 0));
        assert_eq!(r.follow(kkw(0, 0, 9), MISS), (0, 0));
        assert_eq!(r.gap_cap(), 154);
    }

    #[test]
    fn kkw_noise_is_one_draw_over_brake_and_acceleration() {
        let r = Kkw::new(60, c(0.425), c(0.04));
        // Moving below v_p = 28: -1 below p = 0.04, +1 below 0.04 + 0.2.
        assert_eq!(r.follow(kkw(10, 26, 0), at(0.03)).0, 10);
        assert_eq!(r.follow(kkw(10, 26, 0), at(0.1)).0, 12);
        assert_eq!(r.follow(kkw(10, 26, 0), at(0.25)).0, 11);
        // From v_p on the acceleration probability is 0.052: 0.1 is past it.
        assert_eq!(r.follow(kkw(28, 100, 0), at(0.07)).0, 30);
        assert_eq!(r.follow(kkw(28, 100, 0), at(0.1)).0, 29);
        assert_eq!(r.follow(kkw(27, 100, 0), at(0.1)).0, 29);
        // +1 stays within the gap and vmax.
        assert_eq!(r.follow(kkw(10, 11, 20), at(0.1)).0, 11);
        assert_eq!(r.follow(kkw(60, 500, 60), at(0.1)).0, 60);
        // Stopped: -1 below p0 = 0.425 (from the deterministic 1 back to 0),
        // +1 below 0.625, nothing above; never below zero.
        assert_eq!(r.follow(kkw(0, 5, 0), at(0.3)).0, 0);
        assert_eq!(r.follow(kkw(0, 5, 0), at(0.5)).0, 2);
        assert_eq!(r.follow(kkw(0, 5, 0), at(0.7)).0, 1);
        assert_eq!(r.follow(kkw(0, 0, 0), HIT).0, 0);
        assert!((r.current_p() - 0.04).abs() < 1e-9);
        assert!((r.current_p0() - 0.425).abs() < 1e-9);
    }

    fn bl(
        v: u32,
        g: u32,
        state: u8,
        (leader_v, leader_g, leader_state): (u32, u32, u8),
    ) -> Follower {
        Follower {
            v,
            g,
            state,
            leader_v,
            leader_g,
            leader_state,
        }
    }

    #[test]
    fn brake_light_rules_zero_to_three() {
        let r = BrakeLight::published();
        let (off, on) = (0, BRAKE_LIGHT);
        // Free: accelerate by one; the noise p_d = 0.1 takes one back
        // without lighting up.
        let free = bl(10, 100, off, (20, 100, off));
        assert_eq!(r.follow(free, MISS), (11, off));
        assert_eq!(r.follow(free, at(0.05)), (10, off));
        assert_eq!(r.follow(free, at(0.5)), (11, off));
        // The leader brakes and t_h = 30 / 10 < t_s = min(10, 6): no
        // acceleration, and p = p_b = 0.94, whose slowdown lights up.
        let behind = bl(10, 30, off, (10, 30, on));
        assert_eq!(r.follow(behind, at(0.5)), (9, on));
        assert_eq!(r.follow(behind, MISS), (10, off));
        // Own light on, the leader's off, close: still no acceleration,
        // but p is p_d again and the light goes off.
        assert_eq!(r.follow(bl(10, 30, on, (10, 30, off)), at(0.5)), (10, off));
        // t_h >= t_s (g = 60 = 10 * 6): lights do not matter.
        assert_eq!(r.follow(bl(10, 60, on, (10, 60, on)), at(0.5)), (11, off));
        // t_s = min(v, h): at v = 3 the horizon is g < 9.
        assert_eq!(r.follow(bl(3, 8, off, (3, 8, on)), at(0.5)), (2, on));
        assert_eq!(r.follow(bl(3, 9, off, (3, 9, on)), at(0.5)), (4, off));
        // Stopped: never "close", so p = p_0 = 0.5, and the light stays off.
        let standing = bl(0, 3, off, (0, 0, on));
        assert_eq!(r.follow(standing, at(0.3)), (0, off));
        assert_eq!(r.follow(standing, at(0.7)), (1, off));
        assert_eq!(r.gap_cap(), 121);
    }

    #[test]
    fn brake_light_anticipates_the_leaders_next_move() {
        let r = BrakeLight::published();
        // Gap 5, leader at 12 with room 20: v_anti = 12, g_eff = 5 + 12 - 7
        // = 10, so the vehicle keeps 10 although its gap is 5.
        assert_eq!(r.follow(bl(10, 5, 0, (12, 20, 0)), MISS), (10, 0));
        // The leader's own gap limits its anticipated speed: v_anti =
        // min(3, 12) = 3 is below the security gap, g_eff = 5, and braking
        // from 10 to 5 lights up.
        assert_eq!(r.follow(bl(10, 5, 0, (12, 3, 0)), MISS), (5, BRAKE_LIGHT));
        // A standing leader (or the road's end) gives no extra room.
        assert_eq!(r.follow(bl(4, 2, 0, (0, 0, 0)), MISS), (2, BRAKE_LIGHT));
    }

    /// KKW's `follow` as first written, with branches: the reference the
    /// branch-free one must equal.
    fn kkw_branchy(r: &Kkw, me: Follower, xi: u32) -> u32 {
        let Follower { v, g, .. } = me;
        let sync = 100 * g <= KKW_K100 * v;
        let vc = if !sync || me.leader_v > v {
            v + 1
        } else if me.leader_v < v {
            v - 1
        } else {
            v
        };
        let det = vc.min(g).min(r.vmax);
        let (brake, either) = match v {
            0 => (r.brake0, r.either0),
            _ if v < KKW_VP => (r.brake, r.either1),
            _ => (r.brake, r.either2),
        };
        if brake.hit(xi) == 1 {
            det.saturating_sub(1)
        } else if either.hit(xi) == 1 {
            (det + 1).min(g).min(r.vmax)
        } else {
            det
        }
    }

    /// The brake-light model's `follow` as first written, with branches.
    fn brake_light_branchy(r: &BrakeLight, me: Follower, xi: u32) -> (u32, u8) {
        let Follower { v, g, .. } = me;
        let lit = me.state & BRAKE_LIGHT != 0;
        let leader_lit = me.leader_state & BRAKE_LIGHT != 0;
        let close = v > 0 && g < v * v.min(r.h);
        let braking = leader_lit && close;
        let p = if braking {
            r.pb
        } else if v == 0 {
            r.p0
        } else {
            r.pd
        };
        let mut vn = if (!leader_lit && !lit) || !close {
            (v + 1).min(r.vmax)
        } else {
            v
        };
        let anticipated = me.leader_g.min(me.leader_v);
        let effective = g + anticipated.saturating_sub(r.security);
        vn = vn.min(effective);
        let mut light = vn < v;
        if p.hit(xi) == 1 {
            vn = vn.saturating_sub(1);
            light |= braking;
        }
        (vn, if light { BRAKE_LIGHT } else { 0 })
    }

    /// Draws on both sides of every threshold of `thresholds`, and the ends.
    fn draws_around(thresholds: &[Threshold]) -> Vec<u32> {
        let mut xi = vec![0, 1, u32::MAX];
        for t in thresholds {
            xi.extend([t.below.wrapping_sub(1), t.below, t.below.wrapping_add(1)]);
        }
        xi
    }

    #[test]
    fn kkw_follow_without_branches_equals_the_branches() {
        // Small vmax so that every speed, gap and leader's speed is tried,
        // the speeds around v_p too; p = 1 for the certain brake.
        for (vmax, p0, p) in [
            (40, 0.425, 0.04),
            (30, 0.0, 0.0),
            (30, 1.0, 1.0),
            (30, 0.9, 0.9),
        ] {
            let r = Kkw::new(vmax, c(p0), c(p));
            let xis = draws_around(&[r.brake0, r.brake, r.either0, r.either1, r.either2]);
            for v in 0..=vmax {
                for g in 0..=r.gap_cap() {
                    for leader_v in 0..=vmax {
                        for &xi in &xis {
                            let me = Follower {
                                v,
                                g,
                                leader_v,
                                ..Follower::default()
                            };
                            assert_eq!(
                                r.follow(me, xi),
                                (kkw_branchy(&r, me, xi), 0),
                                "{me:?} {xi} p0 {p0} p {p}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn brake_light_follow_without_branches_equals_the_branches() {
        for (vmax, h, security, probabilities) in [
            (12, 6, 7, (0.94, 0.5, 0.1)),
            (8, 3, 2, (1.0, 0.0, 1.0)),
            (6, 9, 0, (0.0, 1.0, 0.0)),
        ] {
            let r = BrakeLight::new(vmax, h, security, probabilities);
            let xis = draws_around(&[r.pb, r.p0, r.pd]);
            let cap = r.gap_cap();
            for v in 0..=vmax {
                for g in 0..=cap {
                    for leader_v in 0..=vmax {
                        for leader_g in (0..=cap).step_by(3) {
                            for (state, leader_state) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                                for &xi in &xis {
                                    let me = Follower {
                                        v,
                                        g,
                                        state,
                                        leader_v,
                                        leader_g,
                                        leader_state,
                                    };
                                    assert_eq!(
                                        r.follow(me, xi),
                                        brake_light_branchy(&r, me, xi),
                                        "{me:?} {xi}"
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}
