"""The project's errors and the validators every layer uses (no ROS, numpy only).

Every refusal of input is a :class:`FliptailError`: it says what was wrong, what is allowed, and
changes nothing. The command line and the nodes catch only this base, so that a bug (any other
exception) still shows its traceback. Subclasses say where the input was refused:

* :class:`ModelError` (a body or matrix), :class:`AssumptionViolation` (Assumption 2.1),
* :class:`ConfigError` (files, command-line arguments, environment),
* :class:`DivergenceError` (a simulated state left its envelope or became non-finite).

The controller side's own refusals live with their layer: :class:`~fliptail_control.theory.errors.InfeasibleTarget`
and :class:`~fliptail_control.theory.errors.GainError` beside the design and law (12),
:class:`~fliptail_control.runs.errors.BagError` beside the bags.

The validators take the name of the value, so every message names what it refuses; ``error``
chooses the subclass raised.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Arrays of real numbers (float64 in practice; numpy's operations are typed as returning any floating kind).
FloatArray = NDArray[np.floating[Any]]


class FliptailError(ValueError):
    """Refused input: the message says what was wrong and what is allowed."""


class ModelError(FliptailError):
    """A model was built from inconsistent data (shapes, non-finite numbers, out-of-range parameters)."""


class AssumptionViolation(FliptailError):
    """Assumption 2.1 fails; ``item`` names the failing item ('a' to 'e')."""

    def __init__(self, item: str, reason: str) -> None:
        self.item = item
        self.reason = reason
        super().__init__(f"Assumption 2.1({item}) fails: {reason}")






class ConfigError(FliptailError):
    """A parameter file, scenario, command-line argument or environment variable is malformed."""




class DivergenceError(FliptailError):
    """A simulated state became non-finite or left its declared envelope (``t``: when, s, if known)."""

    def __init__(self, message: str, t: float | None = None) -> None:
        super().__init__(message)
        self.t = t


E = TypeVar("E", bound=FliptailError)


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def number(name: str, value: object, error: type[FliptailError] = FliptailError) -> float:
    """``value`` as a float (a real number, not a bool or a string)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f"{name} must be a number, got {value!r}")
    return float(value)


def finite(name: str, value: object, unit: str = "", error: type[FliptailError] = FliptailError) -> float:
    """A finite number."""
    x = number(name, value, error)
    if not math.isfinite(x):
        raise error(f"{name} must be a finite number{_unit(unit)}, got {value!r}")
    return x


def positive(name: str, value: object, unit: str = "", error: type[FliptailError] = FliptailError) -> float:
    """A finite number > 0."""
    x = number(name, value, error)
    if not (math.isfinite(x) and x > 0.0):
        raise error(f"{name} must be a finite number > 0{_unit(unit)}, got {value!r}")
    return x


def nonnegative(name: str, value: object, unit: str = "", error: type[FliptailError] = FliptailError) -> float:
    """A finite number ≥ 0."""
    x = number(name, value, error)
    if not (math.isfinite(x) and x >= 0.0):
        raise error(f"{name} must be a finite number ≥ 0{_unit(unit)}, got {value!r}")
    return x


def in_range(
    name: str,
    value: object,
    lo: float,
    hi: float,
    unit: str = "",
    error: type[FliptailError] = FliptailError,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """A finite number in [lo, hi] (``lo_open``/``hi_open`` exclude the bounds)."""
    x = number(name, value, error)
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise error(f"{name} must be a finite number in {interval}{_unit(unit)}, got {value!r}")
    return x


def integer(
    name: str, value: object, lo: int | None = None, hi: int | None = None, error: type[FliptailError] = FliptailError
) -> int:
    """A whole number (an int, or a float with no fraction) in [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f"{name} must be a whole number, got {value!r}")
    if isinstance(value, (float, np.floating)) and not (math.isfinite(value) and float(value).is_integer()):
        raise error(f"{name} must be a whole number, got {value!r}")
    k = int(value)
    if (lo is not None and k < lo) or (hi is not None and k > hi):
        bounds = f"≥ {lo}" if hi is None else (f"≤ {hi}" if lo is None else f"in {lo}..{hi}")
        raise error(f"{name} must be a whole number {bounds}, got {value!r}")
    return k


S = TypeVar("S", bound=str)


def choice(name: str, value: object, choices: Sequence[S], error: type[FliptailError] = FliptailError) -> S:
    """One of ``choices`` (strings)."""
    for c in choices:
        if value == c:
            return c
    raise error(f"{name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")


def finite_array(name: str, value: ArrayLike, error: type[FliptailError] = FliptailError) -> FloatArray:
    """A float array with no NaN or infinity (a copy)."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must hold numbers, got {value!r}") from exc
    if not np.all(np.isfinite(a)):
        raise error(f"{name} contains NaN or infinity")
    return a


def square_matrix(name: str, value: ArrayLike, n: int | None = None, error: type[FliptailError] = FliptailError) -> FloatArray:
    """A finite n x n matrix (any n ≥ 1 when ``n`` is None), read-only."""
    a = np.array(value, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise error(f"{name} must be a square matrix, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise error(f"{name} must be {n}x{n} like J, got shape {a.shape}")
    a = finite_array(name, a, error)
    a.setflags(write=False)
    return a


def matrix(name: str, values: ArrayLike, rows: int, cols: int, error: type[FliptailError] = FliptailError) -> FloatArray:
    """A finite rows x cols matrix from a flat (row-major) or shaped array."""
    a = finite_array(name, values, error)
    if a.size != rows * cols:
        raise error(f"{name} must have {rows}x{cols} = {rows * cols} entries, got {a.size}")
    return a.reshape(rows, cols)


def vector(name: str, values: ArrayLike, length: int, error: type[FliptailError] = FliptailError) -> FloatArray:
    """A finite vector of the given length."""
    a = finite_array(name, values, error).ravel()
    if a.size != length:
        raise error(f"{name} must have {length} entries, got {a.size}")
    return a


def increasing_pair(name: str, pair: Iterable[object], unit: str = "", error: type[FliptailError] = FliptailError) -> tuple[float, float]:
    """(lo, hi) with 0 < lo < hi, both finite."""
    items = list(pair)
    if len(items) != 2:
        raise error(f"{name} must be two numbers (low, high), got {items!r}")
    lo, hi = (positive(f"{name} bound", x, unit, error) for x in items)
    if lo >= hi:
        raise error(f"{name} must be increasing (low < high), got ({lo:g}, {hi:g})")
    return lo, hi
