"""Typed dataclass configurations from plain dicts (YAML) and strings (CLI flags).

Shared by ``synth.config`` and ``train.config`` (so it belongs to neither and imports
nothing of the project): one converter, one error type, errors that name the dotted
key, say what was expected and suggest a near key.
"""
import dataclasses
import difflib
import typing
from typing import Any, Dict, List, Tuple

_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the key."""


def yaml_error(path, e):
    """A YAML parse error as one line: file, line, column and the problem."""
    mark = getattr(e, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    what = getattr(e, "problem", None) or (str(e).strip().splitlines() or [type(e).__name__])[0]
    ctx = getattr(e, "context", None)
    return ConfigError(f"{path}: not valid YAML ({where}{what}{'; ' + ctx if ctx else ''})")


def _type_name(tp):
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def unknown_key(cls, name, where=""):
    """ConfigError for a key ``cls`` does not have, with the nearest valid key."""
    fields = [f.name for f in dataclasses.fields(cls)]
    full = f"{where}.{name}" if where else name
    msg = f"unknown config key {full!r}"
    hint = difflib.get_close_matches(name, fields, n=1)
    if hint:
        msg += f" (did you mean {(where + '.' if where else '') + hint[0]!r}?)"
    return ConfigError(msg + f"; valid keys{' of ' + where if where else ''}: {', '.join(fields)}")


def coerce(tp, value, key):
    """Check and convert ``value`` to the annotated type ``tp``; strings from flags are parsed."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin is typing.Union:  # Optional[X]
        if value is None and type(None) in args:
            return None
        return coerce(next(a for a in args if a is not type(None)), value, key)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, key)
    if origin in (dict, Dict):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {value!r}")
        vt = args[1] if args else Any
        return {str(k): coerce(vt, v, f"{key}.{k}") for k, v in value.items()}
    if origin in (list, List):
        if isinstance(value, str):
            value = [v for v in value.split(",") if v]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        it = args[0] if args else Any
        return [coerce(it, v, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin in (tuple, Tuple) and len(args) == 2 and args[1] is Ellipsis:  # Tuple[X, ...]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return tuple(coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
    if origin in (tuple, Tuple):
        if not isinstance(value, (list, tuple)) or (args and len(value) != len(args)):
            raise ConfigError(f"{key}: expected a list of {len(args)} values, got {value!r}")
        return tuple(coerce(t, v, f"{key}[{i}]") for i, (v, t) in enumerate(zip(value, args)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
            return value.lower() in _TRUE
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, str) and value.strip().lstrip("-").isdigit():
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        try:
            if isinstance(value, bool):
                raise ValueError
            return float(value)  # YAML 1.1 reads "3e-4" (no dot) as a string
        except (TypeError, ValueError):
            raise ConfigError(f"{key}: expected a number, got {value!r}") from None
    if tp is str:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return str(value)
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {_type_name(tp)}")


def from_dict(cls, data, where="", base=None):
    """Build dataclass ``cls`` from a mapping, converting every field; unknown keys fail.

    Fields the mapping leaves out take ``cls``'s defaults, or those of ``base`` (an
    instance of ``cls``, e.g. a named preset) when given.
    """
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for k, v in data.items():
        if k not in hints:
            raise unknown_key(cls, k, where)
        kwargs[k] = coerce(hints[k], v, f"{where}.{k}" if where else k)
    try:
        return cls(**kwargs) if base is None else dataclasses.replace(base, **kwargs)
    except (TypeError, ValueError) as e:  # the dataclass's own checks (__post_init__)
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"{where or 'config'}: {e}") from None


#: field metadata: leave the field out of ``to_dict`` while it holds its default. A field added
#: later with this flag keeps the dicts (and hashes) of configs written before it existed, which
#: ``from_dict`` reads back to the same config since the missing key takes the default.
OMIT_DEFAULT = "omit_default"


def _default_of(f):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def to_dict(obj):
    """Dataclasses (nested), dicts, lists and tuples -> plain dicts and lists.

    Fields marked ``metadata={OMIT_DEFAULT: True}`` are left out while equal to their default."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if not (f.metadata.get(OMIT_DEFAULT) and getattr(obj, f.name) == _default_of(f))}
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj
