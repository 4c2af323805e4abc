"""epipolar: camera calibration and stereo 3-D measurement you can trust.

Metric units end to end, honest uncertainty, and diagnostics that say in plain words when
a step went wrong. See ``docs/conventions.md`` for frames, units and names, and
``docs/architecture.md`` for where each stage lives.

The package is loaded lazily: ``import epipolar`` is cheap, and each name below loads its
module (and what that module needs: OpenCV, SciPy, matplotlib) on first use.

>>> import epipolar
>>> board = epipolar.parse_board("chessboard:9x6:25mm")
>>> board.pitch_m
0.025
"""

from __future__ import annotations

import lazy_loader as _lazy

from epipolar._deprecated import install as _install_compat

_getattr, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
__all__ = [*__all__, "__version__"]


def __getattr__(name: str) -> object:
    if name == "__version__":
        from epipolar.core.version import __version__

        globals()["__version__"] = __version__
        return __version__
    return _getattr(name)


_install_compat()
