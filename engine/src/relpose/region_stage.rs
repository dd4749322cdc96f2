//! The search's region and consistency stages (docs/method.md §7–§8), as methods of `StagedSearch` called from
//! its after-batch hook: settling the survivors inside both thresholds, the witnesses looked for among them, the
//! decision of the region, the end of the consistency stage (the cube bookkeeping is in `region_cubes`).

use crate::bnb::queue::CubeQueue;
use crate::bnb::search::{gap_level, Control};
use crate::bnb::Status;
use crate::geometry::*;
use crate::relpose::cube_test::{Scratch, TestConfig};
use crate::relpose::region::Witness;
use crate::relpose::region::{self, Extents};
use crate::relpose::region_cubes::*;
use crate::relpose::search::{RegionResult, Stage};
use crate::relpose::staged::StagedSearch;
use rayon::prelude::*;

impl StagedSearch<'_> {
    /// Region stage (docs/method.md §8): survivors whose bounds are within both thresholds are settled (set aside:
    /// their inside needs no finer tiling for the decision); the others are returned to be subdivided, and
    /// witnesses of ambiguity are looked for among them (and, once per best pose, in translation at the best
    /// rotation).
    pub(crate) fn settle_region_survivors(
        &mut self,
        survivors: &[V3],
        survivor_bounds: &[Option<region::CubeBounds>],
        d: usize,
        half: f64,
    ) -> (Vec<V3>, Option<Witness>) {
        let (data, n) = (self.data, self.n);
        let (best_r, best_t, anchor) = (self.best_r, self.best_t, self.anchor);
        let spec = self.spec_of(self.ub);
        let mut witness: Option<Witness> = None;
        let mut unsettled: Vec<V3> = vec![];
        let mut far: Vec<(f64, V3, V3)> = vec![];
        let offset = angle(normalize(best_t), normalize(anchor));
        for (c, cb) in survivors.iter().zip(survivor_bounds.iter()) {
            match cb {
                Some(b) if b.rotation <= spec.max_rotation => match b.translation {
                    // Settled only at a resolution that leaves the reported extents informative (a cube's radius
                    // at most 1/8 of the rotation threshold), not merely within the thresholds.
                    region::CubeTranslation::Within(a)
                        if a <= spec.max_translation && b.radius <= SETTLE_RADIUS * spec.max_rotation =>
                    {
                        self.settled.push(Settled {
                            centre: *c,
                            depth: d,
                            half,
                            translation: a,
                            t_ref: best_t,
                        });
                    }
                    tr => {
                        let a = translation_bound(tr);
                        // Only a box reaching past the threshold can hold a translation witness.
                        if let (Some(corner), true) = (b.far_corner, a > spec.max_translation) {
                            far.push((a, *c, corner));
                        }
                        inherit(&mut self.inherited, d, a + offset);
                        unsettled.push(*c);
                    }
                },
                Some(b) => {
                    let a = translation_bound(b.translation);
                    inherit(&mut self.inherited, d, a + offset);
                    unsettled.push(*c);
                }
                None => {
                    inherit(&mut self.inherited, d, std::f64::consts::PI);
                    unsettled.push(*c);
                }
            }
        }
        if self.probed != Some(self.ub) {
            self.probed = Some(self.ub);
            witness = region::translation_witness(data, &best_r, best_t, &spec).or_else(|| {
                region::valley_witness(data, &best_r, best_t, &spec, &self.ordering.order, &mut self.scratch)
            });
        }
        let budget = (20_000 / n.max(1)).clamp(4, 64);
        if witness.is_none() && !unsettled.is_empty() {
            let fcfg = TestConfig {
                lazy_rounds: 0,
                ..self.cfg
            };
            witness = region::centre_witness(
                data,
                &unsettled,
                &best_r,
                best_t,
                &spec,
                &self.ordering.order,
                &fcfg,
                budget,
            );
        }
        if witness.is_none() && !far.is_empty() {
            far.sort_by(|a, b| b.0.total_cmp(&a.0));
            let order = &self.ordering.order;
            witness = far
                .par_iter()
                .take(budget / 2 + 1)
                .map_init(Scratch::new, |s, &(_, c, corner)| {
                    region::translation_witness_toward(data, &rotation_from_rotvec(c), corner, best_t, &spec, order, s)
                })
                .collect::<Vec<_>>()
                .into_iter()
                .flatten()
                .find(|w| region::is_far(w, &best_r, best_t, &spec));
        }
        (unsettled, witness)
    }

    /// After the region stage's batch (its cubes subdivided): decide the region when a witness was found, every
    /// cube is pruned or settled, or the live cubes are too many at the resolution the thresholds need; then the
    /// search goes on to the gap (or stops when ambiguous and `stop_if_ambiguous`).
    pub(crate) fn decide_region(
        &mut self,
        witness: Option<Witness>,
        queue: &mut CubeQueue,
        half: f64,
    ) -> Option<Control> {
        let spec = self.spec_of(self.ub);
        let (best_r, best_t, anchor) = (self.best_r, self.best_t, self.anchor);
        let live = |q: &CubeQueue, inherited: &[Option<f64>]| {
            live_extents(&q.live_cubes(), q.half0, inherited, anchor, &best_r, best_t)
        };
        let (ext, w) = if let Some(w) = witness {
            (live(queue, &self.inherited), Some(w))
        } else if queue.alive() == 0 {
            // Every cube pruned or settled: the region is the settled cubes.
            (
                Extents {
                    rotation: 0.0,
                    translation: 0.0,
                },
                None,
            )
        } else if queue.alive() > REGION_MAX_LIVE && 3f64.sqrt() * half <= SETTLE_RADIUS * spec.max_rotation {
            // Too wide to tile at the resolution the thresholds need, and no witness yet: undecided. (At coarser
            // cubes many live cubes are only the relaxation's slack, as in any search.)
            (live(queue, &self.inherited), None)
        } else {
            return None;
        };
        let ext = ext.max(settled_extents(&self.settled, &best_r, best_t));
        let pinned = w.is_none() && ext.rotation <= spec.max_rotation && ext.translation <= spec.max_translation;
        self.region_result = Some(RegionResult {
            level: spec.level,
            extents: ext,
            pinned,
            witness: w,
            extent: None,
        });
        self.region_ref = Some((best_r, best_t));
        restore_settled(queue, &mut self.settled);
        if !self.opts.stop_after_region {
            // Every cube outside was pruned at a level ≥ this one (≥ k × any later UB), with a witness or without:
            // the extent stage at this level, or a second region stage at a lower one, may start from here (also for
            // a pinned region: moved to the final pose it may not be).
            self.region_frontier = Some(queue.live_cubes());
        }
        self.stage = Stage::Optimise;
        if self.opts.stop_after_region {
            return Some(Control::Stop(if w.is_some() {
                Status::Ambiguous
            } else {
                Status::Optimal
            }));
        }
        (w.is_some() && self.opts.stop_if_ambiguous).then_some(Control::Stop(Status::Ambiguous))
    }

    /// Consistency stage: once the UB is at most τ the pair is consistent. The cubes pruned so far were pruned at
    /// τ: still valid at any lower level, but not at a region level above τ, where the search starts again.
    pub(crate) fn leave_consistency_if_reached(&mut self, queue: &mut CubeQueue) -> Option<Control> {
        let opts = self.opts;
        let tau = opts.consistency_level?;
        if self.ub > tau {
            return None;
        }
        let next = if self.region_on {
            self.spec_of(self.ub).level
        } else {
            gap_level(self.ub, opts.gap_rel, opts.gap_abs)
        };
        self.stage = if self.region_on { Stage::Region } else { Stage::Optimise };
        (next > tau).then(|| {
            *queue = CubeQueue::new(opts.initial_divisions, opts.min_half_side);
            Control::ResetLevels
        })
    }
}
