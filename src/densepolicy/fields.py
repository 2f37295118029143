"""One coercion from plain mappings (YAML, JSON) to typed dataclasses, for every setting of the package.

A field's type comes from its annotation, its range from its metadata (`at_least(1)`,
`fraction()`), its meaning from the docstring under it. `build(cls, data, "train")` rejects
unknown keys, missing required keys, wrong types and out-of-range values with one `SettingsError`
line that names the key path, e.g.

    train.seeds: expected a non-empty list of integers, got []

Cross-field rules live in each dataclass's `__post_init__` and fail the same way (`fail`).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import re
import types
import typing
from collections.abc import Mapping

_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


class SettingsError(ValueError):
    """A setting that cannot be used; the message is one line starting with the key path."""


def fail(path: str, message: str) -> typing.NoReturn:
    raise SettingsError(f"{path}: {message}")


def at_least(minimum: float) -> dict:
    """Field metadata: a number >= minimum."""
    return {"min": minimum}


def positive() -> dict:
    """Field metadata: a number > 0."""
    return {"above": 0}


def fraction() -> dict:
    """Field metadata: a probability in [0, 1)."""
    return {"min": 0.0, "below": 1.0, "words": "a probability in [0, 1)"}


def nonempty() -> dict:
    """Field metadata: a list with at least one element."""
    return {"nonempty": True}


def choices(*allowed) -> dict:
    """Field metadata: one of the given strings, or one key of a registry mapping (read when checked, so
    entries registered later count)."""
    return {"choices": allowed[0] if len(allowed) == 1 and isinstance(allowed[0], Mapping) else allowed}


def resolve(path: str):
    """The object a `module:attribute` path names (registries point at classes this way, so that
    reading a registry imports neither torch nor a simulator)."""
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def one_of(path: str, value, allowed) -> None:
    if value not in allowed:
        fail(path, f"unknown value {value!r}; expected one of {', '.join(map(str, allowed))}")


def build(cls: type, data, path: str = ""):
    """Instance of dataclass `cls` from a mapping (None: all defaults); instances pass through."""
    if isinstance(data, cls):
        return data
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        fail(path or cls.__name__, f"expected a mapping of {', '.join(_field_names(cls))}, got {_shown(data)}")
    values, hints = convert_fields(cls, data, path), field_types(cls)
    for field in dataclasses.fields(cls):
        missing = field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING
        if field.init and field.name not in values and missing:
            fail(_join(path, field.name), f"missing; expected {describe(hints[field.name], field.metadata)}")
    return cls(**values)


def convert_fields(cls: type, data: Mapping, path: str = "") -> dict:
    """The keys `data` has, each checked as the field of dataclass `cls` it names (unknown keys fail);
    the absent ones are left out: a layer of settings that others complete."""
    fields = {field.name: field for field in dataclasses.fields(cls) if field.init}
    unknown = sorted(set(data) - set(fields), key=str)
    if unknown:
        fail(_join(path, unknown[0]), f"unknown key; expected one of {', '.join(fields)}")
    hints = field_types(cls)
    return {
        name: convert(hints[name], data[name], _join(path, name), field.metadata)
        for name, field in fields.items()
        if name in data
    }


def convert(hint, value, path: str, meta: Mapping = types.MappingProxyType({})):
    """`value` checked against type `hint` and range `meta`; lists become tuples where the hint says so."""
    converted = _convert(hint, value, path, meta)
    if converted is not None and not isinstance(converted, bool) and not _in_range(converted, meta):
        _wrong(hint, value, path, meta)
    return converted


def _convert(hint, value, path: str, meta: Mapping):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is typing.Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [arg for arg in args if arg is not type(None)]
        if len(options) == 1:
            return _convert(options[0], value, path, meta)
        for option in options:
            try:
                return _convert(option, value, path, meta)
            except SettingsError:
                continue
        _wrong(hint, value, path, meta)
    if origin is typing.Literal:
        one_of(path, value, args)
        return value
    if dataclasses.is_dataclass(hint):
        return build(hint, value, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            _wrong(hint, value, path, meta)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{path}[{i}]", {}) for i, item in enumerate(value))
        if len(value) != len(args):
            _wrong(hint, value, path, meta)
        return tuple(_convert(arg, item, f"{path}[{i}]", {}) for i, (arg, item) in enumerate(zip(args, value)))
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            _wrong(hint, value, path, meta)
        value_hint = args[1] if args else typing.Any
        return {key: _convert(value_hint, item, _join(path, key), {}) for key, item in value.items()}
    if hint is bool:
        if not isinstance(value, bool):
            _wrong(hint, value, path, meta)
        return value
    if hint is int:
        if not isinstance(value, int) or isinstance(value, bool):
            _wrong(hint, value, path, meta)
        return value
    if hint is float:
        # PyYAML follows YAML 1.1, which reads `1e-4` (no dot) as a string: take it as the number meant.
        if isinstance(value, str) and _FLOAT.fullmatch(value.strip()):
            return float(value)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            _wrong(hint, value, path, meta)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            _wrong(hint, value, path, meta)
        if "choices" in meta:
            one_of(path, value, meta["choices"])
        return value
    raise TypeError(f"{path}: fields cannot check the type {hint!r}")


def _in_range(value, meta: Mapping) -> bool:
    if meta.get("nonempty") and not value:
        return False
    for item in value if isinstance(value, tuple) else (value,):
        if not isinstance(item, (int, float)) or isinstance(item, bool):
            continue
        if "min" in meta and item < meta["min"]:
            return False
        if ("below" in meta and item >= meta["below"]) or ("above" in meta and item <= meta["above"]):
            return False
    return True


def _wrong(hint, value, path: str, meta: Mapping) -> typing.NoReturn:
    fail(path, f"expected {describe(hint, meta)}, got {_shown(value)}")


def describe(hint, meta: Mapping = types.MappingProxyType({})) -> str:
    """`hint` and `meta` in words: 'an integer >= 1', 'a non-empty list of integers', ..."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if "words" in meta:
        return meta["words"]
    bound = ""
    if "below" in meta:
        bound = f" in [{meta['min']}, {meta['below']})"
    elif "min" in meta:
        bound = f" >= {meta['min']}"
    elif "above" in meta:
        bound = f" > {meta['above']}"
    if origin in (typing.Union, types.UnionType):
        options = [arg for arg in args if arg is not type(None)]
        text = " or ".join(describe(option, meta) for option in options)
        return f"{text} or null" if type(None) in args else text
    if origin is typing.Literal:
        return "one of " + ", ".join(map(str, args))
    if dataclasses.is_dataclass(hint):
        return f"a mapping of {', '.join(_field_names(hint))}"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = _plural(describe(args[0]))
            return f"a {'non-empty ' if meta.get('nonempty') else ''}list of {item}{bound}"
        return f"a list of {len(args)}: " + ", ".join(describe(arg) for arg in args)
    if origin is dict or hint is dict:
        return "a mapping"
    if "choices" in meta:
        return "one of " + ", ".join(meta["choices"])
    words = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    return words.get(hint, str(hint)) + bound


def _plural(text: str) -> str:
    for singular, plural in (("an integer", "integers"), ("a number", "numbers"), ("a string", "strings")):
        if text.startswith(singular):
            return plural + text[len(singular) :]
    return text


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


def _field_names(cls: type) -> list[str]:
    return [field.name for field in dataclasses.fields(cls) if field.init]


@functools.cache
def field_types(cls: type) -> dict:
    """The resolved annotations of a dataclass (cached)."""
    return typing.get_type_hints(cls)


def check_fields(instance, prefix: str = "") -> None:
    """Convert every field of a dataclass instance in place by its annotation and metadata, for
    instances made by calling the class directly rather than through `build`."""
    hints = field_types(type(instance))
    for field in dataclasses.fields(instance):
        value = convert(hints[field.name], getattr(instance, field.name), prefix + field.name, field.metadata)
        object.__setattr__(instance, field.name, value)
