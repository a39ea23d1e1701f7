"""The ``segconsist compare`` job: its options (one declaration each), the opened inputs, the
resumable output folder (journal), chunk scoring, the calibration pass, and the subcommands
beside ``compare`` (``*_command.py``).

May import every lower room: ``_shared``, ``_core``, :mod:`segconsist.tables`, ``_analysis``,
:mod:`segconsist.analysis`, :mod:`segconsist.objects`, ``_frames``, :mod:`segconsist.io`,
:mod:`segconsist.calibration`, ``_report``, :mod:`segconsist.report` and
:mod:`segconsist.plot`; the public :mod:`segconsist.dask` only behind the optional dask import.
A subcommand module (``*_command.py``) runs a drop-in of :mod:`segconsist.compat` and so ranks
with :mod:`segconsist.cli`.
"""
