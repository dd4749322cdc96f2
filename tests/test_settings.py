"""One settings object for the relative pose, owned by the engine (``certinit._core.RelativePoseSettings``): every
layer reads its defaults from it, the engine checks every value, and "UB above τ" is decided by it alone."""

from __future__ import annotations

import inspect
import math

import pytest

import certinit
import certinit._core as _core
from certinit.relative_pose import DEFAULTS, relative_pose_settings
from certinit.runner.pair import PROJECT_GAP_ABS_RAD, CertifySettings


def test_the_defaults_are_the_engines_and_every_keyword_of_the_api_is_a_setting():
    s = _core.RelativePoseSettings()
    assert s == DEFAULTS and list(s.as_dict()) == list(_core.RelativePoseSettings.names())
    assert (s.gap_tol, s.gap_abs, s.time_limit_s, s.mode) == (0.01, 1e-9, 60.0, "default")
    assert (s.region_factor, s.max_rotation_extent_deg, s.max_translation_extent_deg) == (1.5, 2.0, 10.0)
    assert (s.bound_extents, s.extent_time_limit_s, s.extent_max_cubes) == (True, 10.0, 50_000)
    assert (s.stop_if_ambiguous, s.max_error_rad, s.resolution_rad, s.max_cubes) == (False, None, None, None)
    params = inspect.signature(certinit.certify_relative_pose).parameters
    for name, value in s.as_dict().items():
        assert params[name].default == value, name


def test_the_runner_and_the_cli_read_the_engines_defaults_but_the_projects_absolute_gap():
    from click.testing import CliRunner

    from certinit_cli.main import main as cli_main

    c = CertifySettings()
    engine = c.relative_pose_settings(1000.0)
    for name in ("gap_tol", "time_limit_s", "mode", "max_cubes", "region_factor", "max_rotation_extent_deg",
                 "max_translation_extent_deg", "stop_if_ambiguous", "bound_extents", "extent_time_limit_s",
                 "extent_max_cubes"):
        assert getattr(c, name) == getattr(DEFAULTS, name) == getattr(engine, name), name
    # a COLMAP project's pairs: float32 keypoints, 1e-6 rad; the engine's own default is for any bearings
    assert c.gap_abs == engine.gap_abs == PROJECT_GAP_ABS_RAD == 1e-6 and DEFAULTS.gap_abs == 1e-9
    # τ: pixels at the pair's focal length, converted once
    assert engine.max_error_rad == math.atan2(4.0, 1000.0) == c.max_error_rad(1000.0)
    assert CertifySettings(max_error_px=None).relative_pose_settings(1000.0).max_error_rad is None
    opts = {o.name: o for o in next(cmd for n, cmd in cli_main.commands.items() if n == "certify").params}
    assert opts["gap_abs"].default == c.gap_abs and opts["extent_max_cubes"].default == c.extent_max_cubes
    assert opts["region_factor"].default == DEFAULTS.region_factor
    assert opts["max_error_px"].default == c.max_error_px == 4.0
    assert "[default: 1.5; x>=1]" in " ".join(CliRunner().invoke(cli_main, ["certify", "--help"]).output.split())


@pytest.mark.parametrize("bad, name", [
    (dict(gap_tol=0.0, gap_abs=0.0), "gap_tol and gap_abs"),
    (dict(time_limit_s=0.0), "time_limit_s"),
    (dict(mode="fast"), "mode"),
    (dict(max_error_rad=2.0), "max_error_rad"),
    (dict(max_error_rad=math.nan), "max_error_rad"),
    (dict(region_factor=0.5), "region_factor"),
    (dict(max_rotation_extent_deg=0.0), "max_rotation_extent_deg"),
    (dict(translation_extent_cap_deg=200.0), "translation_extent_cap_deg"),
    (dict(resolution_rad=-1.0), "resolution_rad"),
    (dict(extent_time_limit_s=-1.0), "extent_time_limit_s"),
    (dict(extent_max_cubes=-1), "extent_max_cubes"),
    (dict(extent_max_cubes=1.5), "extent_max_cubes"),
    (dict(no_such_setting=1), "RelativePoseSettings has no setting"),
])
def test_the_engine_checks_every_setting_once_for_every_layer(bad, name):
    with pytest.raises(_core.InputError, match=f"^{name}"):
        _core.RelativePoseSettings(**bad)
    with pytest.raises(certinit.InputError, match=f"^{name}"):
        relative_pose_settings(**bad)
    with pytest.raises(_core.InputError, match=f"^{name}"):
        DEFAULTS.replace(**bad)
    if "no_such_setting" not in bad:
        with pytest.raises(certinit.InputError, match=f"^{name}"):
            certinit.certify_relative_pose([[0, 0, 1.0]] * 5, [[0, 0, 1.0]] * 5, **bad)


def test_settings_are_frozen_and_replace_gives_a_checked_copy():
    s = _core.RelativePoseSettings(max_error_rad=0.005)
    with pytest.raises(AttributeError):
        s.gap_tol = 0.5  # type: ignore[misc]
    t = s.replace(gap_tol=0.05)
    assert (t.gap_tol, t.max_error_rad, s.gap_tol) == (0.05, 0.005, 0.01) and t != s
    assert s == _core.RelativePoseSettings(max_error_rad=0.005) and hash(s) == hash(s.replace())
    assert "max_error_rad=0.005" in repr(s) and "\n" not in repr(s)
    # off: no region, no τ, no extent budgets
    off = _core.RelativePoseSettings(region_factor=0, extent_time_limit_s=None, extent_max_cubes=None)
    assert (off.region_factor, off.extent_time_limit_s, off.extent_max_cubes) == (0.0, None, None)


def test_ub_above_tau_is_decided_by_the_settings_alone():
    s = _core.RelativePoseSettings(max_error_rad=0.005)
    assert not s.above_max_error(0.005) and s.above_max_error(math.nextafter(0.005, 1.0))
    assert s.above_max_error(math.nan) and not DEFAULTS.above_max_error(1.0)
    # the certificate carries the decision, and the runner's write policy takes it from there
    from certinit.synthetic import perspective_pair

    p = perspective_pair(40, motion="sideways", seed=3, focal_px=800.0, noise_px=0.5)
    cert = certinit.certify_relative_pose(p.rays1, p.rays2, max_error_rad=1e-4, threads=1, bound_extents=False,
                                          refine=False)
    assert cert.consistency_level_rad == 1e-4
    assert cert.above_max_error == (cert.upper_bound_rad > 1e-4)
    assert cert.settings == relative_pose_settings(max_error_rad=1e-4, bound_extents=False).as_dict()


def test_certify_project_checks_its_settings_before_any_pair(tmp_path):
    from certinit.runner.project import certify_project

    with pytest.raises(certinit.InputError, match="region_factor"):
        certify_project(str(tmp_path / "missing.db"), settings=CertifySettings(region_factor=0.5))


def test_the_camera_pose_has_its_settings_object_too():
    s = _core.CameraPoseSettings()
    assert s.as_dict() == {"gap_tol": 0.01, "gap_abs": 1e-9, "time_limit_s": 60.0, "bound": "first", "max_cubes": None}
    params = inspect.signature(certinit.certify_camera_pose).parameters
    for name, value in s.as_dict().items():
        assert params[name].default == value, name
    for bad, name in ((dict(bound="second"), "bound must be"), (dict(gap_tol=0.0, gap_abs=0.0), "gap_tol"),
                      (dict(time_limit_s=-1.0), "time_limit_s")):
        with pytest.raises(_core.InputError, match=f"^{name}"):
            _core.CameraPoseSettings(**bad)
        with pytest.raises(certinit.InputError, match=f"^{name}"):
            certinit.certify_camera_pose([[0, 0, 1.0]] * 4, [[0, 0, 1.0]] * 4, **bad)
    assert s.replace(bound="zeroth").bound == "zeroth"
