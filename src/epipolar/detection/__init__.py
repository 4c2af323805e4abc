"""Finding targets in images: chessboards, ChArUco boards and circle grids (with a reason when a
board is not found), fiducial markers, and the detection cache of a calibration set.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
