"""epipolar: camera calibration and stereo 3-D measurement you can trust.

Metric units end to end, honest uncertainty, and diagnostics that say in plain words when
a step went wrong. See ``docs/conventions.md`` for frames, units and names.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("epipolar")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"

from .board import Board, BoardKind, parse_board
from .camera import CameraModel, ImageSize, LensModel
from .errors import CalibrationError, EpipolarError, FileFormatError, InputError
from .geometry import Pose
from .stereo import StereoRig
from .units import parse_length

__all__ = [
    "Board", "BoardKind", "CalibrationError", "CameraModel", "EpipolarError", "FileFormatError",
    "ImageSize", "InputError", "LensModel", "Pose", "StereoRig", "__version__", "parse_board", "parse_length",
]
