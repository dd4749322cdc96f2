"""`certinit report`'s worst pairs per status are ordered by what makes a pair of that status bad (docs/cli.md):
AMBIGUOUS by witness cost / UB (smallest first), INCONSISTENT by upper bound (largest first; their lower bound is
τ for all of them), limits by upper bound. Rows are written by hand: only the ordering is under test."""

from __future__ import annotations

import math

from certinit.runner.report import summarize

F = 1000.0  # px per radian at these rows' focal length


def row(pid: int, status: str, ub_px: float, **extra):
    base = {"pair_id": pid, "image_name1": f"a{pid}", "image_name2": f"b{pid}", "status": status,
            "upper_bound_rad": ub_px / F, "upper_bound_px": ub_px, "lower_bound_rad": 0.0, "lower_bound_px": 0.0,
            "gap_rad": ub_px / F, "gap_px": ub_px, "seconds": 0.1, "num_used": 20, "num_dropped": 0,
            "geometry_written": 0, "reason": "", "rotation_extent_deg": 180.0, "translation_extent_deg": 180.0,
            "witness_cost_rad": None}
    base.update(extra)
    return base


def worst(rows, status, n=10):
    return [r["pair_id"] for r in summarize(rows, worst=n)["worst_by_status"][status]]


def test_ambiguous_pairs_are_ranked_by_how_well_the_witness_fits():
    rows = [
        row(1, "AMBIGUOUS", 2.0, witness_cost_rad=2.9 / F),   # ratio 1.45
        row(2, "AMBIGUOUS", 2.0, witness_cost_rad=2.02 / F),  # 1.01: a far pose almost as good: the worst
        row(3, "AMBIGUOUS", 1.0, witness_cost_rad=1.2 / F),   # 1.2
        row(4, "AMBIGUOUS", 3.0),                             # no witness recorded: last
        row(5, "AMBIGUOUS", 3.0, witness_cost_rad=math.nan),  # not a number: last, never first
    ]
    order = worst(rows, "AMBIGUOUS")
    assert order[:3] == [2, 3, 1]
    assert set(order[3:]) == {4, 5}
    assert worst(rows, "AMBIGUOUS", n=1) == [2]


def test_inconsistent_pairs_are_ranked_by_upper_bound():
    tau = 4.0
    rows = [row(i, "INCONSISTENT", ub, lower_bound_px=tau, lower_bound_rad=tau / F)
            for i, ub in ((1, 6.2), (2, 34.0), (3, 4.1), (4, 11.7))]
    assert worst(rows, "INCONSISTENT") == [2, 4, 1, 3]


def test_optimal_pairs_are_ranked_by_their_region():
    rows = [row(1, "OPTIMAL", 1.0, rotation_extent_deg=0.5, translation_extent_deg=1.0),
            row(2, "OPTIMAL", 1.0, rotation_extent_deg=1.9, translation_extent_deg=2.0),
            row(3, "OPTIMAL", 1.0, rotation_extent_deg=0.2, translation_extent_deg=9.5)]  # 9.5 / 5 = 1.9
    assert worst(rows, "OPTIMAL")[0] in (2, 3) and worst(rows, "OPTIMAL")[-1] == 1
