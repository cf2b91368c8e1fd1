"""Declarative checks of config fields: every field of a mission config has a rule, checked at
construction, whose error names the field, the value and what is allowed.

A config class lists its rules in ``RULES`` (field name -> rule); :func:`validate_fields` merges
the ``RULES`` of the class and its bases and checks every dataclass field, so a field without a
rule is itself an error (a new field cannot slip through unchecked). Rules are small callables
``rule(value) -> str | None`` returning what is wrong (None: fine), with a ``doc`` naming what is
allowed.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

__all__ = ["validate_fields", "real", "integer", "boolean", "choice", "text", "optional", "point",
           "box", "points", "segments", "timed", "pair", "positive", "rule", "nonempty_tuple"]


class _Rule:
    def __init__(self, doc, check):
        self.doc, self._check = doc, check

    def __call__(self, v):
        return None if self._check(v) else self.doc


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def real(lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False) -> _Rule:
    """A finite real number in [lo, hi] (open ends by flag)."""
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    if (lo, hi) == (-math.inf, math.inf):
        doc = "a finite number"
    elif hi == math.inf:
        doc = f"a finite number {'>' if lo_open else '>='} {lo:g}"
    elif lo == -math.inf:
        doc = f"a finite number {'<' if hi_open else '<='} {hi:g}"
    else:
        doc = f"a number in {left}{lo:g}, {hi:g}{right}"

    def check(v):
        if not _is_real(v) or not math.isfinite(v):
            return False
        return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)

    return _Rule(doc, check)


def positive() -> _Rule:
    """A finite number > 0."""
    return real(0.0, lo_open=True)


def rule(doc, check) -> _Rule:
    """A custom rule: ``check(value)`` True when allowed; ``doc`` says what is."""
    return _Rule(doc, check)


def integer(lo=0, hi=None) -> _Rule:
    """An integer (not a bool) >= lo (and <= hi)."""
    doc = f"an integer >= {lo}" + (f" and <= {hi}" if hi is not None else "")
    return _Rule(doc, lambda v: isinstance(v, (numbers.Integral,)) and not isinstance(v, (bool, np.bool_))
                 and v >= lo and (hi is None or v <= hi))


def boolean() -> _Rule:
    """True or False."""
    return _Rule("True or False", lambda v: isinstance(v, (bool, np.bool_)))


def choice(*values) -> _Rule:
    """One of ``values``."""
    return _Rule(f"one of {list(values)}", lambda v: isinstance(v, str) and v in values)


def text() -> _Rule:
    """A string (its allowed values are checked where they are known)."""
    return _Rule("a string", lambda v: isinstance(v, str))


def optional(rule) -> _Rule:
    """None or what ``rule`` allows."""
    return _Rule(f"None or {rule.doc}", lambda v: v is None or rule(v) is None)


def _tuple_of(v, n):
    if isinstance(v, (str, bytes, dict, set, frozenset)):  # iterable, but not a sequence of values
        return None
    try:
        t = tuple(v)
    except TypeError:
        return None
    return t if n is None or len(t) == n else None


def pair(rule) -> _Rule:
    """Two values, each allowed by ``rule``."""
    return _Rule(f"two values, each {rule.doc}",
                 lambda v: (t := _tuple_of(v, 2)) is not None and all(rule(x) is None for x in t))


def point() -> _Rule:
    """A point (x, y) of finite numbers (m)."""
    return pair(real())


def box() -> _Rule:
    """A rectangle (xmin, ymin, xmax, ymax) of finite numbers with xmin < xmax and ymin < ymax."""
    fin = real()

    def check(v):
        t = _tuple_of(v, 4)
        return t is not None and all(fin(x) is None for x in t) and t[0] < t[2] and t[1] < t[3]

    return _Rule("(xmin, ymin, xmax, ymax), finite, xmin < xmax and ymin < ymax", check)


def points() -> _Rule:
    """A sequence of points (x, y), finite (may be empty)."""
    pt = point()
    return _Rule("a sequence of points (x, y) of finite numbers",
                 lambda v: (t := _tuple_of(v, None)) is not None and all(pt(x) is None for x in t))


def nonempty_tuple(item) -> _Rule:
    """A non-empty tuple or list whose every entry ``item`` allows."""
    return _Rule(f"a non-empty tuple of {item.doc}",
                 lambda v: isinstance(v, (tuple, list)) and len(v) > 0
                 and all(item(x) is None for x in v))


def segments() -> _Rule:
    """A sequence of segments ((x, y), (x, y)), finite (may be empty)."""
    seg = pair(point())
    return _Rule("a sequence of segments ((x, y), (x, y)) of finite numbers",
                 lambda v: (t := _tuple_of(v, None)) is not None and all(seg(x) is None for x in t))


def timed(value_rule, increasing=True, nonempty=False) -> _Rule:
    """A sequence of (time s >= 0, value) entries, times increasing (if ``increasing``)."""
    t_rule = real(0.0)

    def check(v):
        t = _tuple_of(v, None)
        if t is None or (nonempty and not t):
            return False
        for e in t:
            e = _tuple_of(e, 2)
            if e is None or t_rule(e[0]) is not None or value_rule(e[1]) is not None:
                return False
        times = [e[0] for e in t]
        return not increasing or all(b > a for a, b in zip(times, times[1:]))

    order = ", times increasing" if increasing else ""
    return _Rule(f"a sequence of (time s >= 0, {value_rule.doc}){order}"
                 + (", not empty" if nonempty else ""), check)


def validate_fields(cfg) -> None:
    """Check every dataclass field of ``cfg`` against the ``RULES`` of its class and bases;
    raises ``ValueError`` naming the field, its value and what is allowed (and for a field with
    no rule, that it has none)."""
    rules = {}
    for klass in reversed(type(cfg).__mro__):
        rules.update(vars(klass).get("RULES", {}))
    for f in dataclasses.fields(cfg):
        rule = rules.get(f.name)
        if rule is None:
            raise ValueError(f"{f.name}: {type(cfg).__name__} declares no rule for this field "
                             f"(add it to RULES)")
        v = getattr(cfg, f.name)
        wrong = rule(v)
        if wrong is not None:
            raise ValueError(f"{f.name}: expected {wrong}, got {v!r}")


def check_reset_options(options, strict: bool = True, settings=()) -> None:
    """Refuse what no nsb_gym env reads in ``reset(options=...)``.

    The envs take no reset options (a mission's settings are constructor kwargs): a non-dict,
    ``reset_mask`` and, with ``strict``, any key are a ValueError naming it (None and ``{}``
    pass). ``strict=False`` (the PettingZoo envs: PettingZoo's own API test resets with
    ``{"options": 1}`` and expects it accepted) refuses only the keys that name a constructor
    setting (``settings``, e.g. ``n_robots``), the likely mistake, and ignores the others.
    """
    if options is None:
        return
    if not isinstance(options, dict):
        raise ValueError(f"options: expected None or a dict, got {type(options).__name__} "
                         f"{options!r}")
    if "reset_mask" in options:
        raise ValueError("options['reset_mask']: not supported; nsb_gym's batched envs reset "
                         "ended envs themselves (autoreset), or on reset_done() with "
                         "AutoresetMode.NEXT_STEP")
    bad = sorted(map(str, options)) if strict else sorted(k for k in options if k in settings)
    if bad:
        raise ValueError(f"options: unknown reset option(s) {bad}; nsb_gym's envs take none "
                         f"(a mission's settings are given at construction, e.g. "
                         f"gym.make(id, variant=..., n_robots=...))")
