"""The foundations every stage stands on: errors, units, quality words (verdicts and reasons),
poses and geometry, the camera model value types, shared argument checks and atomic file writes.

Nothing here imports another subpackage of epipolar.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
