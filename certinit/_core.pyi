"""Type stubs of the native engine ``certinit._core`` (engine/src/python.rs; the Rust crate is engine/).

The two certifiers return frozen result objects (engine/src/python/results.rs): get-only attributes, numpy
arrays for the pose and the per-correspondence data, a one-line ``repr``; Python cannot construct them. The typed
public API over them is :func:`certinit.certify_relative_pose` and :func:`certinit.certify_camera_pose`. Every
other function is a building block used by the audit and by the tests (the tests use them only as the thing under
test, never as an oracle); they return arrays, tuples and scalars.

Units and frames: angles in radians. Relative pose: camera 2 has rotation ``R`` (= cam2_from_cam1.rotation) and
unit centre ``c`` in the camera-1 frame, v' ∝ R(X − c); cam2_from_cam1.translation = −R c. Camera pose: ``R`` is
cam_from_world's rotation and ``C`` the camera centre in world coordinates. Every function that runs an engine
search or cube test releases the GIL.
"""

from typing import Literal, Optional, final

from typing_extensions import disjoint_base

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]

__all__ = [
    "InputError", "Phase", "CoupledStats", "Witness", "Region", "SearchResult", "RelativePoseResult",
    "CameraPoseResult", "OutlierResult", "RelativePoseSettings", "CameraPoseSettings", "certify", "certify_outliers",
    "exact_errors", "fixed_rotation_optimum", "lp2_feasible", "lens_cuts", "hull_contains", "rotation_radius",
    "cube_feasible", "certify_camera_pose", "camera_pose_errors", "camera_cube_test", "camera_fixed_rotation_optimum",
    "__engine_version__",
]

__engine_version__: str
"""The engine crate's version (engine/Cargo.toml)."""

_EngineStatus = Literal[
    "unsolved", "optimal", "time_limit", "cube_limit", "resolution_limit", "inconsistent", "ambiguous",
    "numerical_error",
]

class InputError(ValueError):
    """Bad input to an engine entry point: an array's shape, a non-finite or out-of-range value, an unknown name.
    The typed wrappers (``certinit.certify_relative_pose``, ``certinit.certify_camera_pose``,
    ``certinit.camera_pose_errors``) re-raise it as :class:`certinit.InputError`."""

@final
class Phase:
    """Counts for one subdivision depth (a "phase" of the breadth-first search)."""

    @property
    def depth(self) -> int:
        """Subdivision depth (0: the initial cubes)."""
    @property
    def half_side_rad(self) -> float:
        """Half-side of the depth's angle-axis cubes, radians."""
    @property
    def tested(self) -> int:
        """Cubes tested at this depth."""
    @property
    def pruned_strip(self) -> int:
        """Cubes pruned by the paper's early-exit strip test."""
    @property
    def pruned_lp(self) -> int:
        """Cubes pruned by the 2-D LP."""
    @property
    def pruned_lazy(self) -> int:
        """Cubes pruned by the lazy stage of the cube test (engine ``PruneKind::Lazy``)."""
    @property
    def pruned_coupled(self) -> int:
        """Cubes the LP kept and the coupled first-order test pruned (docs/method.md §3.4)."""
    @property
    def survived(self) -> int:
        """Cubes the test did not prune (kept alive)."""
    @property
    def seconds(self) -> float:
        """Wall-clock time of the depth, seconds."""
    @property
    def examined_pruned(self) -> int:
        """Correspondences examined in pruned cubes, summed."""
    @property
    def examined_feasible(self) -> int:
        """Correspondences examined in surviving cubes, summed."""
    @property
    def split_untested(self) -> int:
        """Cubes kept and split without a test (coarse depths where the test pruned nothing; not in ``tested``)."""

@final
class CoupledStats:
    """The coupled first-order test's work in a relative-pose search's cube tests (docs/method.md §3.4), and its
    rare fallbacks. A fallback only keeps a cube the test could not decide; none is a soundness event."""

    @property
    def tests(self) -> int:
        """Coupled tests run (on cubes the zeroth-order LP kept)."""
    @property
    def pruned(self) -> int:
        """Cubes they pruned."""
    @property
    def pruned_by_prefix(self) -> int:
        """Of those, cubes pruned by the LP of the first correspondences alone (counted in ``pruned`` too)."""
    @property
    def shrink_tests(self) -> int:
        """Tests whose chart box was shrunk by the LP's own bound and solved again (Lemma 8′)."""
    @property
    def shrink_pruned(self) -> int:
        """Of those, tests that then pruned."""
    @property
    def box_unproven(self) -> int:
        """Tests that kept the cube because no chart box could be proven to hold the feasible set."""
    @property
    def box_fallbacks(self) -> int:
        """Box sides the clipping cuts alone could not prove; every cut was then used."""
    @property
    def unverified_certificates(self) -> int:
        """Infeasibility certificates the exact check rejected (the cube was kept)."""
    @property
    def zeroth_order_fallbacks(self) -> int:
        """Correspondences whose first-order rows failed their check and used their zeroth-order cuts."""
    @property
    def correspondences(self) -> int:
        """Correspondences whose first-order rows were tried (``zeroth_order_fallbacks`` of them fell back)."""

@final
class Witness:
    """A relative pose of exactly recomputed error ≤ the region level beyond a threshold of the returned one."""

    @property
    def R(self) -> _F64:
        """(3, 3) rotation of the witness pose (cam2_from_cam1)."""
    @property
    def c(self) -> _F64:
        """(3,) unit centre of camera 2 in the camera-1 frame."""
    @property
    def cost(self) -> float:
        """Exactly recomputed L∞ error of the witness, radians."""

@final
class Region:
    """The certified pose region of a relative-pose search (docs/method.md §8)."""

    @property
    def level(self) -> float:
        """L = k·UB, radians."""
    @property
    def rotation_extent(self) -> float:
        """Proven bound on the rotation angle to any pose of error ≤ L, radians."""
    @property
    def translation_extent(self) -> float:
        """Proven bound on the angle between centre directions, radians."""
    @property
    def pinned(self) -> bool:
        """Both extents within the thresholds they were searched against."""
    @property
    def witness(self) -> Optional[Witness]:
        """A pose of error ≤ L beyond a threshold (ambiguity), or None."""
    @property
    def rotation_achieved(self) -> Optional[float]:
        """The extent stage (``bound_extents``): the largest rotation angle, radians, from the returned pose of a
        pose found with exact error ≤ L; None when the stage did not run."""
    @property
    def translation_achieved(self) -> Optional[float]:
        """The same for the baseline direction (radians)."""
    @property
    def rotation_pose(self) -> Optional[Witness]:
        """The pose that reaches ``rotation_achieved`` (exact error ≤ L), or None (the stage did not run, or only the
        returned pose itself was found)."""
    @property
    def translation_pose(self) -> Optional[Witness]:
        """The pose that reaches ``translation_achieved``, or None."""
    @property
    def rotation_capped(self) -> bool:
        """The achieved rotation angle reached ``rotation_extent_cap``: the region is at least that large."""
    @property
    def translation_capped(self) -> bool:
        """The same for ``translation_extent_cap``."""
    @property
    def extents_complete(self) -> Optional[bool]:
        """Every extent within its tolerance of the achieved one (10 %, or 0.25° / 1°) or capped; False when the
        budget ended the stage first; None when it did not run."""
    @property
    def extent_cubes(self) -> int:
        """Cubes the extent stage tested."""
    @property
    def extent_seconds(self) -> float:
        """Wall time of the extent stage, seconds."""

@disjoint_base
class SearchResult:
    """The fields both certifiers return (the shared branch-and-bound result); the base of
    :class:`RelativePoseResult` and :class:`CameraPoseResult`."""

    @property
    def R(self) -> _F64:
        """(3, 3) rotation of the returned pose: cam2_from_cam1 (relative pose) or cam_from_world (camera pose)."""
    @property
    def upper(self) -> float:
        """UB: the exact L∞ error of the returned pose, radians."""
    @property
    def lower(self) -> float:
        """Certified lower bound on the optimum, radians."""
    @property
    def status(self) -> _EngineStatus: ...
    @property
    def errors(self) -> _F64:
        """(N,) exact per-correspondence (per-point) errors of the returned pose, radians."""
    @property
    def phases(self) -> tuple[Phase, ...]:
        """One entry per subdivision depth reached."""
    @property
    def survivors(self) -> _F64:
        """(K, 4) live cubes at the end: angle-axis centre (rad) and half-side (rad)."""
    @property
    def initial_upper(self) -> float:
        """UB of the best starting candidate, radians."""
    @property
    def initial_seconds(self) -> float:
        """Time to the first upper bound, seconds."""
    @property
    def search_seconds(self) -> float:
        """Time of the branch-and-bound search, seconds."""
    @property
    def cubes_tested(self) -> int: ...
    @property
    def upper_improvements(self) -> int: ...
    @property
    def lower_from_bounding_pass(self) -> bool:
        """Cubes were left alive at the end and the lower bound is the bounding pass's over them."""

@final
class RelativePoseResult(SearchResult):
    """What :func:`certify` returns."""

    @property
    def c(self) -> _F64:
        """(3,) unit centre of camera 2 in the camera-1 frame."""
    @property
    def one_d_solves(self) -> int:
        """1-D LP solves in the cube tests (a cost counter)."""
    @property
    def coupled(self) -> CoupledStats:
        """The coupled test's work and fallbacks in the cube tests."""
    @property
    def coupled_by_depth(self) -> list[CoupledStats]:
        """The same per depth of the cubes tested (index = depth; ``coupled`` is their sum)."""
    @property
    def region(self) -> Optional[Region]:
        """None when the region stage was off or the pair was proven inconsistent."""
    @property
    def gap_reached(self) -> bool:
        """UB − LB met the gap tolerance: always for ``"optimal"``; for ``"ambiguous"`` unless the search stopped at
        its witness (``stop_if_ambiguous``); never at a limit or for ``"inconsistent"``."""

@final
class CameraPoseResult(SearchResult):
    """What :func:`certify_camera_pose` returns."""

    @property
    def C(self) -> _F64:
        """(3,) camera centre in world coordinates."""
    @property
    def undecided(self) -> int:
        """Cube tests the SOCP solver could not decide (kept alive)."""
    @property
    def socp_constraints(self) -> int:
        """Constraints the SOCP cube tests examined, summed (a cost counter)."""

_Mode = Literal["default", "paper"]

@final
class RelativePoseSettings:
    """Every setting of a relative-pose certificate (engine/src/relpose/settings.rs), frozen and checked:
    ``RelativePoseSettings()`` holds the engine's defaults, ``RelativePoseSettings(**settings)`` those settings
    instead (an :class:`InputError` names the first one out of its range, an unknown name or a wrong type).
    Radians where a name ends in ``_rad``, degrees in ``_deg``, seconds in ``_s``."""

    def __new__(
        cls,
        *,
        gap_tol: float = ...,
        gap_abs: float = ...,
        time_limit_s: float = ...,
        mode: _Mode = ...,
        max_cubes: Optional[int] = ...,
        max_alive_cubes: int = ...,
        max_error_rad: Optional[float] = ...,
        region_factor: float = ...,
        max_rotation_extent_deg: float = ...,
        max_translation_extent_deg: float = ...,
        stop_if_ambiguous: bool = ...,
        resolution_rad: Optional[float] = ...,
        bound_extents: bool = ...,
        rotation_extent_cap_deg: float = ...,
        translation_extent_cap_deg: float = ...,
        extent_time_limit_s: Optional[float] = ...,
        extent_max_cubes: Optional[int] = ...,
        max_outliers: Optional[int] = ...,
    ) -> RelativePoseSettings: ...
    def replace(
        self,
        *,
        gap_tol: float = ...,
        gap_abs: float = ...,
        time_limit_s: float = ...,
        mode: _Mode = ...,
        max_cubes: Optional[int] = ...,
        max_alive_cubes: int = ...,
        max_error_rad: Optional[float] = ...,
        region_factor: float = ...,
        max_rotation_extent_deg: float = ...,
        max_translation_extent_deg: float = ...,
        stop_if_ambiguous: bool = ...,
        resolution_rad: Optional[float] = ...,
        bound_extents: bool = ...,
        rotation_extent_cap_deg: float = ...,
        translation_extent_cap_deg: float = ...,
        extent_time_limit_s: Optional[float] = ...,
        extent_max_cubes: Optional[int] = ...,
        max_outliers: Optional[int] = ...,
    ) -> RelativePoseSettings:
        """A copy with the given settings changed; checked."""
    def as_dict(self) -> dict[str, object]:
        """Every setting by name, in the order of ``certinit.certify_relative_pose``'s keywords."""
    def above_max_error(self, upper_bound_rad: float) -> bool:
        """Is the upper bound (radians) above τ (``max_error_rad``)? False without τ, True for NaN: the one place
        that decides it (the engine: no extent stage above τ; the runner: no geometry written)."""
    @staticmethod
    def names() -> list[str]:
        """The names of the settings, in order."""
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    @property
    def gap_tol(self) -> float:
        """Relative gap: the search stops when UB − LB ≤ max(gap_abs, gap_tol·UB)."""
    @property
    def gap_abs(self) -> float:
        """Absolute gap, radians (1e-9; a COLMAP project's pairs use 1e-6, the runner's ``CertifySettings``)."""
    @property
    def time_limit_s(self) -> float:
        """Wall-clock limit of the whole certificate, seconds."""
    @property
    def mode(self) -> _Mode:
        """``"default"`` (certinit's bounds and order) or ``"paper"`` (Hartley & Kahl as published)."""
    @property
    def max_cubes(self) -> Optional[int]:
        """Budget of cube tests (None: unlimited)."""
    @property
    def max_alive_cubes(self) -> int:
        """Above this many live cubes the search goes deepest-first."""
    @property
    def max_error_rad(self) -> Optional[float]:
        """τ, radians: decide first whether any pose fits within τ (INCONSISTENT when none does); None: no test."""
    @property
    def region_factor(self) -> float:
        """k: the certified pose region at level L = k·UB (0: no region; else ≥ 1)."""
    @property
    def max_rotation_extent_deg(self) -> float:
        """Region threshold in rotation, degrees: a pose of error ≤ L farther than this is a witness."""
    @property
    def max_translation_extent_deg(self) -> float:
        """Region threshold in baseline direction, degrees."""
    @property
    def stop_if_ambiguous(self) -> bool:
        """End with AMBIGUOUS at the first witness, the gap not closed."""
    @property
    def resolution_rad(self) -> Optional[float]:
        """Smallest cube half-side, radians (None: 1e-11)."""
    @property
    def bound_extents(self) -> bool:
        """The extent stage (docs/method.md §8.6)."""
    @property
    def rotation_extent_cap_deg(self) -> float:
        """The extent stage's cap in rotation, degrees."""
    @property
    def translation_extent_cap_deg(self) -> float:
        """The extent stage's cap in baseline direction, degrees."""
    @property
    def extent_time_limit_s(self) -> Optional[float]:
        """The extent stage's time budget, seconds, within time_limit_s (None: the rest of it)."""
    @property
    def extent_max_cubes(self) -> Optional[int]:
        """The extent stage's cube budget (None: unlimited)."""
    @property
    def max_outliers(self) -> Optional[int]:
        """K: first find the largest set of correspondences some pose fits within τ (``max_error_rad``, required)
        among poses violating at most K (docs/method.md §10), then certify that set; None: no outlier search."""

def certify(
    rays1: _F64,
    rays2: _F64,
    initial_rotations: _F64,
    settings: RelativePoseSettings,
    threads: Optional[int] = None,
    ablation: Optional[dict[str, object]] = None,
) -> RelativePoseResult:
    """The relative-pose certificate under ``settings``. rays (N, 3) unit bearings; initial_rotations (K, 3, 3)
    candidate R; ``ablation``: the benchmark-only switches of the search's options, by name."""

@final
class OutlierResult:
    """What :func:`certify_outliers` returns (docs/method.md §10). Frames: ``R`` is the camera-2 rotation of
    cam2_from_cam1 and ``c`` the unit centre of camera 2 in the camera-1 frame (translation −R·c)."""

    @property
    def R(self) -> _F64:
        """(3, 3) rotation of the pose that fits the kept correspondences within τ."""
    @property
    def c(self) -> _F64:
        """(3,) its unit centre (camera-1 frame)."""
    @property
    def errors(self) -> _F64:
        """(N,) exact errors of every correspondence at that pose, radians."""
    @property
    def kept(self) -> npt.NDArray[np.uint64]:
        """Indices (ascending) of the correspondences with exact error ≤ τ at the pose."""
    @property
    def removed(self) -> npt.NDArray[np.uint64]:
        """Indices (ascending) of the others."""
    @property
    def max_count_bound(self) -> int:
        """Proven: no pose fits more than this many correspondences within τ (= len(kept) when complete)."""
    @property
    def status(self) -> _EngineStatus:
        """``"optimal"`` (the count is proven maximal), ``"inconsistent"`` (no pose fits all but max_outliers), or
        the limit that ended the search (the bound holds)."""
    @property
    def bound_from_bounding_pass(self) -> bool:
        """The bound comes from the bounding pass over live cubes (a search ended by a limit)."""
    @property
    def cubes_tested(self) -> int: ...
    @property
    def initial_count(self) -> int:
        """Correspondences the start fitted within τ."""
    @property
    def initial_seconds(self) -> float:
        """Seconds of the start."""
    @property
    def seconds(self) -> float:
        """Seconds of the outlier search (start included, the kept set's certificate not)."""
    @property
    def kept_certificate(self) -> Optional[RelativePoseResult]:
        """The normal certificate of the kept correspondences (in the order of ``kept``); None when fewer than 5."""

def certify_outliers(
    rays1: _F64,
    rays2: _F64,
    initial_rotations: _F64,
    settings: RelativePoseSettings,
    threads: Optional[int] = None,
) -> OutlierResult:
    """The largest set of correspondences some pose fits within τ (``settings.max_error_rad``, required), among
    poses violating at most ``settings.max_outliers`` (None: any number), with its proven bound, then the normal
    certificate of that set (each within ``settings.time_limit_s``)."""

_Bound = Literal["first", "zeroth"]

@final
class CameraPoseSettings:
    """Every setting of a camera-pose certificate (engine/src/abspose/settings.rs), frozen and checked:
    ``CameraPoseSettings()`` holds the engine's defaults; an :class:`InputError` names the first setting out of its
    range, an unknown name or a wrong type."""

    def __new__(
        cls,
        *,
        gap_tol: float = ...,
        gap_abs: float = ...,
        time_limit_s: float = ...,
        bound: _Bound = ...,
        max_cubes: Optional[int] = ...,
    ) -> CameraPoseSettings: ...
    def replace(
        self,
        *,
        gap_tol: float = ...,
        gap_abs: float = ...,
        time_limit_s: float = ...,
        bound: _Bound = ...,
        max_cubes: Optional[int] = ...,
    ) -> CameraPoseSettings:
        """A copy with the given settings changed; checked."""
    def as_dict(self) -> dict[str, object]:
        """Every setting by name, in the order of ``certinit.certify_camera_pose``'s keywords."""
    @staticmethod
    def names() -> list[str]:
        """The names of the settings, in order."""
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    @property
    def gap_tol(self) -> float:
        """Relative gap: the search stops when UB − LB ≤ max(gap_abs, gap_tol·UB)."""
    @property
    def gap_abs(self) -> float:
        """Absolute gap, radians."""
    @property
    def time_limit_s(self) -> float:
        """Wall-clock limit of the search, seconds."""
    @property
    def bound(self) -> _Bound:
        """The cube test's relaxation: ``"first"`` (first-order, default) or ``"zeroth"``."""
    @property
    def max_cubes(self) -> Optional[int]:
        """Budget of cube tests (None: unlimited)."""

def certify_camera_pose(
    points3d: _F64,
    rays: _F64,
    initial_rotations: _F64,
    initial_centres: _F64,
    settings: CameraPoseSettings,
    threads: Optional[int] = None,
) -> CameraPoseResult:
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
