"""Settings dataclasses as JSON: what ``acstate discover --config FILE`` reads and
``--print-config`` writes.

:func:`from_json` builds a (possibly nested) dataclass from a JSON object, checking every
key and the type of every value against the dataclass's fields, whatever fields it has;
:func:`annotated_json` goes the other way, with each field's help (from the class
docstring's ``Attributes:`` section) as a ``"// name"`` key before it, which
:func:`from_json` skips, so the printed defaults are a file to edit.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Settings:
    ...     '''Example settings.
    ...
    ...     Attributes:
    ...         steps: gradient steps at most.
    ...         name: a ``label``.
    ...     '''
    ...     steps: int = 10
    ...     name: str | None = None
    >>> annotated_json(Settings())
    {'// steps': 'gradient steps at most.', 'steps': 10, '// name': 'a label.', 'name': None}
    >>> from_json(Settings, {"// steps": "ignored", "steps": 3})
    Settings(steps=3, name=None)
    >>> from_json(Settings, {"step": 3}, "my.json")
    Traceback (most recent call last):
    ...
    ValueError: my.json: unknown key 'step' (Settings has the keys: steps, name)
"""

from __future__ import annotations

import dataclasses
import json
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

COMMENT = "//"
"""Keys starting with this are comments (the field help that :func:`annotated_json` writes)."""


def _unknown_keys(raw: dict[str, Any], cls: type) -> list[str]:
    """The keys of ``raw`` that are not fields of the dataclass ``cls`` (comments aside)."""
    known = {f.name for f in dataclasses.fields(cls)}
    return sorted(k for k in raw if k not in known and not str(k).startswith(COMMENT))


def from_json(cls: type[T], raw: Any, where: str = "config") -> T:
    """The dataclass ``cls`` with the values of the JSON object ``raw``; missing keys keep
    their defaults, nested dataclass fields take nested objects.

    Raises:
        ValueError: ``raw`` has a key that is not a field (the error lists the fields),
            or the dataclass refuses a value.
        TypeError: ``raw`` (or a nested section) is not an object, or a value has the
            wrong JSON type for its field.
    """
    return _build(cls, raw, where, "")


def _build(cls: type[T], raw: Any, where: str, path: str) -> T:
    if not isinstance(raw, dict):
        section = f"key {path[:-1]!r}" if path else "the configuration"
        raise TypeError(f"{where}: {section} must be a JSON object, got {_kind(raw)}")
    unknown = _unknown_keys(raw, cls)
    if unknown:
        names = ", ".join(f.name for f in dataclasses.fields(cls))
        raise ValueError(
            f"{where}: unknown key {path + unknown[0]!r} ({cls.__name__} has the keys: {names})"
        )
    hints = typing.get_type_hints(cls)
    values = {
        f.name: _value(hints[f.name], raw[f.name], where, path + f.name)
        for f in dataclasses.fields(cls)
        if f.name in raw
    }
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:
        raise type(error)(f"{where}: {error}") from None


def _value(hint: Any, value: Any, where: str, key: str) -> Any:
    """``value`` checked against the annotation ``hint`` (tuples from JSON lists)."""
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where, key + ".")
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _value(options[0], value, where, key)
        return value  # several types: the dataclass checks it
    if origin is tuple and args[-1:] == (Ellipsis,):
        if not isinstance(value, list):
            raise _wrong(key, f"a list of {_name(args[0])}", value, where)
        return tuple(_value(args[0], v, where, f"{key}[{i}]") for i, v in enumerate(value))
    if origin is tuple:  # a fixed length, one type each
        if not isinstance(value, list) or len(value) != len(args):
            raise _wrong(key, f"a list of {len(args)} values", value, where)
        return tuple(
            _value(a, v, where, f"{key}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"{where}: key {key!r} must be one of {list(args)}, got {value!r}")
        return value
    if hint is bool and not isinstance(value, bool):
        raise _wrong(key, "true or false", value, where)
    if hint is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise _wrong(key, "an integer", value, where)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _wrong(key, "a number", value, where)
        return float(value)
    if hint is str and not isinstance(value, str):
        raise _wrong(key, "a string", value, where)
    return value


def _wrong(key: str, expected: str, value: Any, where: str) -> TypeError:
    shown = json.dumps(value, default=repr)  # as it is written in the file
    return TypeError(f"{where}: key {key!r} must be {expected}, got {shown} ({_kind(value)})")


def _name(hint: Any) -> str:
    return {int: "integers", float: "numbers", str: "strings", bool: "booleans"}.get(
        hint, str(hint)
    )


def _kind(value: Any) -> str:
    kinds = {list: "a list", str: "a string", bool: "a boolean", int: "a number", float: "a number"}
    return "null" if value is None else kinds.get(type(value), type(value).__name__)


def from_json_file(cls: type[T], path: str | Path) -> T:
    """:func:`from_json` on the JSON file at ``path`` (errors name the file).

    Raises:
        ValueError: the file is missing, not JSON, or a key or value is refused.
        TypeError: see :func:`from_json`.
    """
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as error:
        raise ValueError(f"cannot read the configuration file {path}: {error}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} is not a JSON file ({error})") from None
    return from_json(cls, raw, str(path))


def field_help(cls: type) -> dict[str, str]:
    """Each field's help from the ``Attributes:`` section of ``cls``'s Google-style
    docstring, on one line, without reStructuredText markup."""
    lines = (cls.__doc__ or "").expandtabs().splitlines()
    found: dict[str, list[str]] = {}
    indent = None
    inside = False
    for line in lines:
        stripped = line.strip()
        if stripped == "Attributes:":
            inside, indent = True, None
            continue
        if not inside or not stripped:
            continue
        depth = len(line) - len(line.lstrip())
        indent = depth if indent is None else indent
        if depth < indent:
            break  # the section ended
        match = re.fullmatch(r"(\w+)(?: \(.*\))?: (.*)", stripped)
        if depth == indent and match:
            found[match[1]] = [match[2]]
        elif found:
            found[next(reversed(found))].append(stripped)
    return {name: _plain(" ".join(parts)) for name, parts in found.items()}


def _plain(text: str) -> str:
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)  # :class:`~x.Y` -> x.Y
    return re.sub(r"``?([^`]+)``?", r"\1", text)


def annotated_json(config: Any) -> dict[str, Any]:
    """The dataclass instance ``config`` as a JSON object, each field preceded by a
    ``"// name"`` key holding its help (see :func:`field_help`); nested dataclasses
    become nested objects. :func:`from_json` reads it back to an equal ``config``."""
    helps = field_help(type(config))
    data: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        if helps.get(f.name):
            data[f"{COMMENT} {f.name}"] = helps[f.name]
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            data[f.name] = annotated_json(value)
        else:
            data[f.name] = json.loads(json.dumps(value))  # tuples as lists
    return data
