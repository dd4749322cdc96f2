"""The certifiers' result objects (certinit._core, engine/src/python/results.rs): typed, frozen, get-only, and the
public certificates built from them carry the same values (and, unlike the engine's objects, pickle)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

import certinit
from certinit import _core
from certinit.inputs import check_rays
from certinit.relative_pose import ransac_relative_pose
from certinit.synthetic import camera_pose_problem, perspective_pair

FOCAL = 800.0


def _relative(p, init=None, **kw):
    init = np.zeros((0, 3, 3)) if init is None else np.ascontiguousarray(init)
    # the engine's settings without the extent stage, unless asked for
    args = dict(bound_extents=False, extent_time_limit_s=None, extent_max_cubes=None)
    args.update(kw)
    # the rays as certify_relative_pose hands them to the engine
    r1, r2 = check_rays("rays1", p.rays1, True), check_rays("rays2", p.rays2, True)
    return _core.certify(r1, r2, init, _core.RelativePoseSettings(**args), 1)


def _frozen(obj, name):
    with pytest.raises(AttributeError):
        setattr(obj, name, getattr(obj, name))


def test_relative_pose_result_is_typed_and_frozen():
    p = perspective_pair(60, motion="pure_rotation", seed=1, focal_px=FOCAL)
    out = _relative(p, stop_if_ambiguous=True)
    assert type(out) is _core.RelativePoseResult and isinstance(out, _core.SearchResult)
    assert out.status == "ambiguous"
    assert out.R.shape == (3, 3) and out.R.dtype == np.float64 and out.c.shape == (3,)
    assert out.errors.shape == (60,) and out.errors.max() == out.upper
    assert out.survivors.ndim == 2 and out.survivors.shape[1] == 4
    assert isinstance(out.phases, tuple) and all(type(ph) is _core.Phase for ph in out.phases)
    assert all(ph.tested >= ph.survived for ph in out.phases) and out.phases[0].depth == 0
    assert isinstance(out.cubes_tested, int) and isinstance(out.lower_from_bounding_pass, bool)
    region = out.region
    assert type(region) is _core.Region and region.witness is not None
    w = region.witness
    assert type(w) is _core.Witness and w.R.shape == (3, 3) and w.c.shape == (3,) and w.cost <= region.level
    for obj, name in ((out, "upper"), (out, "R"), (out, "c"), (out, "region"), (out.phases[0], "tested"),
                      (region, "level"), (w, "cost")):
        _frozen(obj, name)
    assert type(out.coupled) is _core.CoupledStats
    _frozen(out.coupled, "tests")
    for cls in (_core.RelativePoseResult, _core.CameraPoseResult, _core.Phase, _core.Region, _core.Witness,
                _core.CoupledStats):
        with pytest.raises(TypeError):
            cls()
    for obj in (out, out.phases[0], region, w, out.coupled):
        text = repr(obj)
        assert "\n" not in text and text.startswith(type(obj).__name__ + "(")
    assert "status='ambiguous'" in repr(out) and "region=Region(" in repr(out)


def test_certificate_carries_the_engine_result():
    p = perspective_pair(40, motion="sideways", seed=9, focal_px=FOCAL)
    start = ransac_relative_pose(p.rays1, p.rays2, 1e-2, refine=False)
    # the API's defaults: the region and the extent stage with its budgets
    out = _relative(p, np.asarray(start.rotation.matrix())[None], bound_extents=True, extent_time_limit_s=10.0,
                    extent_max_cubes=certinit.relative_pose.EXTENT_MAX_CUBES)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, initial_pose=start, threads=1)
    assert cert.upper_bound_rad == out.upper and cert.lower_bound_rad == out.lower
    assert cert.status.value == out.status and cert.stats.cubes_tested == out.cubes_tested
    assert cert.stats.one_d_solves == out.one_d_solves
    assert [ph.tested for ph in cert.stats.phases] == [ph.tested for ph in out.phases]
    assert cert.stats.coupled == certinit.CoupledTestStats.from_engine(out.coupled)
    # the coupled test ran on the cubes the LP kept at the fine depths, and its counts nest
    co = cert.stats.coupled
    assert co is not None and co.tests > 0
    assert sum(ph.pruned_coupled for ph in cert.stats.phases) <= co.pruned <= co.tests
    assert co.pruned_by_prefix <= co.pruned and co.shrink_pruned <= co.shrink_tests <= co.tests
    np.testing.assert_array_equal(cert.rotation, out.R)
    np.testing.assert_array_equal(cert.errors_rad, out.errors)
    assert out.region is not None and cert.region_level_rad == out.region.level
    # no region: None, and the certificate's region fields stay NaN
    off = _relative(p, region_factor=0.0)
    assert off.region is None


def test_camera_pose_result_is_typed_and_frozen():
    q = camera_pose_problem(30, seed=5)
    out = _core.certify_camera_pose(q.points3D, q.rays, np.zeros((0, 3, 3)), np.zeros((0, 3)),
                                    _core.CameraPoseSettings(), 1)
    assert type(out) is _core.CameraPoseResult and isinstance(out, _core.SearchResult)
    assert out.C.shape == (3,) and out.R.shape == (3, 3) and out.errors.shape == (30,)
    assert not hasattr(out, "one_d_solves") and not hasattr(out, "region")
    assert isinstance(out.undecided, int) and isinstance(out.socp_constraints, int)
    _frozen(out, "C")
    assert "\n" not in repr(out) and repr(out).startswith("CameraPoseResult(status=")
    cert = certinit.certify_camera_pose(q.points3D, q.rays, threads=1)
    assert cert.stats.one_d_solves == 0 and cert.undecided_cubes >= 0 and cert.stats.coupled is None


def _assert_same_certificate(a, b):
    """Field by field: arrays equal, poses equal as matrices, everything else ==."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        elif hasattr(x, "matrix"):  # pycolmap.Rigid3d
            np.testing.assert_array_equal(x.matrix(), y.matrix())
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):  # e.g. the refined pose: recursively
            _assert_same_certificate(x, y)
        elif isinstance(x, float) and math.isnan(x):
            assert math.isnan(y), f.name
        else:
            assert x == y, f.name


def test_certificates_pickle_round_trip():
    # the public certificates hold only numpy arrays, pycolmap poses and plain values, never a _core result object
    # (those are not picklable), so they cross process boundaries (multiprocessing, Dask) as they are
    p = perspective_pair(60, motion="pure_rotation", seed=1, focal_px=FOCAL)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, threads=1, max_error_rad=4 / FOCAL,
                                          stop_if_ambiguous=True)
    assert cert.status is certinit.CertificateStatus.AMBIGUOUS and cert.witness is not None
    back = pickle.loads(pickle.dumps(cert))
    _assert_same_certificate(cert, back)
    assert back.gap_rad == cert.gap_rad and back.upper_bound_px(FOCAL) == cert.upper_bound_px(FOCAL)
    q = camera_pose_problem(30, seed=5)
    cam = certinit.certify_camera_pose(q.points3D, q.rays, threads=1)
    _assert_same_certificate(cam, pickle.loads(pickle.dumps(cam)))


def test_engine_input_errors_are_typed_and_the_wrappers_reraise_them_as_certinit_input_errors():
    """The binding's bad-input errors are ``certinit._core.InputError`` (a ValueError), never a bare ValueError;
    the typed wrappers turn them into ``certinit.InputError`` with the engine's message."""
    import numpy as np
    import pycolmap
    import certinit
    from certinit import _core

    with pytest.raises(_core.InputError, match="shape"):
        _core.exact_errors(np.eye(3), np.zeros(2), np.zeros((4, 3)), np.zeros((4, 3)))
    assert issubclass(_core.InputError, ValueError)
    pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.eye(3)), np.zeros(3))
    with pytest.raises(certinit.InputError):
        certinit.camera_pose_errors(pose, np.ones((5, 3)), np.ones((6, 3)))
