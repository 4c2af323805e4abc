"""The door to the 0.1 module paths, free until one is used.

``import epipolar`` puts a finder at the end of ``sys.meta_path`` that the import system asks only
for a name no real module has; only then is :mod:`epipolar._compat` (the table of moved names and
its loader) imported. Package-level names that moved (``epipolar.stereo.calibrate_stereo``) go
the same way through :func:`with_moved_names`.
"""

from __future__ import annotations

import sys

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing: this module loads with ``import epipolar``
if TYPE_CHECKING:
    from collections.abc import Callable
    from typing import Any

__all__ = ["install", "with_moved_names"]


class _OldPathFinder:
    """A meta-path finder for ``epipolar.<old module>``; it loads the table when first asked."""

    @staticmethod
    def find_spec(fullname: str, path: Any = None, target: Any = None) -> Any:
        if not fullname.startswith("epipolar.") or fullname.count(".") != 1:
            return None
        from epipolar._compat import old_module_spec

        return old_module_spec(fullname)


def install() -> None:
    """Let the 0.1 module paths import (called once by ``epipolar/__init__``)."""
    if _OldPathFinder not in sys.meta_path:
        sys.meta_path.append(_OldPathFinder)


def with_moved_names(package: str, getattr_: Callable[[str], Any]) -> Callable[[str], Any]:
    """Wrap a package's ``__getattr__`` so that 0.1 names that moved out of it still resolve (with a
    DeprecationWarning); the table is read only for a name the package does not have."""
    def __getattr__(name: str) -> Any:
        try:
            return getattr_(name)
        except AttributeError:
            from epipolar._compat import moved_attribute

            return moved_attribute(package, name)

    return __getattr__
