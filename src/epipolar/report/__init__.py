"""Reports: matplotlib figures (:mod:`epipolar.report.plots`) and self-contained HTML pages of a
camera, a rig or a depth frame.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
