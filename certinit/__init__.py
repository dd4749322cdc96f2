"""certinit: certified (globally optimal, with a proven lower bound) L∞ two-view geometry for COLMAP.

Logging goes through the ``certinit`` logger; only the command line configures handlers.
"""

import logging

from .errors import CertinitError, InputError, TooFewCorrespondencesError
from .certificate import CertificateStatus, CoupledTestStats, PhaseStats, SearchStats
from .relative_pose import RelativePoseCertificate, certify_relative_pose, refine_certificate
from .refined_pose import NoiseModel, PoseCost, RefinedPose

from .camera_pose import CameraPoseCertificate, camera_pose_errors, certify_camera_pose
from .colmap.reader import (DatabaseError, DatabaseLockedError, PairSelectionError, ProjectError, keypoint_bearings,
                            read_project)
from .colmap.writer import read_certificates
from .colmap.writer import restore as restore_database
from .colmap.pairs import select_pairs
from .runner.project import CertifySettings, ProjectResult, certify_project
from .runner.pair_api import PairBearings, certify_pair, pair_bearings
from .reconstruct import (
    CandidatePair,
    InitialPairChoice,
    NoInitialPairError,
    ReconstructionResult,
    choose_initial_pair,
    reconstruct,
)

from ._version import __version__

logging.getLogger("certinit").addHandler(logging.NullHandler())

__all__ = [
    "CertinitError",
    "InputError",
    "TooFewCorrespondencesError",
    "CertificateStatus",
    "PhaseStats",
    "RelativePoseCertificate",
    "SearchStats",
    "CoupledTestStats",
    "certify_relative_pose",
    "refine_certificate",
    "RefinedPose",
    "PoseCost",
    "NoiseModel",
    "CameraPoseCertificate",
    "certify_camera_pose",
    "camera_pose_errors",
    "certify_project",
    "CertifySettings",
    "ProjectResult",
    "read_project",
    "pair_bearings",
    "PairBearings",
    "certify_pair",
    "keypoint_bearings",
    "select_pairs",
    "read_certificates",
    "restore_database",
    "ProjectError",
    "DatabaseError",
    "DatabaseLockedError",
    "PairSelectionError",
    "CandidatePair",
    "InitialPairChoice",
    "NoInitialPairError",
    "ReconstructionResult",
    "choose_initial_pair",
    "reconstruct",
    "__version__",
]

from .audit import AuditItem, AuditResult, AuditSettings, audit_reconstruction  # noqa: E402

__all__ += ["AuditItem", "AuditResult", "AuditSettings", "audit_reconstruction"]
