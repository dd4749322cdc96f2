"""Type stubs of the native engine ``certinit._core`` (engine/src/python.rs; the Rust crate is engine/).

The two certifiers return plain dicts, typed here as TypedDicts so that a renamed key fails in mypy, not at run
time; the typed public API over them is :func:`certinit.certify_relative_pose` and
:func:`certinit.certify_camera_pose`. Every other function is a building block used by the audit and by the
tests (the tests use them only as the thing under test, never as an oracle).

Units and frames: angles in radians. Relative pose: camera 2 has rotation ``R`` (= cam2_from_cam1.rotation) and
unit centre ``c`` in the camera-1 frame, v' ∝ R(X − c); cam2_from_cam1.translation = −R c. Camera pose: ``R`` is
cam_from_world's rotation and ``C`` the camera centre in world coordinates. Every function that runs an engine
search or cube test releases the GIL.
"""

from typing import Literal, Optional, TypedDict

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]

EngineStatus = Literal[
    "unsolved", "optimal", "time_limit", "cube_limit", "resolution_limit", "inconsistent", "ambiguous",
    "numerical_error",
]

class PhaseDict(TypedDict):
    depth: int
    half_side_rad: float
    tested: int
    pruned_strip: int
    pruned_lp: int
    pruned_lazy: int
    pruned_coupled: int
    survived: int
    seconds: float
    examined_pruned: int
    examined_feasible: int

class WitnessDict(TypedDict):
    R: _F64
    """(3, 3) rotation of the witness pose (cam2_from_cam1)."""
    c: _F64
    """(3,) unit centre of camera 2 in the camera-1 frame."""
    cost: float
    """Exactly recomputed L∞ error of the witness, radians."""

class RegionDict(TypedDict):
    level: float
    """L = k·UB, radians."""
    rotation_extent: float
    """Proven bound on the rotation angle to any pose of error ≤ L, radians."""
    translation_extent: float
    """Proven bound on the angle between centre directions, radians."""
    pinned: bool
    witness: Optional[WitnessDict]

class SearchResultDict(TypedDict):
    """The fields both certifiers return (the shared branch-and-bound result)."""

    R: _F64
    """(3, 3) rotation of the returned pose: cam2_from_cam1 (relative pose) or cam_from_world (camera pose)."""
    upper: float
    """UB: the exact L∞ error of the returned pose, radians."""
    lower: float
    """Certified lower bound on the optimum, radians."""
    status: EngineStatus
    errors: _F64
    """(N,) exact per-correspondence (per-point) errors of the returned pose, radians."""
    phases: list[PhaseDict]
    survivors: _F64
    """(K, 4) live cubes at the end: angle-axis centre (rad) and half-side (rad)."""
    initial_upper: float
    initial_seconds: float
    search_seconds: float
    cubes_tested: int
    upper_improvements: int
    lower_from_bounding_pass: bool

class RelativePoseDict(SearchResultDict):
    c: _F64
    """(3,) unit centre of camera 2 in the camera-1 frame."""
    one_d_solves: int
    region: Optional[RegionDict]

class CameraPoseDict(SearchResultDict):
    C: _F64
    """(3,) camera centre in world coordinates."""
    undecided: int
    socp_constraints: int

def certify(
    rays1: _F64,
    rays2: _F64,
    initial_rotations: _F64,
    gap_rel: float,
    gap_abs: float,
    time_limit_s: float,
    max_cubes: int,
    max_alive: int,
    paper: bool,
    threads: Optional[int] = None,
    seed: int = ...,
    ablation: Optional[dict[str, object]] = None,
    consistency_level: Optional[float] = None,
    region_factor: float = 0.0,
    max_rotation_extent: float = 0.0349,
    max_translation_extent: float = 0.1745,
    stop_if_ambiguous: bool = False,
    min_half_side: float = 1e-11,
) -> RelativePoseDict:
    """The relative-pose search. rays (N, 3) unit bearings; initial_rotations (K, 3, 3) candidate R."""

def certify_camera_pose(
    points3d: _F64,
    rays: _F64,
    initial_rotations: _F64,
    initial_centres: _F64,
    gap_rel: float,
    gap_abs: float,
    time_limit_s: float,
    max_cubes: int,
    bound: Literal["first", "zeroth"],
    threads: Optional[int] = None,
) -> CameraPoseDict:
    """The camera-pose search. points3d (N, 3) world points; rays (N, 3) bearings in the camera frame."""

def camera_pose_errors(r: _F64, c: _F64, points3d: _F64, rays: _F64) -> _F64:
    """Exact per-point errors ∠(v_i, R(X_i − C)), radians."""

def camera_cube_test(
    centre: _F64, half_side: float, eps: float, points3d: _F64, rays: _F64,
    bound: Literal["first", "zeroth"] = "first",
) -> Literal["pruned", "feasible", "undecided"]:
    """One camera-pose cube test at level eps (radians); "pruned" is proven (checked Farkas certificate)."""

def camera_fixed_rotation_optimum(r: _F64, points3d: _F64, rays: _F64) -> tuple[float, _F64]:
    """Best centre for a fixed cam_from_world rotation: (exact cost in radians, C in world coordinates)."""

def exact_errors(r: _F64, c: _F64, rays1: _F64, rays2: _F64) -> _F64:
    """Exact per-correspondence L∞ errors (radians) of the pose (R, unit centre c)."""

def fixed_rotation_optimum(r: _F64, rays1: _F64, rays2: _F64, rel_tol: float = 1e-9) -> tuple[float, float, _F64, bool]:
    """Optimum over centres at a fixed rotation: (lo, hi, c, lo_certified), radians."""

def lp2_feasible(a: _F64, b: _F64) -> tuple[bool, _F64]:
    """Feasibility of {p : A p + b ≥ 0} within the box [−1e6, 1e6]²: (feasible, point)."""

def lens_cuts(v: _F64, w: _F64, a: float, b: float) -> _F64:
    """Outer cut normals (K, 3) of the cone hull of cap(v, a) ∪ cap(w, b); (0, 3) when nothing is constrained."""

def hull_contains(v: _F64, w: _F64, t: _F64, a: float, b: float) -> bool:
    """Exact membership of t in the cone hull of cap(v, a) ∪ cap(w, b)."""

def rotation_radius(centre: _F64, half_side: float, points: _F64, point_dependent: bool = True) -> _F64:
    """Per-point bound on ∠(Rᵀp, R̄ᵀp) over the cube (angle-axis centre, half-side), radians."""

def cube_feasible(
    centre: _F64, half_side: float, eps: float, rays1: _F64, rays2: _F64, paper: bool = False,
) -> bool:
    """The relative-pose cube test; False = proven that no rotation of the cube reaches eps (radians)."""
