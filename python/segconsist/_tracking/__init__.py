"""Per-frame matching and the tracking measures that the tracking drop-ins share.

Every tracking measure (the Cell Tracking Challenge's, the MOT family's) starts the same way:
for each frame, the contingency table between the result's objects and the reference's, from
one kernel call over the frame pair, then a matching of objects within the frame. This room
holds those two steps (:mod:`.frames`, :mod:`.assignment`) and the measures built on them;
:mod:`segconsist.compat` wraps them in the signatures of the reference implementations.

May import: everything below :mod:`segconsist.compat` (the public tables, analysis, io and
objects, ``_shared``, ``_frames``); never compat itself, the job, the report or the command line.
"""
