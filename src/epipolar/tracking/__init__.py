"""Following things in 3-D: a coloured object (HSV blobs, epipolar-gated triangulation, a
constant-velocity Kalman filter) and fiducial markers (mono or stereo pose).
"""

import lazy_loader as _lazy

from epipolar._deprecated import with_moved_names as _with_moved_names

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
__getattr__ = _with_moved_names(__name__, __getattr__)  # 0.1 names that moved elsewhere (deprecated)
