"""The project runner (``certinit certify`` / ``report``): settings, one pair, a project's pairs on local threads or
a Dask cluster, the certificate rows, the certificate table's summary.

:mod:`~certinit.runner.pair` (``CertifySettings``, ``PairResult``, certifying one pair's correspondences),
:mod:`~certinit.runner.certificate_row` (a pair result as the rows it writes), :mod:`~certinit.runner.project`
(:func:`certify_project`), :mod:`~certinit.runner.pool` (the bounded thread pool),
:mod:`~certinit.runner.cluster` (the same jobs on a Dask client), :mod:`~certinit.runner.pair_api` (one pair of a
database from Python), :mod:`~certinit.runner.report` (the certificate table's summary, text, JSON, CSV).
"""
