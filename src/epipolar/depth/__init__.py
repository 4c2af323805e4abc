"""From a rectified pair to metres: disparity (SGBM/BM with sub-pixel refinement and marked hole
filling), depth and point clouds from Q only, per-pixel uncertainty, sector distances, scores
against ground truth, and false-colour images.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
