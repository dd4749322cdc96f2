"""The status lists are derived from the one enum (certinit.certificate.CertificateStatus); their order is the
stored one (reports list statuses in this order)."""

from __future__ import annotations

from certinit import audit
from certinit.colmap import writer as dbw
from certinit.certificate import CertificateStatus


def test_status_lists_come_from_the_enum():
    names = {s.name for s in CertificateStatus}
    assert dbw.ENGINE_STATUSES == ("OPTIMAL", "INCONSISTENT", "AMBIGUOUS", "TIME_LIMIT", "CUBE_LIMIT",
                                   "RESOLUTION_LIMIT", "NUMERICAL_ERROR")
    assert set(dbw.ENGINE_STATUSES) == names
    assert dbw.FINAL_STATUSES == tuple(s.name for s in CertificateStatus if s.is_final)
    assert dbw.ALL_STATUSES == dbw.ENGINE_STATUSES + ("SKIPPED", "FAILED")
    # the audit compares a model with certificates that reached their gap or stopped at a limit
    assert audit.AUDITED_STATUSES == ("OPTIMAL", "TIME_LIMIT", "CUBE_LIMIT", "RESOLUTION_LIMIT")
    assert not any(s.is_final and s.is_limit for s in CertificateStatus)
