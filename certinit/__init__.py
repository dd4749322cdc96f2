"""certinit: certified (globally optimal, with a proven lower bound) L∞ two-view geometry for COLMAP.

Logging goes through the ``certinit`` logger; only the command line configures handlers.
"""

import logging

from .errors import CertinitError, InputError, TooFewCorrespondencesError
from .relative_pose import (
    CertificateStatus,
    PhaseStats,
    RelativePoseCertificate,
    SearchStats,
    certify_relative_pose,
)

__version__ = "0.1.0"

logging.getLogger("certinit").addHandler(logging.NullHandler())

__all__ = [
    "CertinitError",
    "InputError",
    "TooFewCorrespondencesError",
    "CertificateStatus",
    "PhaseStats",
    "RelativePoseCertificate",
    "SearchStats",
    "certify_relative_pose",
    "__version__",
]
