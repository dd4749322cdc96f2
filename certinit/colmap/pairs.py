"""Selecting the image pairs of a COLMAP project to certify.

Default: every verified pair (a ``two_view_geometries`` row whose configuration
describes one relative pose -- CALIBRATED, UNCALIBRATED, PLANAR, PANORAMIC,
PLANAR_OR_PANORAMIC -- and that has at least ``min_inliers`` inlier matches, as
COLMAP's ``min_num_matches`` = 15).  Explicit pairs can be given by image names
or ids, or in a pairs file in COLMAP's / hloc's ``name1 name2`` format (one pair
per line, ``#`` comments and blank lines ignored, extra columns ignored).

Pairs are always returned as COLMAP pair ids, i.e. in the stored order
``image_id1 < image_id2``, whatever order the user wrote.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple, Union

from ..errors import ExplainError
from .reader import (CERTIFIABLE_CONFIGS, CONFIG_NAMES, BearingCache, ColmapProject, PairCorrespondences,
                     PairSelectionError, check_database, image_ids_from_pair_id, pair_correspondences,
                     pair_id_from_image_ids, read_project)
from .writer import use_colmaps_own_poses

logger = logging.getLogger("certinit")

PairSpec = Tuple[Union[str, int], Union[str, int]]


@dataclass
class PairSelection:
    pair_ids: List[int]
    #: reason -> pair ids that were requested (or exist) but are not selected
    excluded: Dict[str, List[int]] = field(default_factory=dict)

    def add_excluded(self, reason: str, pair_id: int) -> None:
        self.excluded.setdefault(reason, []).append(int(pair_id))

    def summary(self) -> str:
        parts = [f"{len(self.pair_ids)} pair(s) selected"]
        parts += [f"{len(v)} {k}" for k, v in sorted(self.excluded.items())]
        return ", ".join(parts)


def resolve_image(project: ColmapProject, token: Union[str, int], *, where: str = "") -> int:
    """Image id for an image name or id (names win over ids if both match)."""
    names = project.name_to_id
    if isinstance(token, str):
        if token in names:
            return names[token]
        if token.strip().isdigit() and int(token) in project.images:
            return int(token)
    elif int(token) in project.images:
        return int(token)
    loc = f"{where}: " if where else ""
    raise PairSelectionError(f"{loc}unknown image {token!r} (no image with that name or id in the database)")


def read_pairs_file(path: str) -> List[Tuple[int, str, str]]:
    """Parse a ``name1 name2`` pairs file: ``[(line_number, name1, name2), ...]``."""
    if not os.path.isfile(path):
        raise PairSelectionError(f"{path}: pairs file not found")
    out = []
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as e:
        raise PairSelectionError(f"{path}: cannot read the pairs file ({e.strerror or e})") from None
    for no, bline in enumerate(raw.splitlines(), 1):
        try:
            line = bline.decode("utf-8")
        except UnicodeDecodeError as e:
            raise PairSelectionError(f"{path}:{no}: not UTF-8 text (byte {e.start + 1}); a pairs file holds "
                                     "'name1 name2' lines") from None
        if "\x00" in line:
            raise PairSelectionError(f"{path}:{no}: a NUL byte; a pairs file holds 'name1 name2' lines")
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) < 2:
            raise PairSelectionError(f"{path}:{no}: expected 'name1 name2', got {s!r}")
        out.append((no, parts[0], parts[1]))
    return out


def select_pairs(project: ColmapProject, *, min_inliers: int = 15,
                 pairs: Optional[Sequence[PairSpec]] = None, pairs_file: Optional[str] = None,
                 configs: Iterable[int] = CERTIFIABLE_CONFIGS) -> PairSelection:
    """Pairs to certify (sorted pair ids, stored order).

    Explicit pairs (``pairs`` and/or ``pairs_file``) restrict the selection; an
    unknown image raises :class:`PairSelectionError` naming it (and the file line).
    A requested pair without a usable verified geometry is excluded (reported in
    ``excluded``), not an error: a pairs file usually lists candidate pairs, some of
    which failed verification.
    """
    configs = frozenset(int(c) for c in configs)
    requested: Optional[List[int]] = None
    if pairs is not None or pairs_file is not None:
        requested = []
        for a, b in (pairs or []):
            i1, i2 = resolve_image(project, a, where="--pair"), resolve_image(project, b, where="--pair")
            if i1 == i2:
                raise PairSelectionError(f"--pair: {a!r} and {b!r} are the same image")
            requested.append(pair_id_from_image_ids(i1, i2))
        if pairs_file is not None:
            for no, a, b in read_pairs_file(pairs_file):
                where = f"{pairs_file}:{no}"
                i1, i2 = resolve_image(project, a, where=where), resolve_image(project, b, where=where)
                if i1 == i2:
                    raise PairSelectionError(f"{where}: {a!r} and {b!r} are the same image")
                requested.append(pair_id_from_image_ids(i1, i2))
        requested = sorted(set(requested))
    candidates = requested if requested is not None else sorted(project.geometries)
    sel = PairSelection(pair_ids=[])
    for pid in candidates:
        rec = project.geometries.get(pid)
        if rec is None:
            sel.add_excluded("no two-view geometry", pid)
        elif rec.config not in configs:
            sel.add_excluded(f"config {CONFIG_NAMES.get(rec.config, rec.config)}", pid)
        elif rec.num_inliers < min_inliers:
            sel.add_excluded(f"fewer than {min_inliers} inliers", pid)
        else:
            sel.pair_ids.append(pid)
    return sel


def pair_label(project: ColmapProject, pair_id: int) -> str:
    i1, i2 = image_ids_from_pair_id(pair_id)
    n1 = project.images[i1].name if i1 in project.images else str(i1)
    n2 = project.images[i2].name if i2 in project.images else str(i2)
    return f"{n1} {n2}"


# ----------------------------------------------------------------------------------------------
# one pair, read for certify_pair / pair_bearings / explain
# ----------------------------------------------------------------------------------------------
def _resolve_pair_image(project: ColmapProject, token: str) -> int:
    try:
        return resolve_image(project, token, where="--pair")
    except PairSelectionError as e:
        raise ExplainError(f"{project.path}: {e}") from None


def read_pair(database: str, name1: Union[str, int], name2: Union[str, int]
              ) -> Tuple[ColmapProject, PairCorrespondences]:
    """The project (cameras, images, both images' keypoints) and the pair's valid correspondences.

    Raises :class:`ExplainError` (one line, naming the database and the pair) for an unknown image, the same
    image twice, a pair without a verified geometry, or a per-pair data problem."""
    database = os.fspath(database)
    check_database(database, for_writing=False)
    head = read_project(database, with_keypoints=False, check=False)
    i1, i2 = _resolve_pair_image(head, str(name1)), _resolve_pair_image(head, str(name2))
    if i1 == i2:
        raise ExplainError(f"{database}: --pair {name1!r} {name2!r}: the same image twice")
    pid = pair_id_from_image_ids(i1, i2)
    a, b = sorted((i1, i2))
    label = f"{head.images[a].name} {head.images[b].name}"
    rec = head.geometries.get(pid)
    if rec is None:
        raise ExplainError(f"{database}: pair {label}: no two-view geometry (the images were not matched, or "
                           "geometric verification found no inliers)")
    if rec.config not in CERTIFIABLE_CONFIGS:
        raise ExplainError(f"{database}: pair {label}: its two-view geometry has config "
                           f"{CONFIG_NAMES.get(rec.config, rec.config)}, not a verified relative pose")
    project = read_project(database, keypoints_for=[a, b], check=False)
    use_colmaps_own_poses(project, database)  # compared with COLMAP's own pose, as certify compares
    pc = pair_correspondences(project, pid, BearingCache(project))
    if pc.error is not None:
        raise ExplainError(f"{database}: pair {label}: {pc.error}")
    if pc.num_used < 5:
        raise ExplainError(f"{database}: pair {label}: only {pc.num_used} valid correspondences "
                           f"({pc.num_input} read); the relative pose needs at least 5")
    return project, pc
