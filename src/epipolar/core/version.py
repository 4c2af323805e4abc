"""The installed version of epipolar, written into every file it saves."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("epipolar")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"
