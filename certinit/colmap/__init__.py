"""certinit's COLMAP database room: everything that opens, reads or writes the file, and all of certinit's SQL.

:mod:`~certinit.colmap.access` (SQLite connections, locks, the pycolmap snapshot, blob checks),
:mod:`~certinit.colmap.reader` (the pre-flight check and the pycolmap reader: cameras, images, geometries,
bearings, correspondences), :mod:`~certinit.colmap.pairs` (pair selection, one pair's correspondences),
:mod:`~certinit.colmap.writer` (certinit's tables: schema, encoding, batches, backup, restore, reads),
:mod:`~certinit.colmap.audit_table` (the ``certinit_audit`` table), :mod:`~certinit.colmap.byte_copy` (the copy of
the file's bytes taken before certinit's first write).
"""
