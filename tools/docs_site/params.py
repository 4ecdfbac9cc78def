"""A scenario's parameters as the code states them: default, checked range and meaning.

The valid range of a parameter is read from the validation itself rather than written twice:
while a ``Params`` class is constructed, every call to the validators of
:mod:`swarm_marl.core._validate` (``check_int``, ``check_real``, ``check_choice``) is recorded
with the parameter name and the bounds it enforces. The class is constructed twice, with its
defaults and then with every resolved value given explicitly (so the checks that only run on
an explicit value, e.g. ``max_neighbors`` or ``field_half_width``, run too). A bound that
depends on other parameters is the one in force at the defaults (``max_neighbors`` in
``[0, n - 1]`` reads ``[0, 9]`` at ``n_agents=10``); the meaning column, from the class's
``Args:`` docstring, gives the rule.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
import sys
import typing
from dataclasses import dataclass

from tools.docs_site.rst import args_section, inline

__all__ = ["ParamRow", "param_rows"]

_CHECKS = ("check_int", "check_real", "check_choice")


@dataclass(frozen=True)
class ParamRow:
    """One row of a scenario's parameter table."""

    name: str
    default: str
    valid: str
    meaning: str


@contextlib.contextmanager
def _recorded_checks():
    """Record ``(check, name, kwargs/choices)`` for every validator call, from whichever module
    imported the validator (a scenario written outside ``swarm_marl`` included)."""
    from swarm_marl.core import _validate

    calls: list[tuple[str, str, dict]] = []
    originals = {n: getattr(_validate, n) for n in _CHECKS}

    def recorder(kind, fn):
        def call(name, value, *args, **kwargs):
            calls.append((kind, name, {"choices": args[0]} if args else dict(kwargs)))
            return fn(name, value, *args, **kwargs)
        return call

    patched = []
    for mod in list(sys.modules.values()):  # every module that imported a validator by name
        if mod is None or not hasattr(mod, "__dict__"):
            continue
        for kind, fn in originals.items():
            if vars(mod).get(kind) is fn:
                patched.append((mod, kind, fn))
                setattr(mod, kind, recorder(kind, fn))
    try:
        yield calls
    finally:
        for mod, kind, fn in patched:
            setattr(mod, kind, fn)


_PI_FRACTIONS = {math.pi: "π", math.pi / 2: "π/2", math.pi / 4: "π/4"}


def _num(x) -> str:
    """A bound or a value as a reader writes it: 1e9, 1e-9, π/4, 0.3, 6.866."""
    if not isinstance(x, float):
        return str(x)
    if x in _PI_FRACTIONS:
        return _PI_FRACTIONS[x]
    if x.is_integer() and abs(x) < 1e5:
        return str(int(x))
    if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-4):
        return re.sub(r"e([+-])0*(\d)", lambda m: "e" + m.group(1).replace("+", "") + m.group(2),
                      f"{x:.4g}")
    return f"{x:.4g}"


def _value(v) -> str:
    """A parameter value for the table: floats through :func:`_num`, tuples element-wise."""
    if isinstance(v, float):
        return f"{v:.1f}" if v.is_integer() and abs(v) < 1e5 else _num(v)
    if isinstance(v, tuple) and all(isinstance(e, (int, float)) for e in v):
        return "(" + ", ".join(_value(e) for e in v) + ("," if len(v) == 1 else "") + ")"
    return repr(v)


def _describe(kind: str, spec: dict) -> str:
    if kind == "check_choice":
        return "one of " + ", ".join(f"`{c!r}`" for c in spec["choices"])
    low, high = spec.get("low"), spec.get("high")
    if kind == "check_int":
        if low is not None and high is not None:
            return f"integer in [{_num(low)}, {_num(high)}]"
        if low is not None:
            return f"integer ≥ {_num(low)}"
        return f"integer ≤ {_num(high)}" if high is not None else "integer"
    if low is None and high is None:
        return "finite real"
    left = "(" if spec.get("low_open") or low is None else "["
    right = ")" if spec.get("high_open") or high is None else "]"
    lo = "−∞" if low is None else _num(low)
    hi = "∞" if high is None else _num(high)
    return f"real in {left}{lo}, {hi}{right}"


def _field_of(check_name: str) -> str:
    """``disc_radius_range[0]`` and ``path_obstacle.radius`` belong to their parameter."""
    return check_name.split("[", 1)[0].split(".", 1)[0]


def _checked(cls) -> dict[str, list[str]]:
    """``{parameter: [range, ...]}`` from the validator calls of two constructions of ``cls``."""
    found: dict[str, dict[str, str]] = {}

    def note(calls):
        for kind, name, spec in calls:
            field = _field_of(name)
            label = name[len(field):]
            found.setdefault(field, {})[label] = _describe(kind, spec)

    with _recorded_checks() as calls:
        params = cls()
    note(calls)
    explicit = {f.name: getattr(params, f.name) for f in dataclasses.fields(cls)
                if getattr(params, f.name) is not None}
    with contextlib.suppress(ValueError, TypeError), _recorded_checks() as calls:
        cls(**explicit)
    note(calls)
    out = {}
    for field, labels in found.items():
        texts = set(labels.values())
        if len(labels) > 2 and len(texts) == 1 and all(k.startswith("[") for k in labels):
            out[field] = [f"each entry: {texts.pop()}"]  # e.g. every reward weight
        else:
            out[field] = [text if not label else f"`{label}` {text}" for label, text in labels.items()]
    return out


def _is_bool(cls, name: str) -> bool:
    hints = typing.get_type_hints(cls)
    return hints.get(name) in (bool, bool | None)


def _short(value) -> str | None:
    text = repr(value)
    return text if len(text) <= 40 else None


def param_rows(cls) -> list[ParamRow]:
    """Every field of the ``Params`` dataclass ``cls``, in declaration order, as a table row."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        docs.update(args_section(klass.__doc__ or ""))
    checked = _checked(cls)
    resolved = cls()
    rows = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = None
        shown = f"`{_value(default)}`"
        now = getattr(resolved, f.name)
        if default is None and now is not None and _short(now):
            shown += f" (→ `{_value(now)}`)"
        if f.name in checked:
            valid = "; ".join(checked[f.name])
        elif _is_bool(cls, f.name):
            valid = "`True` or `False`"
        else:
            valid = "see meaning"
        rows.append(ParamRow(f.name, shown, valid, inline(docs.get(f.name, ""))))
    return rows
