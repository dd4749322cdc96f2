//! The per-cube tests of the staged search (docs/method.md §3–§4, §8): the zeroth-order cube test, the shorter
//! system first at coupled depths, the coupled test, the lazy exact-hull test and the reordered test of the cubes
//! everything else keeps, and what a kept cube reports (its upper-bound candidate, its region bounds).

use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::coupled::{self, CoupledOutcome, CoupledScratch};
use crate::relpose::cube_test::{test, Outcome, PrunedBy, Scratch, TestConfig};
use crate::relpose::region;
use crate::relpose::region_cubes::violated_first;
use crate::relpose::staged::{BatchCtx, CubeResult, StagedSearch};

impl StagedSearch<'_> {
    /// At coupled depths: the cube test and the coupled test on the first `coupled_early` correspondences of the
    /// order (docs/method.md §3.4, "A shorter system first"). The cube's result when either prunes; else the
    /// cube must get the whole tests, and the correspondences examined here are returned for its counters.
    fn shorter_system_first(
        &self,
        rbar: &M3,
        bound: &CubeRotationBound,
        eps: f64,
        base: &TestConfig,
        s: &mut Scratch,
        cs: &mut CoupledScratch,
    ) -> Result<CubeResult, u64> {
        let (data, order) = (self.data, &self.ordering.order);
        let early = self.opts.coupled_early;
        if early == 0 || early >= base.max_constraints.min(order.len()) {
            return Err(0);
        }
        let short = TestConfig {
            max_constraints: early,
            ..*base
        };
        let o = test(data, rbar, Some(bound), eps, order, &short, s);
        let pruned = match o {
            Outcome::Pruned { .. } => o,
            Outcome::Feasible { .. } => {
                let fine_short = TestConfig {
                    max_constraints: early,
                    // No box shrinking here: a cube this keeps gets the whole test, which shrinks (measured: the
                    // same cubes with and without it here, on the collinear and quarter families).
                    coupled_shrink: 0,
                    ..self.cfg_fine
                };
                let coupled_prunes = matches!(
                    self.coupled_on_system(rbar, bound, eps, &fine_short, s, cs),
                    CoupledOutcome::Pruned
                );
                if !coupled_prunes {
                    return Err(s.examined);
                }
                // Counted once per cube: here when it prunes, else by the whole system's coupled test.
                self.depth_usage.coupled.record(1, 1);
                Outcome::Pruned {
                    by: PrunedBy::Coupled,
                    killer: u32::MAX,
                }
            }
        };
        let od = s.one_d_solves;
        s.one_d_solves = 0;
        Ok((pruned, od, s.examined, None, None))
    }

    /// Above the coupled depths: the coupled test of the first `prefix_coupled_n` correspondences of the order on
    /// the zeroth-order system the cube test just built and kept (docs/method.md §3.4, "The prefix's coupled test
    /// above the coupled depths"): its box holds that system's epipoles, and the rows of a prefix relax the whole
    /// coupled LP. No box shrinking, no lazy rounds, no retest: at these depths a kept cube is split anyway, and
    /// the prefix's rows are what prunes there (the whole chain cost 40–80 µs a cube at π/64).
    fn prefix_coupled_prunes(
        &self,
        rbar: &M3,
        bound: &CubeRotationBound,
        eps: f64,
        s: &Scratch,
        cs: &mut CoupledScratch,
    ) -> bool {
        let cfg = TestConfig {
            max_constraints: self.opts.prefix_coupled_n,
            coupled_prefix: 0,
            coupled_shrink: 0,
            ..self.cfg_fine
        };
        let pruned = matches!(
            self.coupled_on_system(rbar, bound, eps, &cfg, s, cs),
            CoupledOutcome::Pruned
        );
        self.depth_usage.prefix_coupled.record(1, u64::from(pruned));
        pruned
    }

    /// The coupled test on the zeroth-order system the cube test just built and kept (its chart and every
    /// non-pivot cut: `Scratch::chart` and `lp.cons[4..]`); kept, with no candidate, when there is none.
    fn coupled_on_system(
        &self,
        rbar: &M3,
        bound: &CubeRotationBound,
        eps: f64,
        cfg: &TestConfig,
        s: &Scratch,
        cs: &mut CoupledScratch,
    ) -> CoupledOutcome {
        match &s.chart {
            Some(ch) if s.lp.cons.len() >= 4 => coupled::test_system(
                self.data,
                rbar,
                bound,
                eps,
                &self.ordering.order,
                cfg,
                ch,
                &s.lp.cons[4..],
                cs,
            ),
            _ => CoupledOutcome::Kept { s: None },
        }
    }

    /// The cube test of one cube at level `eps` (docs/method.md §3–§4, §8).
    pub(crate) fn test_cube(&self, c: V3, half: f64, eps: f64, s: &mut Scratch, cs: &mut CoupledScratch) -> CubeResult {
        let (data, opts) = (self.data, self.opts);
        let order = &self.ordering.order;
        let (cfg, cfg_fine, cfg_lazy) = (self.cfg, self.cfg_fine, self.cfg_lazy);
        let BatchCtx {
            coupled_half,
            shrink,
            in_region,
            retest,
            prefix_coupled_half,
        } = self.batch;
        let (best_r, best_t) = (self.best_r, self.best_t);
        let rbar = rotation_from_rotvec(c);
        let bound = CubeRotationBound::new(c, half, !opts.paper && opts.point_dependent);
        // Cheirality tips of non-pivot correspondences only prune at coarse levels (measured: +1–3 % cubes
        // without them at depth ≥ 7, at a third less work per correspondence).
        let coupled_depth = half <= coupled_half;
        // At coupled depths a kept cube gets the test again with more correspondences, then with lazy rounds: each
        // continues the last (`TestConfig::resume`: the same cuts in the same order, so the same outcome, none
        // built twice). The lazy test's cuts are `cfg_fine`'s, so below 1e-2 the first tests keep their lenses
        // for its rounds.
        let fine_kept = TestConfig {
            keep_lenses: true,
            ..cfg_fine
        };
        let base = match (half < 1e-2, coupled_depth) {
            (true, true) => &fine_kept,
            (true, false) => &cfg_fine,
            (false, _) => &cfg,
        };
        // Only this cube's own tests are continued.
        s.forget_resume();
        let mut early_ex = 0;
        if coupled_depth {
            match self.shorter_system_first(&rbar, &bound, eps, base, s, cs) {
                Ok(pruned) => return pruned,
                Err(examined) => early_ex = examined,
            }
        }
        let o = test(
            data,
            &rbar,
            Some(&bound),
            eps,
            order,
            &TestConfig { resume: true, ..*base },
            s,
        );
        // A continued test's `examined` already counts the shorter system's correspondences.
        if s.continued {
            early_ex = 0;
        }
        // Counters of the cube test itself (the candidate scoring below reuses the scratch).
        let (od, ex) = (s.one_d_solves, s.examined + early_ex);
        s.one_d_solves = 0;
        let mut cand = None;
        let mut bounds = None;
        let o = match o {
            Outcome::Feasible { .. } if half <= coupled_half => {
                // The cube test just built the zeroth-order system (its chart and cuts): reuse it.
                let cfg_coupled = TestConfig {
                    coupled_shrink: if shrink { cfg_fine.coupled_shrink } else { 0 },
                    ..cfg_fine
                };
                let (shrink_tests, shrink_pruned) = (cs.counters.shrink_tests, cs.counters.shrink_pruned);
                let outcome = self.coupled_on_system(&rbar, &bound, eps, &cfg_coupled, s, cs);
                // Shrinks are a small share of the coupled tests: `record` touches the shared counters only for them.
                let usage = &self.depth_usage;
                usage.shrink.record(
                    cs.counters.shrink_tests - shrink_tests,
                    cs.counters.shrink_pruned - shrink_pruned,
                );
                usage
                    .coupled
                    .record(1, u64::from(matches!(outcome, CoupledOutcome::Pruned)));
                match outcome {
                    CoupledOutcome::Pruned => Outcome::Pruned {
                        by: PrunedBy::Coupled,
                        killer: u32::MAX,
                    },
                    CoupledOutcome::Kept { s: sv } => {
                        // The polyhedral cuts leave a slack of order ε² per correspondence (relative: ε),
                        // which exceeds the gap tolerance for large errors; the lazy exact-hull cuts
                        // remove it. Only for the few cubes everything else keeps.
                        let lazy = test(
                            data,
                            &rbar,
                            Some(&bound),
                            eps,
                            order,
                            &TestConfig {
                                resume: true,
                                ..cfg_lazy
                            },
                            s,
                        );
                        if let Outcome::Pruned { by, killer } = lazy {
                            return (
                                Outcome::Pruned {
                                    by: if by == PrunedBy::Lp { PrunedBy::Lazy } else { by },
                                    killer,
                                },
                                od,
                                ex,
                                None,
                                None,
                            );
                        }
                        // Fixed-level stages reach rotations far from the best pose, and outliers make the gap
                        // stage's cubes far from it too: the correspondences that matter there need not be in the
                        // constraint prefix (sorted at the best pose). Those the LP's epipole violates at the centre
                        // go first in a second test. Every correspondence is checked for them: an even spread of 256
                        // (the region stages' until 2026-12-25) missed the ones that bound far rotations at large N
                        // (fountain pairs of N ≈ 2000: cubes of centre cost 1.3 L kept down to half-sides of 3e-6,
                        // 225 000 cubes where every one checked needs 23 000, docs/benchmarks.md).
                        if retest {
                            if let Outcome::Feasible { t, .. } = lazy {
                                usage.retest.record(1, 0);
                                if let Some(first) = violated_first(data, &rbar, t, eps, order) {
                                    if let Outcome::Pruned { killer, .. } =
                                        test(data, &rbar, Some(&bound), eps, &first, &cfg_lazy, s)
                                    {
                                        usage.retest.record(0, 1);
                                        return (
                                            Outcome::Pruned {
                                                by: PrunedBy::Lazy,
                                                killer,
                                            },
                                            od,
                                            ex,
                                            None,
                                            None,
                                        );
                                    }
                                }
                            }
                        }
                        if in_region {
                            bounds = Some(region::kept_cube_bounds(c, half, s, cs, &best_r, best_t));
                        }
                        // The coupled LP's most feasible rotation is a good upper-bound candidate.
                        // (Scored after the batch, a bounded number of them: the exact fixed-rotation optimum
                        // costs ~30 cube tests at N ≈ 1000, and flat valleys keep many cubes.)
                        cand = sv.map(|sv| add(c, scale(sv, half)));
                        o
                    }
                }
            }
            Outcome::Feasible { .. } if half <= prefix_coupled_half => {
                if self.prefix_coupled_prunes(&rbar, &bound, eps, s, cs) {
                    Outcome::Pruned {
                        by: PrunedBy::Coupled,
                        killer: u32::MAX,
                    }
                } else {
                    if in_region {
                        bounds = Some(region::kept_cube_bounds(c, half, s, cs, &best_r, best_t));
                    }
                    o
                }
            }
            o => {
                if in_region && matches!(o, Outcome::Feasible { .. }) {
                    bounds = Some(region::kept_cube_bounds(c, half, s, cs, &best_r, best_t));
                }
                o
            }
        };
        s.one_d_solves = 0;
        (o, od, ex, cand, bounds)
    }
}
