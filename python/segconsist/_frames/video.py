"""The original video frames the report's crops are drawn over (``video=`` / ``--video DIR``).

A folder of JPEG, PNG or WebP images, read with Pillow, paired with the label frames by the
number in the file name (the last run of digits, as for label folders: ``in000470.webp`` is
frame 470). A frame of the table without a video frame is drawn on grey and the report says
so; a folder with no numbered image, two files naming one frame, or a frame of another size
than the label frames is an error that names the folder or the file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.errors import ComparisonError

__all__ = ["VIDEO_SUFFIXES", "VideoFrames"]

#: The suffixes read as video frames.
VIDEO_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")
# the label folders' rule (segconsist.io): the last run of digits in the name
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


class VideoFrames:
    """Video frames by frame number, read on request.

    Parameters
    ----------
    folder : str or Path
        The folder of frames.
    shape : (int, int)
        The label frames' (height, width); every video frame must have it.
    """

    def __init__(self, folder: Any, shape: tuple[int, int]):
        self.folder = Path(folder)
        self.shape = tuple(int(size) for size in shape)
        if not self.folder.is_dir():
            raise ComparisonError(f"--video {os.fspath(folder)}: no such folder")
        files: dict[int, Path] = {}
        for entry in sorted(os.scandir(self.folder), key=lambda e: e.name):
            name = Path(entry.name)
            if not entry.is_file() or name.suffix.lower() not in VIDEO_SUFFIXES:
                continue
            match = _NUMBER.search(name.stem)
            if match is None:
                continue
            number = int(match.group(1))
            if number in files:
                raise ComparisonError(
                    f"--video {self.folder}: {files[number].name} and {name.name} both name "
                    f"frame {number}"
                )
            files[number] = self.folder / name
        if not files:
            raise ComparisonError(
                f"--video {self.folder}: no numbered JPEG, PNG or WebP images in it"
            )
        self.files = files

    def missing(self, numbers: Any) -> list[int]:
        """The frame numbers among ``numbers`` that have no video frame."""
        return [int(n) for n in numbers if int(n) not in self.files]

    def read(self, number: int) -> np.ndarray | None:
        """Frame ``number`` as RGB uint8 (H, W, 3), or None when the folder lacks it."""
        from PIL import Image

        path = self.files.get(int(number))
        if path is None:
            return None
        try:
            with Image.open(path) as image:
                pixels = np.asarray(image.convert("RGB"))
        except Exception as error:  # any decoder error means the file is unreadable
            raise ComparisonError(
                f"--video {path} (frame {number}): cannot read it ({error})"
            ) from None
        if pixels.shape[:2] != self.shape:
            raise ComparisonError(
                f"--video {path} (frame {number}): {pixels.shape[1]}x{pixels.shape[0]} "
                f"pixels, but the label frames are {self.shape[1]}x{self.shape[0]}"
            )
        return pixels

    def check_first(self, numbers: Any) -> None:
        """Read the first video frame of ``numbers`` now, so a wrong size fails early."""
        for number in numbers:
            if int(number) in self.files:
                self.read(int(number))
                return
