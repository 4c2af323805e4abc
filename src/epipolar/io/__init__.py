"""Files: the project's own camera and rig files, OpenCV, ROS and Kalibr formats, Middlebury and
KITTI data sets, disparity/depth/point-cloud files, run mode's distances file and track outputs.
"""

import lazy_loader as _lazy

from epipolar._deprecated import with_moved_names as _with_moved_names

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
__getattr__ = _with_moved_names(__name__, __getattr__)  # 0.1 names that moved elsewhere (deprecated)
