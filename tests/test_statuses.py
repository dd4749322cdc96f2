"""The status lists are derived from the one enum (certinit.certificate.CertificateStatus); their order is the
stored one (reports list statuses in this order)."""

from __future__ import annotations

from certinit import audit
from certinit.certificate import (ALL_STATUS_NAMES, ENGINE_STATUS_NAMES, FAILED_STATUS, FINAL_STATUS_NAMES,
                                  SKIPPED_STATUS, CertificateStatus)


def test_status_lists_come_from_the_enum():
    names = {s.name for s in CertificateStatus}
    assert ENGINE_STATUS_NAMES == ("OPTIMAL", "INCONSISTENT", "AMBIGUOUS", "TIME_LIMIT", "CUBE_LIMIT",
                                   "RESOLUTION_LIMIT", "NUMERICAL_ERROR")
    assert set(ENGINE_STATUS_NAMES) == names
    assert FINAL_STATUS_NAMES == tuple(s.name for s in CertificateStatus if s.is_final)
    assert ALL_STATUS_NAMES == ENGINE_STATUS_NAMES + ("SKIPPED", "FAILED")
    # the audit compares a model with certificates that reached their gap (AMBIGUOUS closes it too) or stopped at a
    # limit
    assert audit.AUDITED_STATUSES == ("OPTIMAL", "TIME_LIMIT", "CUBE_LIMIT", "RESOLUTION_LIMIT", "AMBIGUOUS")
    assert not any(s.is_final and s.is_limit for s in CertificateStatus)


def test_a_stored_status_name_reads_back_as_the_enum():
    for s in CertificateStatus:
        assert CertificateStatus.of(s.name) is s
    # a row without an engine result, an unknown or a missing status: no enum member
    for name in (SKIPPED_STATUS, FAILED_STATUS, "optimal", "", None):
        assert CertificateStatus.of(name) is None
