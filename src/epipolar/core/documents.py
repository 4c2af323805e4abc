"""JSON and YAML documents parsed with bounds, so that a small hostile file is refused small.

PyYAML's ``safe_load`` expands aliases without limit: nine levels of ``&a [*b, *b, ...]``
("billion laughs") in a file of a kilobyte build gigabytes of lists. Camera, board and
calibration files never need aliases, so :func:`parse_yaml` refuses them, refuses a key
given twice in one mapping (YAML would keep the last one silently) and refuses nesting
deeper than :data:`MAX_DEPTH`. :func:`parse_json` turns nesting too deep for the parser
into the same one-line :class:`~epipolar.core.errors.FileFormatError`.
"""

from __future__ import annotations

import functools
import json
from typing import Any

from epipolar.core.checks import describe_value
from epipolar.core.errors import FileFormatError

__all__ = ["MAX_DEPTH", "parse_json", "parse_yaml"]


#: Deepest nesting of lists and mappings read. The project's files nest a handful of levels.
MAX_DEPTH = 64


class _Refused(Exception):
    """Raised inside the YAML loader; turned into a FileFormatError naming the file."""


@functools.cache
def _loader_class() -> type:
    import yaml

    class BoundedLoader(yaml.SafeLoader):  # type: ignore[misc]  # PyYAML ships no types
        """SafeLoader without aliases, without repeated keys, and with bounded nesting."""

        _depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.AliasEvent):
                event = self.peek_event()
                line = event.start_mark.line + 1 if event.start_mark is not None else "?"
                raise _Refused(f"line {line}: a YAML alias (*{event.anchor}); epipolar reads files without "
                               "anchors and aliases (write each value out)")
            self._depth += 1
            try:
                if self._depth > MAX_DEPTH:
                    raise _Refused(f"nested more than {MAX_DEPTH} levels deep")
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            if isinstance(node, yaml.MappingNode):
                seen: set[Any] = set()
                for key_node, _ in node.value:
                    if not isinstance(key_node, yaml.ScalarNode):
                        continue
                    key = key_node.value
                    if key in seen:
                        raise _Refused(f"line {key_node.start_mark.line + 1}: the key {describe_value(key)} is "
                                       "given twice; keep one")
                    seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return BoundedLoader


def parse_yaml(text: str, where: str) -> Any:
    """Parse YAML like ``yaml.safe_load``, refusing aliases, repeated keys and deep nesting.

    Parameters
    ----------
    text : str
    where : str
        What is being read, for messages (``"board file 'b.yaml'"``).

    Raises
    ------
    FileFormatError
        ``"{where}: not valid YAML (line L, column C): ..."``, or what was refused.
    """
    import yaml

    try:
        return yaml.load(text, Loader=_loader_class())  # noqa: S506 - a SafeLoader, with bounds
    except _Refused as exc:
        raise FileFormatError(f"{where}: {exc}") from None
    except RecursionError:
        raise FileFormatError(f"{where}: nested too deeply to read") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise FileFormatError(f"{where}: not valid YAML{at}: {str(problem)[:200]}") from None


def _depth_ok(value: Any) -> bool:
    """Whether ``value`` nests at most MAX_DEPTH levels (iteratively: no recursion to exhaust)."""
    stack = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, dict):
            v = list(v.values())
        if isinstance(v, list):
            if depth > MAX_DEPTH:
                return False
            stack.extend((x, depth + 1) for x in v if isinstance(x, (list, dict)))
    return True


def parse_json(text: str, where: str) -> Any:
    """Parse JSON, refusing nesting deeper than :data:`MAX_DEPTH` in one line, never a traceback.

    Raises
    ------
    FileFormatError
        When the document nests too deeply.
    json.JSONDecodeError
        When it is not JSON (the caller knows what hint to add).
    """
    try:
        data = json.loads(text)
    except RecursionError:
        raise FileFormatError(f"{where}: nested too deeply to read (more than {MAX_DEPTH} levels)") from None
    if not _depth_ok(data):
        raise FileFormatError(f"{where}: nested more than {MAX_DEPTH} levels deep, which no epipolar file is")
    return data
