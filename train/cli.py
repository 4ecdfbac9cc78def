"""The command line of a training script, from a ``@dataclass`` of documented fields.

:func:`parse_args` builds an ``argparse`` parser from a dataclass: one ``--kebab-case`` option
per field, its help taken from the attribute docstring under the field (what tyro does, without
the dependency), booleans as ``--flag/--no-flag``. Kept apart from :mod:`train.common` (which
imports Stable-Baselines3 and torch) so that the JAX trainer starts without them.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import textwrap
import types
import typing
from typing import Any

__all__ = ["field_docs", "given_fields", "parse_args"]


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass and its bases, ``{field: text}``."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in zip(body, body[1:], strict=False):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _converter(tp: Any):
    """``(parse function, is_bool)`` for a field type (int, float, str, bool, ``X | None``)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported field type {tp!r}")
        base, _ = _converter(inner[0])
        return (lambda s: None if s.lower() in ("none", "") else base(s)), False
    if tp is bool:
        return bool, True
    if tp in (int, float, str):
        return tp, False
    raise TypeError(f"unsupported field type {tp!r}")


def parse_args(cls: type, argv: list[str] | None = None, description: str | None = None,
               prog: str | None = None):
    """Parse ``argv`` (default ``sys.argv[1:]``) into an instance of the dataclass ``cls``.

    Every field ``some_name`` becomes ``--some-name`` (booleans: ``--some-name`` /
    ``--no-some-name``), with the field default and its attribute docstring as help. ``prog``
    (the usage line's command) defaults to ``python -m <the module of cls>``.
    """
    if prog is None:
        module = cls.__module__
        if module == "__main__":  # run as python -m train.x: the module's own name
            spec = getattr(sys.modules["__main__"], "__spec__", None)
            module = spec.name if spec is not None else None
        prog = f"python -m {module}" if module else None
    return cls(**vars(_parser(cls, prog, description).parse_args(argv)))


def given_fields(cls: type, argv: list[str] | None = None) -> frozenset[str]:
    """The fields of ``cls`` that ``argv`` sets explicitly (to any value, its default too):
    for options whose derived default must follow what the user set, not what it equals."""
    parser = _parser(cls, None, None, argparse.SUPPRESS)
    return frozenset(vars(parser.parse_args(argv)))


def _parser(cls: type, prog: str | None, description: str | None,
            default: Any = None) -> argparse.ArgumentParser:
    """:func:`parse_args`' parser of ``cls`` (``default``: every option's default instead of
    its field's, e.g. ``argparse.SUPPRESS``)."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    parser = argparse.ArgumentParser(prog=prog,
                                     description=description or (cls.__doc__ or "").strip(),
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        conv, is_bool = _converter(hints[f.name])
        flag = "--" + f.name.replace("_", "-")
        help_ = docs.get(f.name, " ").replace("%", "%%")  # argparse formats help with %
        value = f.default if default is None else default
        if is_bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=value, help=help_)
        else:
            parser.add_argument(flag, dest=f.name, type=conv, default=value, help=help_,
                                metavar=f.name.upper())
    return parser


# ---------------------------------------------------------------------------------------------
# run folders and atomic writes
# ---------------------------------------------------------------------------------------------
