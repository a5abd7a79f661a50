"""Typed configs: dataclasses with defaults in code, YAML overrides, unknown keys rejected."""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from bagreg.errors import ConfigError

C = TypeVar("C")


def from_dict(cls: type[C], data: dict[str, Any] | None, where: str = "") -> C:
    """Builds the dataclass ``cls`` from a (nested) mapping; unknown keys, and values whose
    type is not the field's annotation (``port: "abc"``), are a ``ConfigError`` naming the key,
    the expected type and the value. Lists become tuples where a tuple is expected, ints
    floats where a float is; nested mappings become the nested dataclasses."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = set(data) - set(fields)
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {', '.join(sorted(unknown))}; "
            f"valid: {', '.join(fields)}"
        )
    kwargs = {
        name: _typed(value, hints[name], f"{where}.{name}" if where else name)
        for name, value in data.items()
    }
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where or cls.__name__}: {e}") from None


class _Mismatch(Exception):
    """A value that is not of its annotated type (turned into one ConfigError by ``_typed``)."""


def _typed(value: Any, hint: Any, key: str) -> Any:
    """``value`` checked against the annotation ``hint`` (and converted: list -> tuple,
    int -> float, mapping -> dataclass); ``ConfigError`` naming ``key`` if it does not fit."""
    try:
        return _convert(value, hint, key)
    except _Mismatch:
        hint_text = _type_name(hint)
        extra = ""
        if isinstance(value, str) and "float" in hint_text and _parses_as_float(value):
            extra = f" (YAML reads {value} as text: write it with a dot, e.g. 1.0e-3)"
        raise ConfigError(
            f"{key}: expected {hint_text}, got {value!r} ({type(value).__name__}){extra}"
        ) from None


def _convert(value: Any, hint: Any, key: str) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None:
            if type(None) in args:
                return None
            raise _Mismatch
        for arm in (a for a in args if a is not type(None)):
            try:
                return _convert(value, arm, key)
            except _Mismatch:
                continue
        raise _Mismatch
    if origin is typing.Literal:
        if value in args:
            return value
        raise _Mismatch
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if isinstance(value, dict):
            return from_dict(hint, value, key)  # its own errors name the nested key
        raise _Mismatch
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise _Mismatch
        if not args:
            return tuple(value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], key) for v in value)
        if len(args) != len(value):
            raise _Mismatch
        return tuple(_convert(v, a, key) for v, a in zip(value, args, strict=True))
    if origin is list:
        if not isinstance(value, list | tuple):
            raise _Mismatch
        return [_convert(v, args[0], key) for v in value] if args else list(value)
    if origin is dict:
        if not isinstance(value, dict):
            raise _Mismatch
        if not args:
            return dict(value)
        return {_convert(k, args[0], key): _convert(v, args[1], key) for k, v in value.items()}
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise _Mismatch
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _Mismatch
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise _Mismatch
    if hint is str:
        if isinstance(value, str):
            return value
        raise _Mismatch
    if isinstance(hint, type):
        if isinstance(value, hint):
            return value
        if isinstance(value, str):  # Path, enums and the like: built from their YAML text
            try:
                return hint(value)
            except (TypeError, ValueError):
                raise _Mismatch from None
        raise _Mismatch
    return value  # an annotation this loader does not know: left to the dataclass


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _type_name(hint: Any) -> str:
    """``int``, ``tuple[float, float, float]``, ``str | None``: the annotation as written."""
    if isinstance(hint, type) and not typing.get_args(hint):
        return hint.__name__
    return str(hint).replace("typing.", "").replace("NoneType", "None")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, YAML-ready mapping of a config (tuples become lists)."""

    def conv(v: Any) -> Any:
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    return conv(dataclasses.asdict(cfg))


def load_yaml(
    cls: type[C], path: str | os.PathLike | None, overrides: dict[str, Any] | None = None
) -> C:
    """The config ``cls`` with the overrides of a YAML file (or the defaults if ``None``),
    then ``overrides`` (command-line flags that were given) on top of the file's keys."""
    if path is None:
        return from_dict(cls, overrides or {})
    data = read_yaml_mapping(path)
    return from_dict(cls, {**data, **(overrides or {})}, Path(path).name)


def read_yaml_mapping(path: str | os.PathLike) -> dict[str, Any]:
    """A YAML file's top-level mapping (``{}`` for an empty file); an unreadable file, bad
    YAML or another top-level type is a ``ConfigError`` naming the file."""
    import yaml

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the config ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the config must be a mapping of keys to values")
    return data
