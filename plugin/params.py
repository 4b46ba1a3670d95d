"""Helpers for frozen parameter dataclasses: units, ranges and checked construction.

Every parameter field carries ``metadata={"unit": ..., "range": (lo, hi), "doc": ...}``.
:func:`check_ranges` validates an instance; :func:`from_mapping` builds one from a
mapping (a JSON object) and refuses unknown keys, wrong types and out-of-range values with
a one-line :class:`~nlk.plugin.errors.ProfileError`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from .errors import ProfileError


def param(default: float, unit: str, lo: float, hi: float, doc: str = "") -> Any:
    """A dataclass field with unit and inclusive range metadata."""
    return dataclasses.field(default=default, metadata={"unit": unit, "range": (lo, hi), "doc": doc})


def check_ranges(obj: Any, where: str = "") -> None:
    """Raise :class:`ProfileError` if a field of ``obj`` is not a finite number in range."""
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        lo, hi = f.metadata.get("range", (-math.inf, math.inf))
        unit = f.metadata.get("unit", "")
        prefix = f"{where}: " if where else ""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProfileError(
                f"{prefix}{cls}.{f.name} must be a number ({unit}), got {type(value).__name__} {value!r}"
            )
        if not math.isfinite(value) or not (lo <= value <= hi):
            raise ProfileError(
                f"{prefix}{cls}.{f.name} = {value!r} is out of range [{lo}, {hi}] {unit}".rstrip()
            )


def from_mapping(cls: type, data: Mapping[str, Any], where: str) -> Any:
    """Build dataclass ``cls`` from ``data``; unknown keys and bad values are errors.

    Parameters
    ----------
    cls : type
        A frozen dataclass whose fields all use :func:`param`.
    data : mapping
        Keys are field names; missing keys take the field default.
    where : str
        Location for error messages, e.g. ``"my.json: driver"``.
    """
    if not isinstance(data, Mapping):
        raise ProfileError(f"{where}: expected a JSON object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            close = sorted(names, key=lambda n: _distance(n, str(key)))[:1]
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ProfileError(f"{where}: unknown key {key!r}{hint}")
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProfileError(
                f"{where}: key {key!r} must be a number, got {type(value).__name__} {value!r}"
            )
    try:
        return cls(**{k: float(v) for k, v in data.items()})
    except ProfileError as exc:
        raise ProfileError(f"{where}: {exc}") from None


def to_mapping(obj: Any) -> dict[str, float]:
    """Field values of a parameter dataclass as a plain dict (JSON-ready)."""
    return {f.name: float(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def _distance(a: str, b: str) -> int:
    """Levenshtein distance, for 'did you mean' hints."""
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1]
