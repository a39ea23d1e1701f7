"""The exceptions a caller of segconsist can catch, in one room that imports nothing else.

:class:`FrameReadError` is raised by the frame readers (:mod:`segconsist.io`, the tracker
sources) and :class:`ComparisonError` by :func:`segconsist.compare`; both are ``ValueError``
subclasses whose message names the problem (file, frame, option or output folder).
"""

from __future__ import annotations


class FrameReadError(ValueError):
    """A frame could not be read, or is not a 2-D integer label image of the expected shape.

    The message names the file (or the array) and the frame number.
    """

    __module__ = "segconsist.io"


class ComparisonError(ValueError):
    """Bad input or a refused output folder for :func:`segconsist.compare`.

    The message is the one the ``segconsist`` command prints (it names the option, the file or
    the folder); the command exits with status 1 on it.

    Attributes
    ----------
    args : tuple
        ``(message,)``, as for every exception.
    """

    __module__ = "segconsist"
