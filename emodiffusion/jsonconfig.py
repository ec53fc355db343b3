"""Settings as dataclasses that round-trip through JSON and refuse what they do not know.

``from_dict`` builds a dataclass from parsed JSON, recursing into nested dataclass fields; an
unknown key or a value of the wrong type is a ``ConfigError`` naming the dotted key, so a typo in
a config file is an error rather than a silently ignored setting. Every config of the package
(model, scheduler, training, baselines, augmentation) is built with it.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import fields
from typing import Any, TypeVar

class ConfigError(ValueError):
    """A config value or key that is not what the code expects."""


T = TypeVar("T")


def from_dict(cls: type[T], data: Any, where: str) -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields are built recursively."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a JSON object, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        sub = hints.get(name)
        nested = isinstance(sub, type) and dataclasses.is_dataclass(sub)
        if nested:
            kwargs[name] = from_dict(sub, value, f"{where}.{name}")
            continue
        if sub is not None and not _matches(sub, value):
            raise ConfigError(f"{where}.{name}: expected {_type_name(sub)}, got {value!r} ({type(value).__name__})")
        kwargs[name] = value
    try:
        obj = cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return obj


def _matches(hint, value) -> bool:
    """Whether a JSON value fits a field's annotation (an int is a float; a bool is not an int)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(arg, value) for arg in typing.get_args(hint))
    if hint is type(None):
        return value is None
    hint = origin or hint
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is tuple:  # JSON has no tuples
        return isinstance(value, (list, tuple))
    return not isinstance(hint, type) or isinstance(value, hint)


def _type_name(hint) -> str:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(arg) for arg in typing.get_args(hint))
    if hint is type(None):
        return "null"
    hint = origin or hint
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string",
            list: "a list", dict: "an object"}.get(hint, getattr(hint, "__name__", str(hint)))


def check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{where}: {msg}")


class JsonMixin:
    def to_json(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[arg-type]

    @classmethod
    def from_json(cls, data: dict, where: str | None = None):
        return from_dict(cls, data, where or cls.__name__)
