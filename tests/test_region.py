"""The certified pose region, witnesses of ambiguity and proven inconsistency, against independent computations.

Rigorous facts used (values from tests/oracles.py, never from the engine):
* a pose found by a dense independent search whose exact cost (closed-form dual, checked against SLSQP
  triangulation in test_engine_oracles) is ≤ L is a pose of the region: it must lie within the reported extents;
* a witness is only a witness if the independent error function confirms its cost ≤ L and its distance;
* INCONSISTENT means no pose fits within τ: every pose of an independent dense search costs more than τ, and
  paper mode (the published bound and cuts, another pruning path) proves the same.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import oracles as O
from certinit.synthetic import perspective_pair
from scipy.spatial.transform import Rotation

certinit = pytest.importorskip("certinit")

FOCAL = 800.0
TAU = math.atan2(4.0, FOCAL)


def _certify(p, **kw):
    kw.setdefault("time_limit_s", 30.0)
    kw.setdefault("threads", 1)
    kw.setdefault("max_error_rad", TAU)
    return certinit.certify_relative_pose(p.rays1, p.rays2, **kw)


def _centre(cert):
    return O.pose_to_rc(cert.rotation, cert.translation)[1]


def _rot_deg(Ra, Rb):
    return math.degrees(Rotation.from_matrix(Ra.T @ Rb).magnitude())


def _ang_deg(a, b):
    return math.degrees(float(O.angle(O.unit(a), O.unit(b))))


def _check_region(p, cert, n_dirs, seed, reach_deg):
    """Independent search outward from the returned pose: along random rotation directions, bisection on the
    distance finds the farthest rotation whose dense fixed-rotation cost is ≤ L (a pose of the region); every such
    pose, and every sample on the way, must lie within the extents. Returns how many region poses were checked."""
    rng = np.random.default_rng(seed)
    R0, c0 = cert.rotation, _centre(cert)
    L = cert.region_level_rad
    found = 0

    def inside(R):
        nonlocal found
        f = O.fixed_rotation_dense(R, p.rays1, p.rays2, n_dirs=150, extra=[c0], fine=False)
        if f.value > L * (1 - 1e-9):
            return False
        found += 1
        assert _rot_deg(R0, R) <= cert.rotation_extent_deg * (1 + 1e-9), _rot_deg(R0, R)
        assert _ang_deg(f.c, c0) <= cert.translation_extent_deg * (1 + 1e-9), _ang_deg(f.c, c0)
        return True

    for _ in range(n_dirs):
        axis = O.unit(rng.normal(size=3))
        lo, hi = 0.0, math.radians(reach_deg)
        for _ in range(9):
            mid = 0.5 * (lo + hi)
            if inside(Rotation.from_rotvec(axis * mid).as_matrix() @ R0):
                lo = mid
            else:
                hi = mid
    return found


@pytest.mark.parametrize("motion,n,seed,fov", [("sideways", 60, 0, 60.0), ("forward", 50, 1, 60.0),
                                               ("sideways", 25, 2, 50.0), ("general", 40, 3, 70.0)])
def test_region_holds_every_pose_a_dense_search_finds_within_L(motion, n, seed, fov):
    p = perspective_pair(n, motion=motion, seed=seed, noise_px=0.5, focal_px=FOCAL, fov_deg=fov)
    cert = _certify(p)
    assert cert.status.name in ("OPTIMAL", "AMBIGUOUS")
    assert math.isfinite(cert.region_level_rad) and cert.region_level_rad >= 1.5 * cert.upper_bound_rad * (1 - 1e-12)
    reach = min(2.0 * cert.rotation_extent_deg, 12.0)
    found = _check_region(p, cert, 8, seed, reach)
    assert found > 0, "the dense search found no pose of the region: the test checked nothing"
    # The true pose, when it fits within L, lies inside (bounded-noise set membership).
    truth_cost = O.cost_dual(p.R, p.c / np.linalg.norm(p.c), p.rays1, p.rays2)
    if truth_cost <= cert.region_level_rad:
        assert _rot_deg(cert.rotation, p.R) <= cert.rotation_extent_deg
        assert _ang_deg(p.c, _centre(cert)) <= cert.translation_extent_deg


def test_well_posed_wide_pair_is_optimal_with_a_pinned_region():
    p = perspective_pair(120, motion="sideways", seed=5, noise_px=0.5, focal_px=FOCAL, fov_deg=60.0)
    cert = _certify(p, stop_if_ambiguous=True)
    assert cert.status.name == "OPTIMAL" and not cert.ambiguous and cert.region_pinned
    assert cert.rotation_extent_deg <= 2.0 and cert.translation_extent_deg <= 10.0
    assert _check_region(p, cert, 6, 5, 2 * cert.rotation_extent_deg) > 0


def _check_witness(p, cert):
    assert cert.ambiguous and cert.witness is not None
    Rw = np.asarray(cert.witness.rotation.matrix())
    cw = O.pose_to_rc(Rw, np.asarray(cert.witness.translation))[1]
    cost = O.cost_dual(Rw, cw, p.rays1, p.rays2)
    assert cost <= cert.region_level_rad * (1 + 1e-9)
    assert cost == pytest.approx(cert.witness_cost_rad, rel=1e-7, abs=1e-12)
    far_rot = _rot_deg(cert.rotation, Rw) > 2.0
    far_tr = _ang_deg(cw, _centre(cert)) > 10.0
    assert far_rot or far_tr
    # The region must contain its own witness.
    assert _rot_deg(cert.rotation, Rw) <= cert.rotation_extent_deg + 1e-9
    assert _ang_deg(cw, _centre(cert)) <= cert.translation_extent_deg + 1e-9
    return far_rot, far_tr


def test_pure_rotation_is_ambiguous_in_translation():
    p = perspective_pair(60, motion="pure_rotation", seed=1, noise_px=0.5, focal_px=FOCAL)
    cert = _certify(p, stop_if_ambiguous=True)
    assert cert.status.name == "AMBIGUOUS"
    _, far_tr = _check_witness(p, cert)
    assert far_tr
    assert not cert.gap_reached  # it stopped there
    # The API default optimises past the witness: AMBIGUOUS still, with its gap closed and its lower bound.
    full = _certify(p)
    assert full.status.name == "AMBIGUOUS" and full.ambiguous and full.gap_reached
    assert 0 < full.lower_bound_rad <= full.upper_bound_rad
    _check_witness(p, full)


@pytest.mark.parametrize("kind", ["narrow_field", "planar_scene"])
def test_degenerate_geometry_is_ambiguous_with_a_confirmed_witness(kind):
    if kind == "narrow_field":
        p = perspective_pair(30, motion="sideways", seed=1, noise_px=0.5, focal_px=FOCAL, fov_deg=20.0)
    else:
        p = perspective_pair(50, motion="planar", seed=1, noise_px=0.5, focal_px=FOCAL)
    cert = _certify(p, stop_if_ambiguous=True)
    assert cert.status.name == "AMBIGUOUS"
    _check_witness(p, cert)


def _two_motions(n, seed):
    """Half the correspondences from one rigid motion, half from another (30° apart in rotation)."""
    a = perspective_pair(n // 2, motion="sideways", seed=seed, noise_px=0.3, focal_px=FOCAL)
    b = perspective_pair(n - n // 2, motion="sideways", seed=seed + 100, noise_px=0.3, focal_px=FOCAL,
                         rotation_deg=30.0)
    return a, b, np.vstack([a.rays1, b.rays1]), np.vstack([a.rays2, b.rays2])


def test_two_rigid_motions_in_one_inlier_set_are_inconsistent():
    a, b, r1, r2 = _two_motions(30, 7)
    cert = certinit.certify_relative_pose(r1, r2, max_error_rad=TAU, time_limit_s=30.0, threads=1)
    assert cert.status.name == "INCONSISTENT"
    assert cert.lower_bound_rad >= TAU and cert.upper_bound_rad > TAU
    assert not math.isfinite(cert.region_level_rad)
    # The returned pose is a real one: its exact cost is the UB.
    assert O.cost_dual(cert.rotation, _centre(cert), r1, r2) == pytest.approx(cert.upper_bound_rad, rel=1e-9)
    # Independent: no pose of a dense search around both true motions and the returned pose fits within τ.
    centres = [Rotation.from_matrix(m).as_rotvec() for m in (a.R, b.R, cert.rotation)]
    best = O.global_dense_search(r1, r2, centres, radius=0.35, n_samples=30, n_dirs=200, polish=1)
    assert best.value > TAU
    # Paper mode (√3σ bound, lune cuts, no coupled test) proves the same.
    paper = certinit.certify_relative_pose(r1, r2, max_error_rad=TAU, time_limit_s=60.0, threads=1, mode="paper")
    assert paper.status.name == "INCONSISTENT" and paper.lower_bound_rad >= TAU


def test_consistency_level_decides_both_ways():
    p = perspective_pair(40, motion="sideways", seed=9, noise_px=0.5, focal_px=FOCAL)
    # τ below the optimum (0.2 px): proven INCONSISTENT; τ well above it (20 px): never called inconsistent
    cert = _certify(p, max_error_rad=math.atan2(0.2, FOCAL))
    assert cert.status.name == "INCONSISTENT" and cert.lower_bound_rad >= math.atan2(0.2, FOCAL)
    ok = _certify(p, max_error_rad=math.atan2(20.0, FOCAL))
    assert ok.status.name in ("OPTIMAL", "AMBIGUOUS") and ok.upper_bound_rad <= math.atan2(20.0, FOCAL)


def _former_curvature_bound(monkeypatch) -> None:
    """Every certificate of the test with the coupled test's former bound of its curvature term
    (``curvature_polarisation: "off"``, sound): the scenarios below were found with it. With the default's scaled
    polarisation (docs/method.md §3.4) sample_data's pair 4294967300 has its first region pinned already (1.72°), so
    no second region stage runs."""
    import functools

    import certinit.relative_pose as rp

    # certify_relative_pose and the runner's certify_correspondences both certify through certify_with_settings
    monkeypatch.setattr(rp, "certify_with_settings",
                        functools.partial(rp.certify_with_settings, _ablation={"curvature_polarisation": "off"}))


def test_region_is_bounded_again_at_the_final_upper_bound(monkeypatch):
    """sample_data's pair 4294967300 (133 inliers), with the former curvature bound (`_former_curvature_bound`): its
    consistency stage ends at a UB of 1.06 px, the gap stage then finds 1.0206 px and moves the best pose. The region
    bounded at 1.5 × 1.06 px and rebased to the final pose by the triangle inequality is 2.29° wide (not pinned down
    against 2°); bounded again around the final pose at 1.5 × the final UB it is pinned (docs/method.md §8.4).
    Checked against the independent dense search."""
    import os

    _former_curvature_bound(monkeypatch)
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import CertifySettings, certify_correspondences, pair_focal_px

    proj = read_project(os.path.join(os.path.dirname(__file__), "..", "sample_data", "database.db"))
    pc = pair_correspondences(proj, 4294967300, BearingCache(proj))
    cert = certify_correspondences(pc, CertifySettings(), focal_px=pair_focal_px(proj, pc.image_id1, pc.image_id2),
                                   threads=1)
    assert cert.status.name == "OPTIMAL" and cert.region_pinned and not cert.ambiguous
    assert cert.region_level_rad == pytest.approx(1.5 * cert.upper_bound_rad, rel=1e-12)
    assert cert.rotation_extent_deg <= 2.0 and cert.translation_extent_deg <= 10.0
    p = type("Pair", (), {"rays1": pc.rays1, "rays2": pc.rays2})
    assert _check_region(p, cert, 8, 0, min(2.0 * cert.rotation_extent_deg, 12.0)) > 0


def test_a_cube_limit_inside_the_second_region_stage_keeps_the_first_region(monkeypatch):
    """The same pair (with the same former curvature bound) under a cube budget that the first search fits in
    (~11 750 cubes here) but the second region stage does not (it needs ~2 200 more): the second stage stops at the
    limit, so the first search's bounds stand
    and its region, rebased to the final pose by the triangle inequality (level 1.5 × the UB of its time, 2.29°),
    is what the certificate reports — not pinned, checked against the independent dense search
    (docs/method.md §8.4: "at a limit, the first region is kept")."""
    import os

    _former_curvature_bound(monkeypatch)
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import CertifySettings, certify_correspondences, pair_focal_px

    proj = read_project(os.path.join(os.path.dirname(__file__), "..", "sample_data", "database.db"))
    pc = pair_correspondences(proj, 4294967300, BearingCache(proj))
    focal = pair_focal_px(proj, pc.image_id1, pc.image_id2)
    # the regions of §8.4 alone: the extent stage (§8.6) would tighten both after the search
    full = certify_correspondences(pc, CertifySettings(bound_extents=False), focal_px=focal, threads=1)
    cut = certify_correspondences(pc, CertifySettings(max_cubes=12_500, bound_extents=False), focal_px=focal,
                                  threads=1)
    assert full.stats.cubes_tested > 12_500
    # The first search completed: same status and bounds as without the budget.
    assert cut.status.name == "OPTIMAL" and not cut.ambiguous
    assert cut.upper_bound_rad == full.upper_bound_rad and cut.lower_bound_rad == full.lower_bound_rad
    # The first region: bounded at 1.5 × an earlier, larger UB, wider than the second stage's.
    assert cut.region_level_rad > 1.5 * cut.upper_bound_rad * (1 + 1e-9)
    assert cut.rotation_extent_deg > full.rotation_extent_deg and not cut.region_pinned
    p = type("Pair", (), {"rays1": pc.rays1, "rays2": pc.rays2})
    assert _check_region(p, cut, 8, 1, min(2.0 * cut.rotation_extent_deg, 12.0)) > 0


def test_a_witness_found_when_the_region_is_bounded_again_is_confirmed():
    """A planar scene (15 points): the first region, bounded at 1.5 × the UB of its time, is not pinned down and has
    no witness; the gap stage then lowers the UB, and the region bounded again around the final pose at 1.5 × the
    final UB (docs/method.md §8.4) finds a witness, so with `stop_if_ambiguous` the pair is AMBIGUOUS. The witness
    is checked by the independent error function, at a level of exactly 1.5 × the final UB."""
    from certinit.synthetic import make_problem

    p = make_problem("planar", 15, seed=0, focal_px=FOCAL, noise_px=0.5, fov_deg=60.0)
    cert = _certify(p, stop_if_ambiguous=True)
    assert cert.status.name == "AMBIGUOUS"
    assert cert.region_level_rad == pytest.approx(1.5 * cert.upper_bound_rad, rel=1e-12)
    _check_witness(p, cert)


@pytest.mark.parametrize("motion,n,seed,fov", [("sideways", 40, 7, 60.0), ("sideways", 20, 8, 20.0),
                                               ("forward", 15, 9, 40.0), ("sideways", 12, 5, 25.0)])
def test_extent_stage_holds_every_pose_a_dense_search_finds_and_meets_its_tolerance(motion, n, seed, fov):
    """The extent stage (docs/method.md §8.6): its proven extents hold every pose the dense search finds within L
    (narrow fields too, whose regions are long valleys), the achieved extents are below them, and where the stage
    completed without a cap the proven ones are within 10 % (or 0.25° / 1°) of the achieved ones. The last case is
    AMBIGUOUS with its witness found early, so the stage starts from the region's frontier at the witness and its
    extents are still not bounded at its cube budget: it goes on past the budget until they are."""
    p = perspective_pair(n, motion=motion, seed=seed, noise_px=0.5, focal_px=FOCAL, fov_deg=fov)
    cert = _certify(p, bound_extents=True)
    assert cert.status.name in ("OPTIMAL", "AMBIGUOUS")
    assert math.isfinite(cert.rotation_extent_achieved_deg) and math.isfinite(cert.translation_extent_achieved_deg)
    assert cert.rotation_extent_achieved_deg <= cert.rotation_extent_deg
    assert cert.translation_extent_achieved_deg <= cert.translation_extent_deg
    reach = min(1.5 * cert.rotation_extent_deg, 20.0)
    assert _check_region(p, cert, 8, seed, reach) > 0
    # The achieved extents are real: the poses that reach them cost ≤ L by the independent closed-form error, at
    # the stated distances.
    L = cert.region_level_rad
    for pose, achieved, dist in ((cert.rotation_extent_pose, cert.rotation_extent_achieved_deg,
                                  lambda R, c: _rot_deg(cert.rotation, R)),
                                 (cert.translation_extent_pose, cert.translation_extent_achieved_deg,
                                  lambda R, c: _ang_deg(c, _centre(cert)))):
        assert pose is not None, "the stage found no pose beyond the returned one"
        R = np.asarray(pose.rotation.matrix())
        c = O.pose_to_rc(R, np.asarray(pose.translation))[1]
        assert O.cost_dual(R, c / np.linalg.norm(c), p.rays1, p.rays2) <= L * (1 + 1e-9)
        assert dist(R, c) == pytest.approx(achieved, abs=1e-6)
    if cert.extents_complete and not cert.rotation_extent_capped:
        a = cert.rotation_extent_achieved_deg
        assert cert.rotation_extent_deg <= a + max(0.1 * a, 0.25) + 1e-7
    if cert.extents_complete and not cert.translation_extent_capped:
        a = cert.translation_extent_achieved_deg
        assert cert.translation_extent_deg <= a + max(0.1 * a, 1.0) + 1e-7
