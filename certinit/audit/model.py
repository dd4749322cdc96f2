"""What an audit reads: the model (``sparse/0``), checked against its database, the selection of pairs and images
(``--pairs`` / ``--images`` specs), and an image's observations of model points."""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Sequence, Set, Tuple, Union

import numpy as np

from ..colmap.reader import (CERTIFIABLE_CONFIGS, ColmapProject, PairSelectionError, ProjectError,
                             image_ids_from_pair_id, keypoint_bearings, pair_id_from_image_ids)
from ..colmap.pairs import read_pairs_file, resolve_image


class ModelError(ProjectError, ValueError):
    """The model directory is missing or unreadable, or disagrees with the database."""

    exit_code = 2


# --------------------------------------------------------------------------------------
# model
# --------------------------------------------------------------------------------------
def load_model(model_path: str):
    """``pycolmap.Reconstruction`` of a model directory (binary or text); one-line :class:`ModelError`."""
    import pycolmap
    model_path = os.fspath(model_path)
    if not os.path.exists(model_path):
        raise ModelError(f"{model_path}: no such model directory")
    if not os.path.isdir(model_path):
        raise ModelError(f"{model_path}: not a directory (expected a COLMAP model such as sparse/0)")
    for base in ("cameras", "images", "points3D"):
        if not any(os.path.isfile(os.path.join(model_path, base + ext)) for ext in (".bin", ".txt")):
            raise ModelError(f"{model_path}: not a COLMAP model (no {base}.bin or {base}.txt)")
    try:
        return pycolmap.Reconstruction(model_path)
    except Exception as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ModelError(f"{model_path}: cannot read the model ({why})") from None


def match_model_to_database(rec, project: ColmapProject, model_path: str) -> List[int]:
    """Registered image ids of the model, after checking each one against the database (same id, same name,
    same number of keypoints as the model's points2D). Raises :class:`ModelError` naming the first mismatch."""
    db_names = project.name_to_id
    reg = sorted(int(i) for i in rec.reg_image_ids())
    for iid in reg:
        img = rec.images[iid]
        dbimg = project.images.get(iid)
        if dbimg is None or dbimg.name != img.name:
            other = db_names.get(img.name)
            if other is None:
                raise ModelError(f"{model_path}: image {img.name!r} (id {iid}) of the model is not in the database "
                                 f"{project.path}")
            raise ModelError(f"{model_path}: image {img.name!r} has id {iid} in the model but id {other} in the "
                             f"database {project.path}")
        n_model = len(img.points2D)
        n_db = project.keypoints.get(iid, np.zeros((0, 2))).shape[0]
        if n_model and n_model != n_db:
            raise ModelError(f"{model_path}: image {img.name!r} has {n_model} points2D in the model but {n_db} "
                             f"keypoints in the database")
    return reg


# --------------------------------------------------------------------------------------
# selection
# --------------------------------------------------------------------------------------
SelectionSpec = Union[None, str, Sequence[Any]]


def _keyword_selection(spec: SelectionSpec) -> Tuple[bool, Optional[list]]:
    """(True, selection) when ``spec`` is None or ``all`` (everything: None), ``none`` or empty (nothing: []) — the
    keywords of --pairs and --images alike; (False, None) otherwise."""
    if spec is None:
        return True, None
    if isinstance(spec, str) and spec.strip().lower() in ("all", "none", ""):
        return True, (None if spec.strip().lower() == "all" else [])
    return False, None


def parse_pairs_spec(spec: SelectionSpec) -> Optional[List[Tuple[str, Optional[str]]]]:
    """``None``/``"all"``: every pair; ``"none"``: no pair; an existing file: a ``name1 name2`` pairs file;
    otherwise comma-separated items, each ``"NAME1 NAME2"`` (one pair) or ``"NAME"`` (every pair with that
    image). Names or ids. A sequence of such items (strings or 2-tuples) is accepted too."""
    is_keyword, selection = _keyword_selection(spec)
    if spec is None or is_keyword:  # (None is a keyword too; said twice for the type checker)
        return selection
    if isinstance(spec, str):
        s = spec.strip()
        if os.path.isfile(s):
            return [(a, b) for _no, a, b in read_pairs_file(s)]
        parts = [p for p in s.split(",")]
    else:
        parts = list(spec)
    out: List[Tuple[str, Optional[str]]] = []
    for p in parts:
        if isinstance(p, (tuple, list)):
            toks = [str(x) for x in p]
        else:
            toks = str(p).split()
        if len(toks) == 1:
            out.append((toks[0], None))
        elif len(toks) == 2:
            out.append((toks[0], toks[1]))
        else:
            raise PairSelectionError(f"--pairs: bad item {p!r} (expected 'NAME1 NAME2' or 'NAME', comma "
                                     f"separated, or 'all', 'none' or a pairs file)")
    return out


def parse_images_spec(spec: SelectionSpec) -> Optional[List[str]]:
    """``None``/``"all"``: every registered image; ``"none"``: none; an existing file: one name per line
    (``#`` comments); otherwise comma-separated image names or ids. A sequence of names/ids is accepted too."""
    is_keyword, selection = _keyword_selection(spec)
    if spec is None or is_keyword:  # (None is a keyword too; said twice for the type checker)
        return selection
    if isinstance(spec, str):
        s = spec.strip()
        if os.path.isfile(s):
            with open(s, encoding="utf-8") as fh:
                return [ln.strip() for ln in fh if ln.strip() and not ln.strip().startswith("#")]
        return [p.strip() for p in s.split(",") if p.strip()]
    return [str(x) for x in spec]


def select_audit_pairs(project: ColmapProject, registered: Sequence[int], spec, min_inliers: int
                  ) -> Tuple[List[int], Dict[str, int]]:
    reg = set(registered)
    excluded: Dict[str, int] = {}

    def excl(reason: str) -> None:
        excluded[reason] = excluded.get(reason, 0) + 1

    items = parse_pairs_spec(spec)
    if items is None:
        candidates = sorted(project.geometries)
    else:
        cand: Set[int] = set()
        for a, b in items:
            i1 = resolve_image(project, a, where="--pairs")
            if b is None:
                cand.update(p for p in project.geometries if i1 in image_ids_from_pair_id(p))
                continue
            i2 = resolve_image(project, b, where="--pairs")
            if i1 == i2:
                raise PairSelectionError(f"--pairs: {a!r} and {b!r} are the same image")
            cand.add(pair_id_from_image_ids(i1, i2))
        candidates = sorted(cand)
    out = []
    for pid in candidates:
        i1, i2 = image_ids_from_pair_id(pid)
        rec = project.geometries.get(pid)
        if i1 not in reg or i2 not in reg:
            excl("image not registered in the model")
        elif rec is None:
            excl("no two-view geometry")
        elif rec.config not in CERTIFIABLE_CONFIGS:
            excl(f"config {rec.config_name}")
        elif rec.num_inliers < min_inliers:
            excl(f"fewer than {min_inliers} inliers")
        else:
            out.append(pid)
    return out, excluded


def select_audit_images(project: ColmapProject, registered: Sequence[int], spec) -> List[int]:
    names = parse_images_spec(spec)
    if names is None:
        return list(registered)
    reg = set(registered)
    out = []
    for tok in names:
        iid = resolve_image(project, tok, where="--images")
        if iid not in reg:
            raise PairSelectionError(f"--images: image {project.images[iid].name!r} is not registered in the model")
        out.append(iid)
    return sorted(set(out))


def image_observations(rec, image_id: int, keypoints: np.ndarray, camera, *, tol_px: float = 1e-2
                       ) -> Tuple[np.ndarray, np.ndarray, int]:
    """(points3D (N,3) world, rays (N,3) camera frame, dropped) of an image's observations of model points:
    keypoints with a ``point3D_id`` in the model, unprojected through ``camera`` and validated as in certify."""
    import pycolmap
    img = rec.images[image_id]
    ids = np.array([p.point3D_id for p in img.points2D], dtype=np.uint64)
    has = np.flatnonzero(ids != np.uint64(pycolmap.INVALID_POINT3D_ID))
    if has.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), 0
    pts = rec.points3D
    keep = [i for i in has if int(ids[i]) in pts]
    has = np.asarray(keep, dtype=np.int64)
    X = np.array([pts[int(ids[i])].xyz for i in has], float).reshape(-1, 3)
    xy = keypoints[has] if keypoints.shape[0] else np.array([img.points2D[int(i)].xy for i in has])
    b = keypoint_bearings(camera, xy, tol_px=tol_px)
    ok = b.valid
    return np.ascontiguousarray(X[ok]), np.ascontiguousarray(b.rays[ok]), int((~ok).sum())
