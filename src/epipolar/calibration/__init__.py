"""Estimating cameras and rigs, and how far to trust them: the mono and stereo solvers, their
result types and options, the verdicts with their reasons, the health check of a rig on
ordinary images, and guided capture's logic.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
