"""Where images come from: image files, folders and globs, videos and camera devices, stereo pairs
(two sources in step, side-by-side frames, numbered files), read through one interface so that a
video or a folder stands in for a camera.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
