"""Reading frames: frame sources, file decoding, tracker output, video, ground-truth objects
and the distributed runner that counts tables where the frames are.

May import: ``_shared``, ``_core``, :mod:`segconsist.tables`, ``_analysis``,
:mod:`segconsist.analysis`, :mod:`segconsist.objects` and :mod:`segconsist.io` (its public
face); nothing of the calibration, the report or the job.
"""
