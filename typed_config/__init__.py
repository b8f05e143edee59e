"""Typed dataclass configurations from plain dicts (YAML) and strings (CLI flags).

Shared by ``synth.config`` and ``train.config`` (so it belongs to neither and imports
nothing of the project): one converter, one error type, errors that name the dotted
key, say what was expected and suggest a near key.
"""
import dataclasses
import difflib
import typing
from typing import Any, Dict, Iterable, Iterator, List, Sequence, Tuple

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


#: field metadata: the one-line help the command line shows for the field's key (``keys_help``)
HELP = "help"


def setting(default=dataclasses.MISSING, help="", *, default_factory=dataclasses.MISSING, **metadata):
    """A dataclass field with its command-line help in the metadata (``HELP``)."""
    return dataclasses.field(default=default, default_factory=default_factory, metadata={HELP: help, **metadata})


def _set_path(d: dict, dotted: str, value) -> None:
    parts = dotted.split(".")
    cur = d
    for p in parts[:-1]:
        nxt = cur.get(p)
        if nxt is None:
            nxt = cur[p] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"{dotted}: {p!r} is not a section")
        cur = nxt
    cur[parts[-1]] = value


def parse_override(text: str) -> Tuple[str, Any]:
    """``key.sub=value`` -> (``key.sub``, the value parsed as YAML: ``true``, ``1e-4``, ``[1, 2]``)."""
    import yaml

    if "=" not in text:
        raise ConfigError(f"override {text!r} is not of the form key.sub=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"override {text!r} has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        raise ConfigError(f"override {text!r}: cannot parse the value ({e})") from None
    return key, value


def apply_overrides(d: dict, overrides: Sequence[str]) -> dict:
    """A copy of the plain config dict ``d`` with ``key.sub=value`` strings applied (checked by ``from_dict``)."""
    return set_keys(d, map(parse_override, overrides or []))


def set_keys(d: dict, pairs: Iterable[Tuple[str, Any]]) -> dict:
    """A copy of the plain config dict ``d`` with each (dotted key, value) set in turn."""
    import copy

    d = copy.deepcopy(d or {})
    for key, value in pairs:
        _set_path(d, key, value)
    return d


def _shown(value) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_shown(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_shown(v)}" for k, v in value.items()) + "}"
    if isinstance(value, bool):
        return "true" if value else "false"
    return "null" if value is None else str(value)


def config_keys(cls, where: str = "") -> Iterator[Tuple[str, str, Any]]:
    """(dotted key, its default as an override writes it, its help) of every leaf field of dataclass ``cls``.

    Defaults are read from the dataclasses (their factories called), never restated."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{where}.{f.name}" if where else f.name
        if dataclasses.is_dataclass(hints[f.name]):
            yield from config_keys(hints[f.name], key)
        else:
            yield key, _shown(_default_of(f)), f.metadata.get(HELP, "")


def keys_help(cls, title: str = "config keys (key.sub=value)", width: int = 100) -> str:
    """The ``--help`` section that lists ``cls``'s keys as ``key=default`` with their help, one key a paragraph."""
    import textwrap

    column = 38
    lines = [f"{title}:"]
    for key, default, text in config_keys(cls):
        head = f"  {key}={default}"
        if not text:
            lines.append(head)
            continue
        body = textwrap.wrap(text, width - column - 2)
        if len(head) + 2 <= column:
            lines.append(f"{head:{column}s}{body[0]}")
            body = body[1:]
        else:
            lines.append(head)
        lines += [" " * column + b for b in body]
    return "\n".join(lines)
