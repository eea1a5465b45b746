//! Rule sets: the boundary between the engine loop and a model.
//!
//! The engine ([`crate::Ring`]) owns the state, the random streams and the
//! loop; a [`RuleSet`] says only how one vehicle's speed changes. The engine
//! is generic over the rule set, so the rule is inlined into the vectorised
//! loop (no dynamic dispatch per vehicle).

use crate::catalogue::FromConfig;
use crate::model::Config;
use crate::params::Schedule;
use crate::rng::Threshold;

/// The order in which the engine updates the vehicles within one step. A
/// rule set fixes it at compile time ([`RuleSet::SCHEME`]), so the engine's
/// choice of loop costs nothing at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// Parallel (synchronous) update: every new speed from the previous
    /// configuration, then every vehicle moves. Vectorised and threaded.
    Parallel,
    /// Sequential update: one sweep upstream, starting from the vehicle with
    /// the largest gap (the first such in ring order; on an open road, the
    /// front vehicle); each vehicle sees its leader's position of this step,
    /// already updated (Emmerich-Rank).
    Sequential,
    /// Random-sequential update: N sub-steps, each picks one vehicle
    /// uniformly at random (with replacement), updates its speed and moves
    /// it at once (TASEP). On an open road N and the picks are those of the
    /// start of the step (see [`crate::Ring::set_open`]).
    RandomSequential,
}

impl Scheme {
    /// Lower-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Parallel => "parallel",
            Self::Sequential => "sequential",
            Self::RandomSequential => "random-sequential",
        }
    }
}

/// What a rule that looks at its leader ([`RuleSet::LEADER`]) knows of one
/// vehicle before a parallel step: its own speed, gap and state, and the
/// same of the vehicle ahead (all of `t - 1`). Gaps are capped at
/// [`RuleSet::gap_cap`]. Where the vehicle ahead is not a vehicle (the end
/// of an open road, a red light nearer than the leader) it stands:
/// speed 0, gap 0, state 0; past an open exit it is out of reach (the
/// capped gap) and also reads as standing. A lone vehicle on a ring is
/// its own leader: its speed is its own, but its leader's gap and state
/// read 0, so that a rule anticipating its leader's move does not count
/// the vehicle's own move twice (and drive round the ring past itself).
/// On an open road the front vehicle's gap, as a leader, reaches no
/// further than the road's end, also while the exit is open.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Follower {
    /// Own speed v(t - 1).
    pub v: u32,
    /// Own space gap g_s(t - 1), capped.
    pub g: u32,
    /// Own state bits of t - 1 (the brake light of the brake-light model).
    pub state: u8,
    /// The leader's speed v(t - 1).
    pub leader_v: u32,
    /// The leader's own space gap, capped.
    pub leader_g: u32,
    /// The leader's state bits.
    pub leader_state: u8,
}

/// A speed rule: how one vehicle's speed changes. The engine supplies the
/// gap and the random draws and performs the move.
pub trait RuleSet: Clone + Send + Sync {
    /// The update scheme the engine runs this rule under.
    const SCHEME: Scheme = Scheme::Parallel;

    /// Independent 32-bit draws per vehicle and step: 1 or 2. With 2 the
    /// engine calls [`RuleSet::next_speed2`] instead of
    /// [`RuleSet::next_speed`] (parallel scheme only).
    const DRAWS: usize = 1;

    /// Largest speed the rule produces.
    fn vmax(&self) -> u32;

    /// The value at which the engine caps the gap it passes to the rule:
    /// large enough that the rule cannot tell a longer gap from the cap.
    /// At least [`RuleSet::vmax`]; a small cap keeps the arithmetic narrow.
    #[inline(always)]
    fn gap_cap(&self) -> u32 {
        self.vmax()
    }

    /// Fixes the parameters for the update that produces step `t` (t >= 1).
    /// Called once per step, outside the per-vehicle loop.
    fn prepare(&mut self, t: u64);

    /// The new speed `v(t)` of a vehicle from its previous speed `v(t - 1)`,
    /// its space gap `g_s(t - 1)` (already capped at [`RuleSet::gap_cap`])
    /// and one uniform 32-bit draw `xi`. Must never exceed `g` (no
    /// collisions) nor [`RuleSet::vmax`].
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32;

    /// The slowdown probability p in force for the current step, as the
    /// rule applies it (the probability of its threshold, see
    /// [`crate::rng`]); 0 for a rule without p. What a recorder reports.
    fn current_p(&self) -> f64 {
        0.0
    }

    /// The slow-to-start probability p0 in force for the current step; a
    /// rule without a p0 of its own reports [`RuleSet::current_p`].
    fn current_p0(&self) -> f64 {
        self.current_p()
    }

    /// Whether the rule needs its leader's speed (and gap and state): then
    /// the parallel step calls [`RuleSet::follow`] from a scalar loop of its
    /// own instead of the vectorised kernel, with one draw per vehicle
    /// ([`RuleSet::DRAWS`] must be 1) taken from the same segment streams
    /// block by block, so threads and instruction sets still change
    /// nothing. A constant: every other rule compiles to the kernel alone.
    const LEADER: bool = false;

    /// Whether the per-vehicle state bits ([`crate::Ring::states`]) are part
    /// of the configuration, as the brake-light model's brake lights are:
    /// then [`crate::View::states`] shows them and recordings carry them.
    /// KKW keeps state bits it never sets, so false there.
    const STATEFUL: bool = false;

    /// The new speed and new state bits of a vehicle, from what it sees and
    /// one draw `xi`; called instead of [`RuleSet::next_speed`] when
    /// [`RuleSet::LEADER`] is set. Never above [`RuleSet::vmax`], nor above
    /// `me.g` unless the rule anticipates its leader's move (the brake-light
    /// model), and then never into the leader's rear after the leader's
    /// own move.
    #[inline(always)]
    fn follow(&self, me: Follower, xi: u32) -> (u32, u8) {
        (self.next_speed(me.v, me.g, xi), 0)
    }

    /// As [`RuleSet::next_speed`], with a second independent draw `xi2`;
    /// called instead of it when [`RuleSet::DRAWS`] is 2.
    #[inline(always)]
    fn next_speed2(&self, v: u32, g: u32, xi: u32, xi2: u32) -> u32 {
        let _ = xi2;
        self.next_speed(v, g, xi)
    }
}

/// A probability that may follow a [`Schedule`], with the threshold it
/// gives for the step being prepared: what a rule set keeps for each of
/// its scheduled probabilities (p, p0).
#[derive(Clone, Copy, Debug)]
pub struct Scheduled {
    schedule: Schedule,
    threshold: Threshold,
}

impl Scheduled {
    /// The probability following `schedule`, prepared for step 1.
    pub fn new(schedule: Schedule) -> Self {
        Self {
            schedule,
            threshold: Threshold::new(schedule.at(1)),
        }
    }

    /// Fixes the threshold for the update that produces step `t`
    /// ([`RuleSet::prepare`]).
    pub fn prepare(&mut self, t: u64) {
        self.threshold = Threshold::new(self.schedule.at(t));
    }

    /// The threshold in force.
    #[inline(always)]
    pub fn threshold(&self) -> Threshold {
        self.threshold
    }

    /// Whether draw `xi` triggers the event, as 0 or 1 without a branch.
    #[inline(always)]
    pub fn hit(&self, xi: u32) -> u32 {
        self.threshold.hit(xi)
    }

    /// The random slowdown of the STCA family: with this probability
    /// `max(0, a - 1)`, otherwise `a`; without a branch.
    #[inline(always)]
    pub fn slow_down(&self, a: u32, xi: u32) -> u32 {
        a - (self.hit(xi) & u32::from(a > 0))
    }

    /// The probability in force, as the rule applies it.
    pub fn current(&self) -> f64 {
        self.threshold.probability()
    }
}

/// The [`RuleSet`] methods that only read a rule set's fields: `vmax`,
/// its field `vmax: u32`; with `scheduled p`, `prepare` and `current_p` of
/// its one scheduled probability, the field `p: Scheduled`; with
/// `no noise`, a `prepare` that has nothing to do.
macro_rules! rule_accessors {
    (vmax, scheduled p) => {
        rule_accessors!(vmax);

        fn prepare(&mut self, t: u64) {
            self.p.prepare(t);
        }

        fn current_p(&self) -> f64 {
            self.p.current()
        }
    };
    (vmax, no noise) => {
        rule_accessors!(vmax);

        fn prepare(&mut self, _t: u64) {}
    };
    (vmax) => {
        #[inline(always)]
        fn vmax(&self) -> u32 {
            self.vmax
        }
    };
}
pub(crate) use rule_accessors;

/// The VDR-TCA rules R1-R3 (the engine performs R4), with the cruise-control
/// option. STCA is `p0 = p`, deterministic NaSch `p = p0 = 0`, Rule 184
/// `vmax = 1, p = 0`.
#[derive(Clone, Debug)]
pub struct Vdr {
    vmax: u32,
    cruise_control: bool,
    p0: Scheduled,
    p: Scheduled,
}

impl Vdr {
    /// The VDR rule set; `cruise_control` gives VDR-CC (STCA-CC when `p0 = p`).
    pub fn new(vmax: u32, p0: Schedule, p: Schedule, cruise_control: bool) -> Self {
        Self {
            vmax,
            cruise_control,
            p0: Scheduled::new(p0),
            p: Scheduled::new(p),
        }
    }
}

impl FromConfig for Vdr {
    fn from_config(c: &Config) -> Self {
        c.rule()
    }
}

impl RuleSet for Vdr {
    #[inline(always)]
    fn vmax(&self) -> u32 {
        self.vmax
    }

    fn prepare(&mut self, t: u64) {
        self.p0.prepare(t);
        self.p.prepare(t);
    }

    fn current_p(&self) -> f64 {
        self.p.current()
    }

    fn current_p0(&self) -> f64 {
        self.p0.current()
    }

    #[inline(always)]
    fn next_speed(&self, v: u32, g: u32, xi: u32) -> u32 {
        // R1: the noise depends on whether the vehicle was standing. Chosen
        // with masks, not `if`: a select between two fields compiles to a
        // select between their addresses and a gather, which stalls the
        // vectorised loop.
        let (t0, t) = (self.p0.threshold(), self.p.threshold());
        let stopped = u32::from(v == 0).wrapping_neg();
        let below = t.below ^ ((t.below ^ t0.below) & stopped);
        let always_moving = u32::from(t.always);
        let always = always_moving ^ ((always_moving ^ u32::from(t0.always)) & stopped);
        // R2: accelerate, but never beyond the gap or vmax.
        let a = (v + 1).min(g).min(self.vmax);
        // R3: random slowdown, skipped under cruise control at full speed
        // with a free road ahead.
        let mut slow = u32::from(xi < below) | always;
        let cruising = self.cruise_control & (v == self.vmax) & (g >= self.vmax);
        slow &= u32::from(!cruising);
        a - (slow & u32::from(a > 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vdr(p0: f64, p: f64) -> Vdr {
        Vdr::new(5, Schedule::constant(p0), Schedule::constant(p), false)
    }

    #[test]
    fn cruise_control_skips_noise_only_at_full_speed_with_room() {
        let cc = Vdr::new(5, Schedule::constant(1.0), Schedule::constant(1.0), true);
        assert_eq!(cc.next_speed(5, 5, 0), 5);
        assert_eq!(cc.next_speed(5, 4, 0), 3);
        assert_eq!(cc.next_speed(4, 5, 0), 4);
    }

    #[test]
    fn noise_uses_p0_for_stopped_and_p_for_moving_vehicles() {
        let r = vdr(1.0, 0.0);
        assert_eq!(r.next_speed(0, 3, u32::MAX), 0);
        assert_eq!(r.next_speed(1, 3, 0), 2);
        let r = vdr(0.0, 1.0);
        assert_eq!(r.next_speed(0, 3, 0), 1);
        assert_eq!(r.next_speed(1, 3, u32::MAX), 1);
    }

    #[test]
    fn scheduled_slowdown_takes_one_and_never_goes_below_zero() {
        let certain = Scheduled::new(Schedule::constant(1.0));
        assert_eq!(certain.slow_down(3, u32::MAX), 2);
        assert_eq!(certain.slow_down(0, 0), 0);
        let never = Scheduled::new(Schedule::constant(0.0));
        assert_eq!(never.slow_down(3, 0), 3);
        let half = Scheduled::new(Schedule::constant(0.5));
        assert_eq!(half.slow_down(3, (1 << 31) - 1), 2);
        assert_eq!(half.slow_down(3, 1 << 31), 3);
        assert_eq!(half.current(), 0.5);
    }

    #[test]
    fn current_probabilities_follow_a_ramp() {
        let mut r = Vdr::new(
            5,
            Schedule::constant(0.0),
            Schedule::Ramp {
                from: 0.0,
                to: 1.0,
                start: 0,
                end: 100,
            },
            false,
        );
        r.prepare(50);
        assert!((r.current_p() - 0.5).abs() < 1e-9);
        r.prepare(100);
        assert_eq!(r.current_p(), 1.0);
        assert_eq!(r.current_p0(), 0.0);
    }
}
