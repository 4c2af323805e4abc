"""The synthetic world with exact ground truth: boards, depth scenes, a moving ball, markers and
capture sweeps rendered through known cameras and rigs, and their truth files.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
