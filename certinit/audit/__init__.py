"""``certinit audit``: an existing COLMAP reconstruction against certified optimal L∞ bounds (docs/audit.md).

The room's modules, by role: :mod:`certinit.audit.run` the runner (:func:`audit_reconstruction`,
:class:`AuditProgress`); :mod:`certinit.audit.item` the settings, the per-item record and the per-item work;
:mod:`certinit.audit.verdicts` the model's exact errors and the rotation-region verdicts; :mod:`certinit.audit.model`
model loading and checks, pair and image selection; :mod:`certinit.audit.report` the result, summary, table, JSON,
CSV; :mod:`certinit.audit.plots` the plots. The ``certinit_audit`` table is :mod:`certinit.colmap.audit_table`.
This package re-exports the audit's public names.
"""

from .item import (AUDITED_STATUSES, BUCKET_NAMES, BUCKETS, IMAGE, MIN_CAMERA_POSE_OBSERVATIONS, PAIR, AuditItem,
                   AuditSettings, audit_image, audit_pair, bucket_of)
from .model import ModelError, SelectionSpec, image_observations, load_model, parse_images_spec, parse_pairs_spec
from .report import AuditResult, format_table, summarize, to_json, worst_first, write_csv
from .run import AuditProgress, audit_reconstruction
from .verdicts import (best_error_with_rotation, camera_pose_errors, camera_rotation_region_verdict,
                       relative_pose_error, rotation_region_verdict)

__all__ = [
    "PAIR", "IMAGE", "BUCKETS", "BUCKET_NAMES", "AUDITED_STATUSES", "MIN_CAMERA_POSE_OBSERVATIONS",
    "AuditSettings", "AuditItem", "AuditProgress", "AuditResult", "bucket_of",
    "relative_pose_error", "camera_pose_errors", "best_error_with_rotation", "rotation_region_verdict",
    "camera_rotation_region_verdict",
    "ModelError", "load_model", "SelectionSpec", "parse_pairs_spec", "parse_images_spec", "image_observations",
    "audit_pair", "audit_image", "audit_reconstruction",
    "worst_first", "summarize", "to_json", "write_csv", "format_table",
]
