"""The HTML report's parts: the page, the crops, and the calibration section.

May import: ``_shared``, ``_core``, :mod:`segconsist.tables`, ``_analysis``,
:mod:`segconsist.analysis`, :mod:`segconsist.objects`, ``_frames``, :mod:`segconsist.io`,
:mod:`segconsist.calibration` and :mod:`segconsist.plot`; never the job.
"""
