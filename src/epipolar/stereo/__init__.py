"""The geometry of two cameras: the rig value type, epipolar distances, calibrated (Bouguet) and
uncalibrated (Hartley) rectification, rectifying images, undistortion, feature matches and
triangulation with propagated uncertainty.
"""

import lazy_loader as _lazy

from epipolar._deprecated import with_moved_names as _with_moved_names

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
__getattr__ = _with_moved_names(__name__, __getattr__)  # 0.1 names that moved elsewhere (deprecated)
