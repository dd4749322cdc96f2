"""Reconstruction hook: a certified initial pair for incremental mapping, certified poses for global mapping.

Two entry points:

* :func:`choose_initial_pair` ranks candidate pairs of a COLMAP database by their certificates and returns
  the best one with its certified pose and the reason, plus every rejected candidate and why.
* :func:`reconstruct` runs pycolmap's incremental mapping seeded with that pair and pose (everything after
  the seed is COLMAP's own pipeline), or pycolmap's global mapping (GLOMAP) on a database whose two-view
  geometries hold certified poses.

Frames and units
----------------
* A pair is handled in COLMAP's stored order ``image_id1 < image_id2``; ``cam2_from_cam1`` maps points of
  camera 1's frame into camera 2's frame (``x2 = R x1 + t``), with a unit translation (the scale of a
  two-view pose is arbitrary).
* Angles of the certificate are in radians (``*_rad``); derived diagnostics for people are in degrees
  (``*_deg``); pixel values use the mean focal length of the two cameras (``tan(angle) * f``).
* ``forward_motion`` is ``|t_z|`` of the unit translation, the quantity COLMAP compares with
  ``init_max_forward_motion``.
* The triangulation angle of a correspondence is the angle at the midpoint-triangulated 3-D point between
  the two viewing rays; points at infinity or behind a camera count as 0 (conservative). Its median over
  the certified correspondences is compared with ``init_min_tri_angle``.
* ``rotation_extent_deg`` and ``translation_extent_deg`` are the certificate's proven extents of its certified
  pose region (docs/method.md §8): how far, in rotation angle and in baseline direction, any pose that fits within
  L = 1.5 × UB can be from the certified one; 180° (or more) means not bounded. The chooser ranks candidates by
  them, tightest first; stored certificates keep them. A certificate that ended at a limit before its region
  stage has only the rotations its search did not exclude (surviving cubes, angle-axis centres and half-sides in
  radians): ``max over cubes of angle(R(centre), R*) + sqrt(3) * half_side`` (the angle-axis map is 1-Lipschitz in
  the rotation angle, Hartley & Kahl 2009; :func:`certificate_rotation_region`), and no baseline-direction bound.
  ``rotation_volume`` is the survivors' total angle-axis volume (rad³).

Modules: this one is the mapping run (:func:`reconstruct`, :func:`seed_reconstruction`); the hook's candidates,
ranking and :func:`choose_initial_pair` are :mod:`certinit.reconstruct.initial_pair`'s, the triangulation angles,
rotation region and pose comparison :mod:`certinit.reconstruct.pair_geometry`'s; :mod:`certinit.reconstruct`
re-exports the public names of all three.

Logging goes to the ``certinit`` logger only; nothing here configures handlers.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Set, Tuple

from ..certificate import CertificateStatus
from ..colmap import writer as dbw
from ..colmap.reader import ColmapProject, ProjectError, check_database, image_ids_from_pair_id, read_project
from .initial_pair import InitialPairChoice, NoInitialPairError, choose_initial_pair
from .pair_geometry import pose_difference_deg, relative_pose_in_model
from ..colmap.pairs import resolve_image, select_pairs
from ..runner.pair import CertifySettings
from ..runner.project import certify_project

logger = logging.getLogger("certinit")

#: Files of a binary COLMAP model.
MODEL_FILES = ("cameras.bin", "images.bin", "points3D.bin", "rigs.bin", "frames.bin")


class ReconstructionError(ProjectError):
    """Seeding or mapping failed (e.g. the seed has no triangulated points)."""

    exit_code = 1


class ReconstructInputError(ProjectError, ValueError):
    """A bad argument of :func:`reconstruct` (unknown mode, missing image directory, ...)."""

    exit_code = 2


# --------------------------------------------------------------------------------------
# reconstruction
# --------------------------------------------------------------------------------------
@dataclass
class PoseSources:
    """Where the relative poses that global mapping starts from come from (counts of verified pairs)."""

    pairs: int  #: two-view geometries with at least ``min_num_matches`` inliers
    with_stored_pose: int  #: of these, pairs whose geometry stores cam2_from_cam1 (used as is)
    certified: int  #: of these, pairs whose stored geometry is the one certinit certified and wrote (still as written)
    without_pose: int  #: pairs global mapping decomposes itself (``decompose_relative_pose``)
    certified_pair_ids: List[int] = field(default_factory=list)
    #: pairs not certified by certinit, by the status of their certificate ("no certificate" when there is none)
    not_certified_by_status: Dict[str, int] = field(default_factory=dict)

    @property
    def colmap_own(self) -> int:
        """Pairs with a stored pose that is COLMAP's own (not one certinit wrote)."""
        return self.with_stored_pose - self.certified

    def describe(self) -> str:
        """``43 pairs: 0 certified by certinit, 43 COLMAP's own, 0 decomposed by COLMAP``."""
        return (f"{_count(self.pairs, 'pair')}: {self.certified} certified by certinit, {self.colmap_own} "
                f"COLMAP's own, {self.without_pose} decomposed by COLMAP")


def _count(n: int, noun: str) -> str:
    """``1 pair``, ``2 pairs``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


@dataclass
class ReconstructionResult:
    """Outcome of :func:`reconstruct`."""

    mapper: str  #: "incremental" | "global"
    init: str  #: "certified" | "colmap"
    reconstructions: Dict[int, Any]  #: pycolmap.Reconstruction by model index (as pycolmap returns them)
    num_images: int  #: images in the database
    choice: Optional[InitialPairChoice] = None  #: the certified initial pair (incremental + certified)
    seed_points3D: Optional[int] = None  #: points of the seed model before incremental mapping
    initial_pair_rotation_change_deg: Optional[float] = None  #: final model vs certificate, degrees
    initial_pair_translation_change_deg: Optional[float] = None  #: angle between unit translations, degrees
    pose_sources: Optional[PoseSources] = None  #: global mapping: where the relative poses came from
    database_used: str = ""  #: database actually mapped (a temporary copy for some global runs)
    timings: Dict[str, float] = field(default_factory=dict)  #: seconds per stage and "total"
    output_path: str = ""
    fallback_reason: Optional[str] = None  #: why COLMAP's own initialisation was used instead of a certified pair
    fallback_summary: Optional[str] = None  #: the same in one short clause (the summary line's)
    dropped: Optional[int] = None  #: ``drop="inconsistent"``: INCONSISTENT pairs left out (None: nothing dropped)

    @property
    def best(self):
        """The model with the most registered images (None if there is none)."""
        if not self.reconstructions:
            return None
        return max(self.reconstructions.values(), key=lambda r: r.num_reg_images())

    @property
    def num_registered(self) -> int:
        b = self.best
        return 0 if b is None else int(b.num_reg_images())

    @property
    def registered_image_ids(self) -> List[int]:
        b = self.best
        return [] if b is None else sorted(int(i) for i in b.reg_image_ids())

    def __repr__(self) -> str:
        return f"ReconstructionResult({self.summary()})"

    @property
    def initialisation(self) -> str:
        """The initialisation actually used, in words: the certified initial pair with its proven extents (and
        whether they are within the thresholds), COLMAP's own initialisation (after a fallback: why), or, for global
        mapping, whose relative poses were mapped."""
        if self.mapper == "incremental":
            if self.choice is not None:
                c = self.choice.pair
                ub = "?" if c.upper_bound_px is None else f"{c.upper_bound_px:.2f} px"
                return f"certified initial pair {self.choice.describe()}; UB {ub}, {c.status}"
            if self.fallback_reason is not None:
                return f"COLMAP's own initialisation: no certified initial pair ({self.fallback_summary})"
            return "COLMAP's own initialisation"
        p = self.pose_sources
        if self.init == "colmap" or p is None:
            return "COLMAP's own two-view geometries"
        if p.certified == 0:
            return "COLMAP's own two-view geometries: certinit certified none of them"
        return f"certified poses for {p.certified} of {_count(p.pairs, 'pair')}"

    def summary(self) -> str:
        parts = [f"{self.mapper} mapping ({self.initialisation}): {self.num_registered}/{self.num_images} images "
                 f"registered in {len(self.reconstructions)} model(s)"]
        b = self.best
        if b is not None:
            parts.append(f"{b.num_points3D()} points, mean reprojection error "
                         f"{b.compute_mean_reprojection_error():.3f} px")
        if self.initial_pair_rotation_change_deg is not None:
            parts.append(f"its pose moved {self.initial_pair_rotation_change_deg:.3f} deg (rotation), "
                         f"{self.initial_pair_translation_change_deg:.3f} deg (translation) in BA")
        if self.pose_sources is not None:
            parts.append(f"relative poses of {self.pose_sources.describe()}")
        if self.dropped is not None:
            parts.append(f"{_count(self.dropped, 'INCONSISTENT pair')} left out (--drop inconsistent, on a temporary "
                         "copy)")
        parts.append(f"{self.timings.get('total', 0.0):.1f} s")
        return "; ".join(parts)


def seed_reconstruction(database_path: str, options, image_id1: int, image_id2: int, cam2_from_cam1, *,
                        min_tri_angle_deg: Optional[float] = None):
    """Two-image seed model: register the pair with the given pose, triangulate, bundle-adjust, filter.

    ``cam2_from_cam1`` is in the given image order. Returns the pycolmap.Reconstruction (only the two
    registered images are kept)."""
    import pycolmap
    mopts = options.get_mapper()
    with pycolmap.Database.open(database_path) as db:
        cache = pycolmap.DatabaseCache.create(db, pycolmap.DatabaseCacheOptions(min_num_matches=15))
    rec = pycolmap.Reconstruction()
    mapper = pycolmap.IncrementalMapper(cache)
    mapper.begin_reconstruction(rec)
    # POSITIONAL ONLY: the binding's keyword names are wrong (pycolmap-4.2-notes §8)
    mapper.register_initial_image_pair(mopts, int(image_id1), int(image_id2), cam2_from_cam1)
    tri = options.get_triangulation()
    tri.min_angle = float(min_tri_angle_deg if min_tri_angle_deg is not None else mopts.init_min_tri_angle)
    for i in (image_id1, image_id2):
        mapper.triangulate_image(tri, int(i))
    mapper.adjust_global_bundle(mopts, options.get_global_bundle_adjustment())
    mapper.filter_points(mopts)
    mapper.end_reconstruction(False)
    return rec


def _global_pose_sources(database: str, min_num_matches: int) -> PoseSources:
    """Count the pairs global mapping uses by whose pose they store. A pair counts as certified only when its
    ``two_view_geometries`` row is one the certificate vouches for, still as it was then (its sha1): the geometry
    certinit wrote, or COLMAP's row kept as certified (``geometry_certified``, docs/database.md). A certificate whose
    pair kept COLMAP's row uncertified (AMBIGUOUS, INCONSISTENT, not pinned down, COLMAP's pose outside the region)
    leaves COLMAP's pose in the database."""
    import pycolmap
    certs, hashes = dbw.read_state(database)  # sqlite3, closed before pycolmap opens the file
    written = {pid for pid, c in certs.items() if (c.get("geometry_written") or c.get("geometry_certified"))
               and c.get("written_pose") != "demoted"  # a demoted row (certify --demote) is certified by no one
               and c.get("geometry_sha1")
               and hashes.get(pid) == c.get("geometry_sha1") and CertificateStatus.of(c.get("status")) is not None}
    n = with_pose = 0
    cert_ids = []
    others: Dict[str, int] = {}
    with pycolmap.Database.open(database) as db:
        ids, tvgs = db.read_two_view_geometries()
        for pid, g in zip(ids, tvgs):
            if len(g.inlier_matches) < min_num_matches or int(g.config) == dbw.DEGENERATE:
                continue  # DEGENERATE (COLMAP's, certify --demote, reconstruct --drop): not mapped
            n += 1
            if g.cam2_from_cam1 is not None:
                with_pose += 1
            if int(pid) in written and g.cam2_from_cam1 is not None:
                cert_ids.append(int(pid))
            else:
                st = certs[int(pid)].get("status") if int(pid) in certs else None
                key = str(st) if st else "no certificate"
                others[key] = others.get(key, 0) + 1
    return PoseSources(pairs=n, with_stored_pose=with_pose, certified=len(cert_ids), without_pose=n - with_pose,
                       certified_pair_ids=sorted(cert_ids), not_certified_by_status=others)


def reconstruct(database_path: str, image_path: str, output_path: str, *, options: Any = None,
                init: str = "certified", mapper: str = "incremental",
                init_pair: Optional[Tuple[Any, Any]] = None, choose_options: Optional[Dict[str, Any]] = None,
                settings: Optional[CertifySettings] = None, certify_missing: bool = True,
                write_certificates: bool = False, strict: bool = False,
                drop: Optional[str] = None) -> ReconstructionResult:
    """Reconstruct a COLMAP database with pycolmap, starting from certified geometry.

    Args:
        database_path: COLMAP database. Incremental mapping reads it only; see ``write_certificates``.
        image_path: image directory (COLMAP requires it to exist; it may be empty when colours are not
            extracted).
        output_path: models are written to ``output_path/<index>`` by pycolmap.
        options: ``pycolmap.IncrementalPipelineOptions`` (incremental) or ``GlobalPipelineOptions``
            (global); default options if None. Not modified.
        init: "certified": incremental mapping starts from :func:`choose_initial_pair`'s pair (the tightest
            certified region that passes COLMAP's criteria, within the extent thresholds or not) and certified
            pose, seeded through ``pycolmap.IncrementalMapper``; global mapping runs on certified two-view
            geometries. "colmap": COLMAP's own initialisation / the database's own geometries.
        mapper: "incremental" or "global".
        init_pair: (name or id, name or id) to force the initial pair (both modes of ``init``).
        choose_options: extra keyword arguments for :func:`choose_initial_pair`; by default its thresholds
            are taken from ``options.mapper`` (init_min_num_inliers, init_min_tri_angle,
            init_max_forward_motion).
        settings: engine settings for on-demand certification (incremental: the chooser's, default
            :data:`~certinit.reconstruct.initial_pair.CHOOSER_SETTINGS`, to the gap past a witness with the extent
            stage, so that every candidate has proven extents to be ranked by; global: default ``CertifySettings()``).
        certify_missing: certify what is missing on demand (in memory for the initial pair; on a temporary
            copy of the database for global mapping, unless ``write_certificates``).
        write_certificates: global mapping: certify missing pairs into ``database_path`` itself
            (as ``certinit certify`` would) instead of a temporary copy.
        drop: ``"inconsistent"``: map a temporary copy on which every pair whose stored certificate (current) is
            INCONSISTENT is stored as COLMAP's DEGENERATE, so the mapper leaves it out (``ReconstructionResult.dropped``
            counts them; global mapping first certifies the pairs without a certificate, on that copy). None
            (default): every verified pair is mapped. The user's database is never changed by it.
        strict: incremental, init "certified": raise :class:`NoInitialPairError` when no pair passes. By
            default the reconstruction falls back to COLMAP's own initialisation (``fallback_reason`` says why):
            a user never gets less than plain COLMAP.

    Returns:
        A :class:`ReconstructionResult`.
    """
    _check_modes(init, mapper)
    created = not os.path.exists(os.fspath(output_path))
    database_path, image_path, output_path = _checked_paths(database_path, image_path, output_path)
    t_all = time.perf_counter()
    try:
        project = read_project(database_path, check=False, with_keypoints=False)
        ids = _forced_pair_ids(project, init_pair)
        res = ReconstructionResult(mapper=mapper, init=init, reconstructions={}, num_images=len(project.images),
                                   database_used=database_path, output_path=output_path)
        if drop is not None and drop != "inconsistent":
            raise ReconstructInputError(f"drop must be None or 'inconsistent', got {drop!r}")
        if mapper == "incremental":
            _map_incremental(res, database_path, image_path, output_path, options, init=init, ids=ids,
                             choose_options=choose_options, settings=settings, certify_missing=certify_missing,
                             strict=strict, drop=drop)
        else:
            _map_global(res, project, database_path, image_path, output_path, options, init=init,
                        settings=settings, certify_missing=certify_missing, write_certificates=write_certificates,
                        drop=drop)
    except BaseException:
        # a run that fails (--strict without a passing pair, an unknown --init-pair image, Ctrl-C) leaves no empty
        # output directory of its own making behind
        if created and os.path.isdir(output_path) and not os.listdir(output_path):
            os.rmdir(output_path)
        raise
    res.timings["total"] = time.perf_counter() - t_all
    # the summary is the caller's to print (res.summary(); the command line prints it once, on stdout)
    return res


# --------------------------------------------------------------------------------------
# the steps of reconstruct(): arguments
# --------------------------------------------------------------------------------------
def _check_modes(init: str, mapper: str) -> None:
    if init not in ("certified", "colmap"):
        raise ReconstructInputError(f"init must be 'certified' or 'colmap', got {init!r}")
    if mapper not in ("incremental", "global"):
        raise ReconstructInputError(f"mapper must be 'incremental' or 'global', got {mapper!r}")


def _checked_paths(database_path: Any, image_path: Any, output_path: Any) -> Tuple[str, str, str]:
    """The three paths as ``str``, once the database is one the mappers can open, the image directory exists and
    the output directory has been created."""
    database_path, image_path, output_path = map(os.fspath, (database_path, image_path, output_path))
    # COLMAP's mappers open the database read-write (pycolmap), so a read-only file is bad input here
    check_database(database_path, for_writing=True)
    if not os.path.isdir(image_path):
        raise ReconstructInputError(f"{image_path}: image directory does not exist")
    os.makedirs(output_path, exist_ok=True)
    return database_path, image_path, output_path


def _forced_pair_ids(project: ColmapProject, init_pair: Optional[Tuple[Any, Any]]) -> Optional[Tuple[int, int]]:
    """The image ids of ``init_pair`` (names or ids), or None when no pair is forced."""
    if init_pair is None:
        return None
    ids = (resolve_image(project, init_pair[0], where="init pair"),
           resolve_image(project, init_pair[1], where="init pair"))
    if ids[0] == ids[1]:
        raise ReconstructInputError(f"init pair: {init_pair[0]!r} and {init_pair[1]!r} are the same image")
    return ids


# --------------------------------------------------------------------------------------
# the steps of reconstruct(): incremental mapping
# --------------------------------------------------------------------------------------
def _map_incremental(res: ReconstructionResult, database_path: str, image_path: str, output_path: str,
                     options: Any, *, init: str, ids: Optional[Tuple[int, int]],
                     choose_options: Optional[Dict[str, Any]], settings: Optional[CertifySettings],
                     certify_missing: bool, strict: bool, drop: Optional[str] = None) -> None:
    """pycolmap's incremental mapping from the certified initial pair (init "certified", when one passes) or from
    COLMAP's own initialisation; with ``drop``, on a temporary copy without the INCONSISTENT pairs."""
    opts = _incremental_options(options)
    choice = None
    if init == "certified":
        kw = _chooser_kwargs(opts, ids, choose_options, settings=settings, certify_missing=certify_missing)
        choice = _choose_or_fall_back(res, database_path, kw, strict=strict)
    tmp = tempfile.mkdtemp(prefix="certinit-drop-") if drop else None
    try:
        db = database_path
        if tmp is not None:
            db, res.dropped = _drop_inconsistent(database_path, database_path, tmp)
            res.database_used = "<temporary copy>"
        if choice is None:
            _map_with_colmap_init(res, db, image_path, output_path, opts, ids)
        else:
            _map_from_certified_seed(res, db, image_path, output_path, opts, choice)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _drop_inconsistent(db: str, database_path: str, tmp: str) -> Tuple[str, int]:
    """``db`` (a copy in ``tmp`` when it is the user's ``database_path``) with every pair whose current certificate
    is INCONSISTENT stored as DEGENERATE (the mappers leave such pairs out), and how many."""
    certs = dbw.current_certificates(database_path)  # the user's verdicts (a colmap-geometries copy has none)
    if db != database_path:
        certs.update(dbw.current_certificates(db))  # and those certified on the copy
    ids = sorted(pid for pid, c in certs.items()
                 if CertificateStatus.of(c.get("status")) is CertificateStatus.INCONSISTENT)
    if db == database_path:
        db = _temporary_copy(database_path, tmp)
    dbw.store_as_degenerate(db, ids)  # closed before pycolmap opens the copy (pycolmap-4.2-notes §2)
    logger.info("--drop inconsistent: %d INCONSISTENT pair(s) left out (stored as DEGENERATE on a temporary copy)",
                len(ids))
    return db, len(ids)


def _incremental_options(options: Any) -> Any:
    """A copy of ``options`` (default ``IncrementalPipelineOptions`` if None), so the caller's are not modified."""
    import pycolmap
    opts = options if options is not None else pycolmap.IncrementalPipelineOptions()
    return pycolmap.IncrementalPipelineOptions(opts.todict()) if hasattr(opts, "todict") else opts


def _chooser_kwargs(opts: Any, ids: Optional[Tuple[int, int]], choose_options: Optional[Dict[str, Any]], *,
                    settings: Optional[CertifySettings], certify_missing: bool) -> Dict[str, Any]:
    """Keyword arguments of :func:`choose_initial_pair`: the mapper's init thresholds, then ``choose_options``;
    a forced pair is the only candidate."""
    mo = opts.mapper
    kw: Dict[str, Any] = dict(
        min_inliers=int(mo.init_min_num_inliers), min_tri_angle_deg=float(mo.init_min_tri_angle),
        max_forward_motion=float(mo.init_max_forward_motion), certify_missing=certify_missing,
        settings=settings)
    kw.update(choose_options or {})
    if ids is not None:
        kw["pairs"] = [ids]
    return kw


def _choose_or_fall_back(res: ReconstructionResult, database_path: str, kw: Dict[str, Any], *,
                         strict: bool) -> Optional[InitialPairChoice]:
    """The certified initial pair, or None (``res.fallback_reason`` says why) unless ``strict``."""
    choice = None
    t = time.perf_counter()
    try:
        choice = choose_initial_pair(database_path, **kw)
    except NoInitialPairError as e:
        if strict:
            raise
        res.fallback_reason, res.fallback_summary = str(e), e.summary
        logger.warning("no certified initial pair (%s); falling back to COLMAP's own initialisation "
                       "(--strict refuses instead)", e)
    res.timings["choose"] = time.perf_counter() - t
    return choice


def _map_with_colmap_init(res: ReconstructionResult, database_path: str, image_path: str, output_path: str,
                          opts: Any, ids: Optional[Tuple[int, int]]) -> None:
    """pycolmap's incremental mapping from COLMAP's own initialisation (of the forced pair, if any)."""
    import pycolmap
    if ids is not None:
        opts.init_image_id1, opts.init_image_id2 = ids
    t = time.perf_counter()
    res.reconstructions = dict(pycolmap.incremental_mapping(database_path, image_path, output_path, opts))
    res.timings["mapping"] = time.perf_counter() - t


def _map_from_certified_seed(res: ReconstructionResult, database_path: str, image_path: str, output_path: str,
                             opts: Any, choice: InitialPairChoice) -> None:
    """Seed with the chosen pair and its certified pose, map incrementally from the seed, and record how far BA
    moved the pair's pose."""
    res.choice = choice
    seed = _certified_seed(res, database_path, opts, choice)
    _map_from_seed(res, seed, database_path, image_path, output_path, opts)
    c = choice.pair
    final = _final_relative_pose(res.reconstructions, c.image_id1, c.image_id2)
    if final is not None:
        rot, tr = pose_difference_deg(final, c.cam2_from_cam1)
        res.initial_pair_rotation_change_deg, res.initial_pair_translation_change_deg = rot, tr


def _certified_seed(res: ReconstructionResult, database_path: str, opts: Any, choice: InitialPairChoice) -> Any:
    """The two-image seed model of the chosen pair (:func:`seed_reconstruction`); raises
    :class:`ReconstructionError` when it has nothing triangulated."""
    mo = opts.mapper
    c = choice.pair
    t = time.perf_counter()
    min_tri = min(float(mo.init_min_tri_angle), choice.thresholds["min_tri_angle_deg"])
    seed = seed_reconstruction(database_path, opts, c.image_id1, c.image_id2, c.cam2_from_cam1,
                               min_tri_angle_deg=min_tri)
    res.seed_points3D = int(seed.num_points3D())
    res.timings["seed"] = time.perf_counter() - t
    logger.info("seed model: %s %s with %d points", c.name1, c.name2, res.seed_points3D)
    if seed.num_reg_images() < 2 or seed.num_points3D() == 0:
        raise ReconstructionError(f"{database_path}: the certified seed {c.name1} {c.name2} has "
                                  f"{seed.num_points3D()} triangulated points after bundle adjustment")
    return seed


def _map_from_seed(res: ReconstructionResult, seed: Any, database_path: str, image_path: str, output_path: str,
                   opts: Any) -> None:
    """pycolmap's incremental mapping continued from ``seed`` (written to a temporary directory), every model in
    ``output_path/<index>``."""
    import pycolmap
    seed_dir = tempfile.mkdtemp(prefix="certinit-seed-")
    before = set(os.listdir(output_path))
    try:
        seed.write(seed_dir)
        t = time.perf_counter()
        res.reconstructions = dict(pycolmap.incremental_mapping(database_path, image_path, output_path,
                                                                opts, input_path=seed_dir))
        res.timings["mapping"] = time.perf_counter() - t
    finally:
        shutil.rmtree(seed_dir, ignore_errors=True)
    _write_models_by_index(output_path, before, res.reconstructions)


def _write_models_by_index(output_path: str, before: Set[str], reconstructions: Dict[int, Any]) -> None:
    """Continuing from input_path, pycolmap writes the model into output_path itself (files not in ``before``);
    put every model in output_path/<index>, the layout of a fresh run."""
    for name in MODEL_FILES:
        if name not in before and os.path.isfile(os.path.join(output_path, name)):
            os.remove(os.path.join(output_path, name))
    for idx, r in reconstructions.items():
        d = os.path.join(output_path, str(idx))
        os.makedirs(d, exist_ok=True)
        r.write(d)


def _final_relative_pose(reconstructions: Dict[int, Any], image_id1: int, image_id2: int) -> Any:
    """cam2_from_cam1 of the pair in the largest model that registered both images, or None."""
    for r in sorted(reconstructions.values(), key=lambda r: -r.num_reg_images()):
        final = relative_pose_in_model(r, image_id1, image_id2)
        if final is not None:
            return final
    return None


# --------------------------------------------------------------------------------------
# the steps of reconstruct(): global mapping
# --------------------------------------------------------------------------------------
def _map_global(res: ReconstructionResult, project: ColmapProject, database_path: str, image_path: str,
                output_path: str, options: Any, *, init: str, settings: Optional[CertifySettings],
                certify_missing: bool, write_certificates: bool, drop: Optional[str] = None) -> None:
    """pycolmap's global mapping on the database whose geometries ``init`` asks for (a temporary copy when the
    user's file must not change; with ``drop``, without the INCONSISTENT pairs)."""
    import pycolmap
    gopts = options if options is not None else pycolmap.GlobalPipelineOptions()
    tmp = tempfile.mkdtemp(prefix="certinit-global-")
    try:
        db = _global_database(res, project, database_path, tmp, init=init, settings=settings,
                              certify_missing=certify_missing or drop is not None,
                              write_certificates=write_certificates and drop is None)
        if drop is not None:
            db, res.dropped = _drop_inconsistent(db, database_path, tmp)
        res.database_used = db
        res.pose_sources = _global_pose_sources(db, int(getattr(gopts, "min_num_matches", 15)))
        _log_pose_sources(res.pose_sources, init)
        t = time.perf_counter()
        res.reconstructions = dict(pycolmap.global_mapping(db, image_path, output_path, gopts))
        res.timings["mapping"] = time.perf_counter() - t
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if res.database_used != database_path:
        res.database_used = "<temporary copy>"


def _global_database(res: ReconstructionResult, project: ColmapProject, database_path: str, tmp: str, *, init: str,
                     settings: Optional[CertifySettings], certify_missing: bool, write_certificates: bool) -> str:
    """The database global mapping runs on: ``database_path`` itself, or a copy in ``tmp`` with COLMAP's own
    geometries put back (init "colmap") or with the missing pairs certified (init "certified")."""
    certified_before = dbw.current_certificates(database_path)
    if init == "colmap":
        return _colmap_geometries_database(database_path, tmp, certified_before)
    if certify_missing:
        return _certify_missing_pairs(res, project, database_path, tmp, certified_before, settings,
                                      write_certificates=write_certificates)
    return database_path


def _temporary_copy(database_path: str, tmp: str) -> str:
    db = os.path.join(tmp, "database.db")
    shutil.copyfile(database_path, db)
    return db


def _colmap_geometries_database(database_path: str, tmp: str, certified_before: Dict[int, Any]) -> str:
    """``database_path`` when certinit never touched it, else a temporary copy with COLMAP's geometries restored."""
    if not (certified_before or dbw.has_certinit_tables(database_path)):
        return database_path
    db = _temporary_copy(database_path, tmp)
    n = dbw.restore(db).rows
    logger.info("global mapping on a temporary copy with COLMAP's own geometries "
                "(%d certinit geometr%s put back)", n, "y" if n == 1 else "ies")
    return db


def _certify_missing_pairs(res: ReconstructionResult, project: ColmapProject, database_path: str, tmp: str,
                           certified_before: Dict[int, Any], settings: Optional[CertifySettings], *,
                           write_certificates: bool) -> str:
    """Certify the selected pairs without a certificate, in place (``write_certificates``) or on a temporary copy;
    returns the database that holds them."""
    cs = settings or CertifySettings()
    missing = [pid for pid in select_pairs(project, min_inliers=cs.min_inliers).pair_ids
               if pid not in certified_before]
    if not missing:
        return database_path
    db = database_path if write_certificates else _temporary_copy(database_path, tmp)
    t = time.perf_counter()
    pr = certify_project(db, settings=cs, workers=2, log_every_s=float("inf"),
                         pairs=[image_ids_from_pair_id(pid) for pid in missing])
    res.timings["certify"] = time.perf_counter() - t
    logger.info("certified %d pair(s) without a certificate %s", len(pr.results),
                "in place" if db == database_path else "on a temporary copy")
    return db


def _log_pose_sources(p: PoseSources, init: str) -> None:
    logger.debug("global mapping: relative poses of %s", p.describe())
    if init == "certified" and p.certified < p.pairs:
        why = ", ".join(f"{v} {k}" for k, v in sorted(p.not_certified_by_status.items()))
        logger.warning("%d of %d pairs are not certified (%s): certinit wrote no geometry for them; global mapping "
                       "uses COLMAP's own pose for them (stored, or decomposed)", p.pairs - p.certified, p.pairs, why)
