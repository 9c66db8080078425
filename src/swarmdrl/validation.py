"""Strict construction of dataclasses from untrusted mappings (config files, ``make`` kwargs).

Every user-facing parameter set in swarmdrl (environment parameters, algorithm
hyper-parameters, run settings) is a dataclass whose fields carry their allowed range in
``field(metadata=...)``. :func:`build` turns a plain mapping into such a dataclass and
fails at once with a message that names the field and what is allowed, so a typo in a
config never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal, TypeVar, Union, get_args, get_origin

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


class ConfigError(ValueError):
    """A configuration value or key is invalid. The message names the field."""


def param(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with an allowed numeric range (for a list: of each item) and a
    one-line description."""
    meta = {"ge": ge, "gt": gt, "le": le, "lt": lt, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def close_matches_hint(key: str, valid: list[str]) -> str:
    """``"; did you mean 'x'?"`` when a close valid key exists, else ``""``."""
    close = difflib.get_close_matches(key, valid, n=3, cutoff=0.6)
    if not close:
        return ""
    return "; did you mean " + " or ".join(repr(c) for c in close) + "?"


def unknown_key_error(where: str, key: str, valid: list[str]) -> ConfigError:
    return ConfigError(
        f"{where}: unknown key {key!r}{close_matches_hint(key, valid)} "
        f"(valid keys: {', '.join(sorted(valid))})"
    )


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) for a in get_args(tp))
    if origin in (list, tuple):
        args = [a for a in get_args(tp) if a is not Ellipsis]
        return f"a list of {_describe(args[0])}" if args else "a list"
    if tp is type(None):
        return "none"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against type ``tp``; return it (ints widened to float where asked)."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Literal:
        if value in get_args(tp):
            return value
        raise ConfigError(f"{where}: got {value!r}, allowed: {_describe(tp)}")
    if origin in (Union, types.UnionType):
        arms = [a for a in get_args(tp) if a is not type(None)]
        if value is None and len(arms) < len(get_args(tp)):
            return None
        if len(arms) == 1:  # X | None: X's own, more precise, error
            return _coerce(value, arms[0], where)
        for arg in get_args(tp):
            try:
                return _coerce(value, arg, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: got {value!r}, allowed: {_describe(tp)}")
    if tp is type(None):
        if value is None:
            return None
        raise ConfigError(f"{where}: got {value!r}, allowed: none")
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: got {value!r}, allowed: {_describe(tp)}")
        args = [a for a in get_args(tp) if a is not Ellipsis]
        item_tp = args[0] if args else Any
        items = [_coerce(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):  # a class (a hint is no instance)
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table of {tp.__name__} fields, got {value!r}")
        return build(tp, value, where)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
            return int(value)  # 1e6 in a config means the integer 1000000
    elif tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(value):  # TOML has inf and nan; no parameter means them
                raise ConfigError(f"{where}: got {value!r}, allowed: a finite number")
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is dict or get_origin(tp) is dict:
        if isinstance(value, Mapping):
            return dict(value)
    else:
        return value
    raise ConfigError(f"{where}: got {value!r} ({type(value).__name__}), allowed: {_describe(tp)}")


def _check_range(value: Any, meta: Mapping[str, Any], where: str) -> None:
    if isinstance(value, list | tuple):  # a list field's range applies to each item
        for i, v in enumerate(value):
            _check_range(v, meta, f"{where}[{i}]")
        return
    if not isinstance(value, int | float) or isinstance(value, bool):
        return
    bounds = []
    ok = True
    for key, sym, test in (
        ("ge", ">=", lambda v, b: v >= b),
        ("gt", ">", lambda v, b: v > b),
        ("le", "<=", lambda v, b: v <= b),
        ("lt", "<", lambda v, b: v < b),
    ):
        bound = meta.get(key)
        if bound is not None:
            bounds.append(f"{sym} {bound}")
            ok = ok and test(value, bound)
    if not ok:
        raise ConfigError(f"{where}: got {value!r}, allowed: {' and '.join(bounds)}")


def build(cls: type[T], data: Mapping[str, Any] | None, where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating keys, types and ranges.

    Args:
        cls: a dataclass whose fields may carry ``ge/gt/le/lt`` metadata (see :func:`param`).
        data: the user's values; missing keys take the dataclass defaults.
        where: a dotted prefix naming the section, used in error messages.

    Raises:
        ConfigError: unknown key (with close valid keys), wrong type or out of range.
    """
    data = dict(data or {})
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = typing.get_type_hints(cls)
    prefix = f"{where}." if where else ""
    for key in data:
        if key not in fields:
            raise unknown_key_error(where or "config", key, list(fields))
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{prefix}{name}: required, allowed: {_describe(hints[name])}")
            continue
        value = _coerce(data[name], hints[name], prefix + name)
        _check_range(value, f.metadata, prefix + name)
        kwargs[name] = value
    obj = cls(**kwargs)
    post = getattr(obj, "validate", None)
    if callable(post):
        post(where or cls.__name__)
    return obj


def describe_fields(cls: type) -> list[tuple[str, str, Any, str]]:
    """``(name, type, default, doc)`` for each field: for help texts and docs."""
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        rows.append((f.name, _describe(hints[f.name]), default, f.metadata.get("doc", "")))
    return rows
