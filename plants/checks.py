"""Checks of option values shared by every package: one wording, one set of rules.

A count is an integer (an integral float such as YAML's ``7.0`` counts; a bool does not,
though Python calls ``True`` an integer); a number is a finite real (no bool, no string, no
NaN); a switch is True or False (``"no"`` or 0 would otherwise count as a truth value). Each
check returns the value in its plain type and raises ``ValueError`` naming the option and its
value otherwise. An unknown keyword is a ``TypeError``, as Python makes it for any call.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np

__all__ = ["count", "number", "fraction", "switch", "one_of", "reject_unknown_options"]


def count(value, what: str, minimum: int = 1) -> int:
    """``value`` as an ``int`` at least ``minimum``.

    Parameters
    ----------
    value :
        The option's value.
    what : str
        How the message names it, e.g. ``"controller 'pid': horizon"``.
    minimum : int
        Smallest allowed value (1: a positive integer, 0: a non-negative one).
    """
    if (isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value)
            or int(value) != value or value < minimum):
        kind = {1: "a positive integer", 0: "a non-negative integer"}.get(
            minimum, f"an integer >= {minimum}")
        raise ValueError(f"{what} must be {kind}, got {value!r}")
    return int(value)


def number(value, what: str, minimum: float = 0.0, strict: bool = False) -> float:
    """``value`` as a finite ``float`` at least ``minimum`` (above it with ``strict``).

    Parameters
    ----------
    value :
        The option's value.
    what : str
        How the message names it, e.g. ``"controller 'nonlinear-mpc': comfort_weight"``.
    minimum : float
        The bound (0: a non-negative number, or with ``strict`` a positive one).
    strict : bool
        Refuse ``minimum`` itself.
    """
    if (isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value)
            or value < minimum or (strict and value == minimum)):
        if minimum == 0.0:
            kind = "a positive number" if strict else "a non-negative number"
        else:
            kind = f"a number {'>' if strict else '>='} {minimum}"
        raise ValueError(f"{what} must be {kind}, got {value!r}")
    return float(value)


def fraction(value, what: str) -> float:
    """``value`` as a ``float`` in (0, 1]: a share of something that must not vanish.

    Parameters
    ----------
    value :
        The option's value.
    what : str
        How the message names it, e.g. ``"controller 'random': scale"``.
    """
    if (isinstance(value, bool) or not isinstance(value, Real)
            or not 0.0 < float(value) <= 1.0):
        raise ValueError(f"{what} must be in (0, 1], got {value!r}")
    return float(value)


def one_of(*choices):
    """A check that ``value`` is one of ``choices`` (compared with ``==``, strings only
    matching strings), for :func:`controllers.options.option`.

    Parameters
    ----------
    *choices
        The allowed values, listed in the message.
    """
    def check(value, what: str):
        if not any(type(value) is type(c) and value == c for c in choices):
            raise ValueError(f"{what} must be one of {list(choices)}, got {value!r}")
        return value
    return check


def switch(value, what: str) -> bool:
    """``value`` as a ``bool``; anything but True or False (numpy's included) is refused.

    Parameters
    ----------
    value :
        The option's value.
    what : str
        How the message names it, e.g. ``"datacenter-eplus: keep_output"``.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{what} must be True or False, got {value!r}")
    return bool(value)


def reject_unknown_options(kind: str, options, allowed) -> None:
    """Raise ``TypeError`` naming every keyword in ``options`` that is not in ``allowed``.

    Parameters
    ----------
    kind : str
        What was called, e.g. ``"controller 'pid'"`` or ``"datacenter-eplus"``.
    options : mapping
        The keywords given.
    allowed : iterable of str
        The keywords it takes.
    """
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise TypeError(f"{kind} got unknown option(s) {unknown}; "
                        f"valid options are {sorted(allowed)}")
