"""One pair of a COLMAP database from Python, in one call: its bearings (:func:`pair_bearings`) and its certificate
(:func:`certify_pair`), read and computed exactly as ``certinit certify`` does, never writing to the database.

Frames and units: ``rays1[k]`` is a unit vector in camera 1's frame (COLMAP's camera frame: x right, y down, z
forward), ``rays2[k]`` in camera 2's; camera 1 is the pair's image with the smaller image id (COLMAP's stored order),
whatever order the names are given in. Poses are ``cam2_from_cam1`` (x2 = R·x1 + t, |t| = 1). Angles are radians
unless a name ends in ``_deg``; focal lengths are pixels.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple, Union

import numpy as np

from ..colmap.pairs import read_pair
from ..colmap.reader import CONFIG_NAMES
from ..colmap.writer import backed_up_configs
from ..relative_pose import RelativePoseCertificate
from .pair import CertifySettings, certify_correspondences, pair_focal_px

__all__ = ["PairBearings", "pair_bearings", "certify_pair"]


@dataclass(frozen=True)
class PairBearings:
    """A pair's verified correspondences as unit rays, cleaned exactly as ``certinit certify`` cleans them."""

    database: str
    pair_id: int
    image_id1: int
    """Camera 1's image (the smaller id: COLMAP's stored order)."""
    image_id2: int
    name1: str
    name2: str
    rays1: np.ndarray
    """(N, 3) float64 unit rays in camera 1's frame, through its own camera model (distortion included)."""
    rays2: np.ndarray
    """(N, 3) float64 unit rays in camera 2's frame; ``rays1[k]`` and ``rays2[k]`` are correspondence k."""
    matches: np.ndarray
    """(N, 2) uint32 keypoint indices (image_id1's, image_id2's) of the used matches: the inlier matches of the
    pair's ``two_view_geometries`` row, less the dropped ones."""
    points1_px: np.ndarray
    """(N, 2) float pixel positions of the used keypoints in image 1 (COLMAP's convention: the centre of the
    top-left pixel is (0.5, 0.5))."""
    points2_px: np.ndarray
    focal_px1: float
    """Camera 1's mean focal length, pixels."""
    focal_px2: float
    focal_px: float
    """The mean of both (pixels): certify's pixel conversion, ``px = tan(angle) · focal_px``."""
    config: str
    """COLMAP's own two-view configuration of the pair (``CALIBRATED``, ``UNCALIBRATED``, ``PLANAR``, ...): for a
    row certinit rewrote, the config of COLMAP's row it replaced (``certinit_backup``)."""
    num_input: int
    """Inlier matches read from the row (before dropping)."""
    dropped: Dict[str, int] = field(default_factory=dict)
    """Matches dropped, by reason (duplicate, invalid keypoint, unprojection failed, ...)."""
    colmap_pose: Optional[Tuple[np.ndarray, np.ndarray]] = None
    """COLMAP's own stored cam2_from_cam1 as (R (3, 3), t (3,)), or None when its row has no pose."""

    @property
    def num_used(self) -> int:
        return int(self.matches.shape[0])


def pair_bearings(database: Union[str, "os.PathLike[str]"], name1: Union[str, int],
                  name2: Union[str, int]) -> PairBearings:
    """The unit rays of one pair's verified inlier matches, as ``certinit certify`` computes them.

    ``name1``/``name2``: image names or ids, in either order (the result is in COLMAP's stored order: camera 1 is
    the image with the smaller id). The database is only read. Raises :class:`certinit.CertinitError` (one-line
    message) for an unknown image, the same image twice, a pair without a verified two-view geometry or with fewer
    than 5 valid correspondences, and certinit's database errors for a missing, locked or corrupt file."""
    database = os.fspath(database)
    project, pc = read_pair(database, name1, name2)
    kp1, kp2 = project.keypoints[pc.image_id1], project.keypoints[pc.image_id2]
    f1 = float(project.camera_of(pc.image_id1).mean_focal_length())
    f2 = float(project.camera_of(pc.image_id2).mean_focal_length())
    config = backed_up_configs(database).get(pc.pair_id, pc.config)
    idx1, idx2 = pc.matches[:, 0].astype(np.int64), pc.matches[:, 1].astype(np.int64)
    return PairBearings(
        database=database, pair_id=pc.pair_id, image_id1=pc.image_id1, image_id2=pc.image_id2, name1=pc.name1,
        name2=pc.name2, rays1=pc.rays1, rays2=pc.rays2, matches=pc.matches,
        points1_px=np.asarray(kp1[idx1, :2], float), points2_px=np.asarray(kp2[idx2, :2], float),
        focal_px1=f1, focal_px2=f2, focal_px=pair_focal_px(project, pc.image_id1, pc.image_id2),
        config=CONFIG_NAMES.get(config, str(config)), num_input=pc.num_input, dropped=dict(pc.dropped),
        colmap_pose=pc.stored_pose)


def certify_pair(database: Union[str, "os.PathLike[str]"], name1: Union[str, int], name2: Union[str, int], *,
                 settings: Optional[CertifySettings] = None, time_limit_s: Optional[float] = None,
                 threads: Optional[int] = None) -> RelativePoseCertificate:
    """The certificate ``certinit certify`` gives one pair, computed in memory; nothing is written.

    The same correspondences (:func:`pair_bearings`), the same start, the same τ and region thresholds converted at
    the pair's mean focal length, the same refinement seeded with COLMAP's own stored pose, under ``settings``
    (a :class:`certinit.CertifySettings`; default: certify's defaults, ``--max-error-px 4`` etc.), so its status
    and bounds are the CLI's. ``time_limit_s`` overrides the settings' time limit (seconds); ``threads``: engine
    threads (default: all cores).

    Returns a :class:`certinit.RelativePoseCertificate`: ``status`` (OPTIMAL, AMBIGUOUS, INCONSISTENT or a limit, as
    in docs/cli.md), ``upper_bound_rad``/``lower_bound_rad`` (radians; ``· focal_px`` after ``tan`` for pixels),
    ``cam2_from_cam1`` (the L∞ optimum, camera 1 = the smaller image id), ``refined_cam2_from_cam1`` (the pose
    certify would write), the region's extents in degrees (180 = not bounded). Whether certify would write the
    geometry follows docs/cli.md's policy; ``certinit certify DB --dry-run --pair N1 N2 --json -`` prints that
    decision. Raises as :func:`pair_bearings`."""
    database = os.fspath(database)
    project, pc = read_pair(database, name1, name2)
    settings = settings if settings is not None else CertifySettings()  # certify's defaults
    if time_limit_s is not None:
        settings = dataclasses.replace(settings, time_limit_s=float(time_limit_s))
    return certify_correspondences(pc, settings, focal_px=pair_focal_px(project, pc.image_id1, pc.image_id2),
                                   threads=threads)
