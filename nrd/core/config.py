"""Typed configuration: YAML mappings validated into frozen dataclasses.

Rules (the project's contract for every config section):

* every key must be a field of the target dataclass; an unknown key is an error
  that lists the allowed keys;
* numbers are checked against the range declared on the field with
  :func:`bounded` (``metadata={"range": ...}``); a value outside it is an error
  giving the allowed range;
* strings can be restricted to a set with :func:`one_of`;
* nested dataclasses, tuples of fixed length (``tuple[float, float]``), variable
  tuples (``tuple[float, ...]``), ``Optional`` and ``Literal`` are supported;
* cross-field checks go in ``__post_init__`` and raise :class:`ConfigError` with
  the key relative to the dataclass (``ConfigError("", "w_max", "...")``);
  :func:`from_mapping` adds the file and the dotted prefix;
* a key given twice in one YAML mapping is an error (PyYAML alone keeps the last);
* errors are :class:`ConfigError` and name the file, the dotted key, the value
  and what is allowed.  No traceback reaches the user: the CLI prints the message.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

__all__ = ["ConfigError", "bounded", "check_ranges", "one_of", "from_mapping", "load_yaml", "to_mapping"]

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, unknown, mistyped or out of range."""

    def __init__(self, source: str, key: str | None, problem: str):
        self.source = source
        self.key = key or ""
        self.problem = problem
        where = f"{source}: " if source else ""
        # key None: the problem is the file itself (missing, a directory), not its content
        super().__init__(f"{where}{problem}" if key is None else f"{where}{key or '<top level>'}: {problem}")


def bounded(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
    doc: str = "",
) -> Any:
    """A dataclass field with a default and an allowed numeric range.

    For tuple fields the range applies to every element.  ``default`` may be
    ``dataclasses.MISSING`` for a required field.
    """
    meta = {"range": (lo, hi, lo_open, hi_open), "unit": unit, "doc": doc}
    if isinstance(default, (list, dict)):
        raise TypeError("use a tuple default for sequence fields")
    return dataclasses.field(default=default, metadata=meta)


def check_ranges(obj: Any) -> None:
    """Check the declared ranges of a dataclass built directly in code (not from YAML).

    Call from ``__post_init__``; raises :class:`ConfigError` (a ValueError) naming
    ``Class.field``, the value and the allowed range (or, for a :func:`one_of`
    field, the allowed values).
    """
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        choices = f.metadata.get("choices")
        if choices:
            _check_choice(getattr(obj, f.name), choices, "", f"{cls}.{f.name}")
        rng = f.metadata.get("range")
        if rng is None:
            continue
        value = getattr(obj, f.name)
        if value is None and ("Optional" in str(f.type) or "None" in str(f.type)):
            continue  # an Optional field left unset: nothing to range-check
        values = value if isinstance(value, tuple) else (value,)
        for i, v in enumerate(values):
            key = f"{cls}.{f.name}" + (f"[{i}]" if isinstance(value, tuple) else "")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError("", key, f"expected a number, got {type(v).__name__} {v!r}")
            _check_range(float(v), rng, "", key, f.metadata.get("unit", ""))


def one_of(default: str, choices: typing.Iterable[str], *, doc: str = "") -> Any:
    """A string field restricted to ``choices``."""
    return dataclasses.field(default=default, metadata={"choices": tuple(choices), "doc": doc})


def _check_choice(value: Any, choices: tuple, source: str, key: str) -> None:
    if value not in choices:
        raise ConfigError(source, key, f"{value!r} is not allowed; choose one of "
                                       f"{', '.join('null' if c is None else str(c) for c in choices)}")


def _range_text(rng) -> str:
    lo, hi, lo_open, hi_open = rng
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts) if parts else "any finite number"


def _check_range(value: float, rng, source: str, key: str, unit: str) -> None:
    if rng is None:
        if not math.isfinite(value):
            raise ConfigError(source, key, f"{value!r} is not a finite number")
        return
    lo, hi, lo_open, hi_open = rng
    ok = math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        u = f" {unit}" if unit else ""
        raise ConfigError(source, key, f"{value!r}{u} is out of range; allowed: {_range_text(rng)}{u}")


def _describe(value: Any) -> str:
    """How a wrong value is shown in an error: YAML's empty value is 'null'."""
    return "null (an empty value)" if value is None else f"{type(value).__name__} {value!r}"


def _number_hint(value: Any) -> str:
    """PyYAML (YAML 1.1) reads ``1e-6`` (no decimal point) as text: say how to write it."""
    if not isinstance(value, str):
        return ""
    text = value.strip()
    try:
        float(text)
    except ValueError:
        return ""
    mantissa, e, exponent = text.lower().partition("e")
    if e and "." not in mantissa:
        return f"; YAML 1.1 reads {text} as text: write {mantissa}.0e{exponent}"
    return "; remove the quotes"


def _type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, meta: Mapping, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            if len(non_none) < len(args):
                return None
            raise ConfigError(source, key, "a value is required (got null)")
        errors = []
        for alt in non_none:
            try:
                return _convert(value, alt, meta, source, key)
            except ConfigError as exc:
                if len(non_none) == 1:
                    raise  # Optional[X]: X's own error, with its full dotted key
                where = "" if exc.key == key else f"{exc.key}: "
                errors.append(f"as {_type_name(alt)}: {where}{exc.problem}")
        raise ConfigError(source, key, "; ".join(errors))
    if origin is typing.Literal:
        if not any(value == a and type(value) is type(a) for a in args):
            raise ConfigError(source, key, f"{value!r} is not allowed; choose one of {', '.join(map(repr, args))}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(source, key, f"expected a mapping of {_type_name(tp)} fields, got {type(value).__name__}")
        return from_mapping(tp, value, source=source, prefix=key)
    if origin is tuple:
        if isinstance(value, (int, float)) and not isinstance(value, bool) and args and args[-1] is Ellipsis:
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"expected a list, got {_describe(value)}")
        if args and args[-1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        else:
            if len(value) != len(args):
                raise ConfigError(source, key, f"expected a list of {len(args)} values, got {len(value)}")
            elem_types = list(args)
        return tuple(_convert(v, t, meta, source, f"{key}[{i}]") for i, (v, t) in enumerate(zip(value, elem_types)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {_describe(value)}")
        return value
    if tp in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expected a number, got {_describe(value)}{_number_hint(value)}")
        if tp is int:
            if isinstance(value, float) and not value.is_integer():
                raise ConfigError(source, key, f"expected a whole number, got {value!r}")
            value = int(value)
        else:
            value = float(value)
        _check_range(float(value), meta.get("range"), source, key, meta.get("unit", ""))
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {_describe(value)}")
        choices = meta.get("choices")
        if choices:
            _check_choice(value, choices, source, key)
        return value
    raise TypeError(f"unsupported config field type {tp!r} at {key}")


def _join_key(prefix: str, key: str) -> str:
    if not prefix:
        return key
    if not key:
        return prefix
    return f"{prefix}{key}" if key.startswith("[") else f"{prefix}.{key}"


def from_mapping(cls: type[T], data: Mapping[str, Any] | None, *, source: str = "", prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, validating keys, types and ranges."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if not isinstance(k, str):
            dotted = f"{prefix}.{k}" if prefix else str(k)
            hint = " (YAML reads unquoted on/off/yes/no/true/false as booleans: quote the key)" if isinstance(k, bool) else ""
            raise ConfigError(source, dotted, f"keys must be names, got {type(k).__name__} {k!r}{hint}")
    unknown = [k for k in data if k not in fields]
    if unknown:
        k = unknown[0]
        dotted = f"{prefix}.{k}" if prefix else str(k)
        raise ConfigError(source, dotted, f"unknown key; allowed keys here: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, f in fields.items():
        dotted = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f.metadata, source, dotted)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, dotted, "required key is missing")
    try:
        obj = cls(**kwargs)
    except ConfigError as exc:
        if exc.source:  # already located (e.g. a nested from_mapping with its own source)
            raise
        # raised by __post_init__ with a key relative to cls: add the file and the prefix
        raise ConfigError(source, _join_key(prefix, exc.key), exc.problem) from None
    except (ValueError, TypeError) as exc:  # cross-field checks in __post_init__
        raise ConfigError(source, prefix, str(exc)) from None
    return obj


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects a key given twice in one mapping (PyYAML keeps the last silently)."""


def _construct_mapping_no_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict:
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # '<<: *base' may be overridden: not a duplicate
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            first = seen.get(key)
        except TypeError:  # unhashable key: the base constructor reports it
            break
        if first is not None:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"key {key!r} is given twice (first at line {first.line + 1}); keep one",
                key_node.start_mark,
            )
        seen[key] = key_node.start_mark
    return loader.construct_mapping(node, deep=True)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping_no_duplicates)


def load_yaml(path: str | Path, cls: type[T], *, section: str | None = None) -> T:
    """Read a YAML file (optionally one top-level ``section``) into ``cls``."""
    p = Path(path)
    if p.is_dir():  # issue #25 row 15: it said "file not found"
        names = sorted(q.name for q in p.iterdir() if q.suffix in (".yaml", ".yml") and q.is_file())
        hint = (f"pass one of its YAML files: {', '.join(str(p / n) for n in names[:12])}"
                + (f" (and {len(names) - 12} more)" if len(names) > 12 else "")) if names else \
            "it holds no .yaml file; pass the path of a YAML file"
        raise ConfigError(str(p), None, f"is a directory, not a config file; {hint}")
    if p.exists() and not p.is_file():
        raise ConfigError(str(p), None, "is not a regular file (a device, a FIFO or a socket); pass the path of a "
                                        "YAML file")
    if not p.is_file():
        raise ConfigError(str(p), None, "file not found; pass the path of an existing YAML file")
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_StrictLoader)  # noqa: S506 (safe loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(str(p), "", f"not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    except UnicodeDecodeError:
        raise ConfigError(str(p), "", "not a text file (expected UTF-8 YAML)") from None
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read the file ({exc.strerror or exc}); check its permissions") from None
    if section is not None:
        if not isinstance(data, Mapping) or section not in data:
            present = ", ".join(map(str, data)) if isinstance(data, Mapping) and data else "none"
            raise ConfigError(str(p), section, f"section is missing; top-level sections in the file: {present}")
        data = data[section]
    return from_mapping(cls, data, source=str(p), prefix=section or "")


def to_mapping(obj: Any) -> Any:
    """Plain YAML-able structure of a config dataclass (tuples become lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    return obj
