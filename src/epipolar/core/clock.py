"""Time stamps as files hold them: UTC, whole milliseconds."""

from __future__ import annotations

from datetime import UTC, datetime

from epipolar.core.errors import InputError

__all__ = ["utc_ms"]


def utc_ms(t: datetime | None = None) -> datetime:
    """A UTC time with whole milliseconds (now, unless ``t`` is given).

    Raises
    ------
    InputError
        If ``t`` has no time zone.
    """
    t = datetime.now(UTC) if t is None else t
    if t.tzinfo is None:
        raise InputError("time: expected a time with a time zone (UTC)")
    t = t.astimezone(UTC)
    return t.replace(microsecond=t.microsecond // 1000 * 1000)
