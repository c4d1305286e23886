"""The checks shared across layers, each refusing a value in one message that names it.
Imports nothing from acms_fmu (any module may import this one); parameter rules live beside their fields in model.params.

The split: what a value must be in general (a number that is no boolean, finite, a time > 0, a
vector of n finite numbers) is here, once, and every layer's checks use it; what a parameter
must be (its range, its unit, the reason) stays beside its field or option (``model.params``'
dataclasses, ``Integrator``, a scenario key, a CLI option), where the reader of the field
finds its rule.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class ParameterError(ValueError):
    """An invalid parameter value; the message names the parameter and the rule."""


def is_number(value: Any) -> bool:
    """An int or a float, not a bool (``True`` is no number here), finite or not."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_integer(value: Any) -> bool:
    """An int, not a bool."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_finite_number(value: Any) -> bool:
    """A finite int or float, not a bool."""
    return is_number(value) and math.isfinite(value)


def check_seconds(option: str, value: Any, positive: bool = True) -> None:
    """Refuse a time option (``--duration``, ``--step``, ...) that is given (not None) but
    is not a finite number > 0 (or >= 0 with ``positive`` False), naming the option."""
    if value is None:
        return
    if not (is_finite_number(value) and (value > 0 if positive else value >= 0)):
        raise ParameterError(
            f"{option} {value!r} is invalid: must be a finite number {'> 0' if positive else '>= 0'} (s)"
        )


def check_number(option: str, value, low: float, high: float, unit: str) -> None:
    """Refuse a numeric option (when given) that is not a finite number in [low, high]."""
    if value is not None and not (is_finite_number(value) and low <= value <= high):
        raise ParameterError(f"{option} {value!r} is invalid: must be a finite number in [{low:g}, {high:g}] {unit}")


def sized_vector(name: str, v, n: int) -> np.ndarray:
    """v as n float64 numbers (any values: a check of them comes later); a ValueError naming
    it otherwise."""
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{name} must be {n} finite numbers, got {v!r}")
    return a


def finite_vector(name: str, v, n: int) -> np.ndarray:
    """v as n finite float64 numbers; a ValueError naming it otherwise. (All are finite when
    their sum is, as an inf or NaN makes the sum one; the sum of finite numbers overflows only
    past 1e308, and is checked one by one then: the plant's inputs pass here every step, and
    numpy's isfinite and all cost ten times the sum of a short vector's list.)"""
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not (math.isfinite(sum(a.tolist())) or np.isfinite(a).all()):
        raise ValueError(f"{name} must be {n} finite numbers, got {v!r}")
    return a
