"""The analysis below :mod:`segconsist.analysis`: the per-(frame, object) scores, the paper's
Table 1 categories and the image-edge bookkeeping.

May import: ``_shared``, ``_core`` and :mod:`segconsist.tables`; nothing about frames on disk,
the job or the report.
"""
