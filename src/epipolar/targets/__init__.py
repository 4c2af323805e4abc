"""Calibration targets: board specs (chessboard, ChArUco, circle grids) and printable sheets at
exact physical size.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
