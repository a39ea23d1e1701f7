"""Shared helpers every room may use: the error types, array helpers, argument checks, the
thread policy (:mod:`.threads`) and atomic file writes (:mod:`.files`).

May import: ``_core`` and the standard library only (and numpy); never another room.
"""
