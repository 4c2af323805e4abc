"""Long-running programs built on the stages: run mode (the distance sensor's loop, its triggers and
what it shows) and the guided-capture web page.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
