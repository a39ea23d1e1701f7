"""Tracking measures: the per-frame matching of objects and the tracking scores (Cell Tracking
Challenge, MOTS) that the :mod:`segconsist.compat` drop-ins for those suites share.

Empty for now; the CTC and MOTS drop-ins fill it. May import: everything below
:mod:`segconsist.compat` (the public tables, analysis, io and objects, ``_shared``,
``_frames``); never :mod:`segconsist.cli`.
"""
