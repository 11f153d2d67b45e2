"""Argument checks at construction time, one wording for the whole library.

Each check raises ``ValueError`` naming the argument and the value it got, so that a
message reads ``"fit_steps must be an int >= 1, got 0"`` wherever the argument was
given (a factory option, a ``tune`` keyword, a sweep flag). A bool is never a number
here, although Python counts it as one.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

__all__ = [
    "check_at_most",
    "check_choice",
    "check_int",
    "check_non_negative",
    "check_positive",
    "check_probability",
    "is_int",
]


def is_int(value: object) -> bool:
    """``value`` is an integer (a Python or NumPy int), not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_int(name: str, value: object, low: int, *, optional: bool = False) -> None:
    """``value`` is an int ``>= low`` (or ``None`` where ``optional``).

    Raises:
        ValueError: ``"{name} must be an int >= {low}[ or None], got {value!r}"``.
    """
    if optional and value is None:
        return
    if not is_int(value) or value < low:
        alternative = " or None" if optional else ""
        raise ValueError(f"{name} must be an int >= {low}{alternative}, got {value!r}")


def check_positive(name: str, value: object) -> None:
    """``value`` is a finite real number ``> 0``.

    Raises:
        ValueError: ``"{name} must be a finite number > 0, got {value!r}"``.
    """
    if not (_is_real(value) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def check_non_negative(name: str, value: object) -> None:
    """``value`` is a finite real number ``>= 0``.

    Raises:
        ValueError: ``"{name} must be a finite number >= 0, got {value!r}"``.
    """
    if not (_is_real(value) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def check_probability(name: str, value: object, *, zero: bool = False) -> None:
    """``value`` is a real number in ``(0, 1)``, or in ``[0, 1)`` with ``zero=True``.

    Raises:
        ValueError: ``"{name} must be a number in (0, 1), got {value!r}"``.
    """
    low_ok = _is_real(value) and (value >= 0 if zero else value > 0)
    if not (low_ok and value < 1):
        interval = "[0, 1)" if zero else "(0, 1)"
        raise ValueError(f"{name} must be a number in {interval}, got {value!r}")


def check_at_most(name: str, value: int, limit_name: str, limit: int) -> None:
    """``value <= limit``, where ``limit`` is the value of the argument ``limit_name``.

    Raises:
        ValueError: ``"{name} must be <= {limit_name} ({limit}), got {value!r}"``.
    """
    if value > limit:
        raise ValueError(f"{name} must be <= {limit_name} ({limit}), got {value!r}")


def check_choice(name: str, value: object, choices: Sequence[str]) -> None:
    """``value`` is one of ``choices``.

    Raises:
        ValueError: ``"{name} must be one of {a, b, ...}, got {value!r}"``.
    """
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
