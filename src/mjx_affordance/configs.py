"""Configuration helpers: field validation, presets, JSON, FIELD=VALUE overrides.

Each robot's config (``robots/<name>/config.py``) is a frozen dataclass whose ``validate()`` uses
these helpers and raises ValueError naming the first bad field, before anything is compiled.
"""

import dataclasses
import json
import math
import typing
from typing import Literal

SpreadObjective = Literal["min", "softmin", "nn"]


def number(config, name: str) -> float:
    """The value of a real-valued field; ValueError naming it if it is not a number."""
    value = getattr(config, name)
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return value


def in_range(config, name: str, low: float, *, strict: bool) -> None:
    """ValueError naming the field unless it is a finite number > ``low`` (``strict``) or >=
    ``low`` (NaN and +-inf fail, as every bounded range does)."""
    value = number(config, name)
    if not (math.isfinite(value) and (value > low if strict else value >= low)):
        raise ValueError(
            f"{name} must be {'>' if strict else '>='} {low:g} and finite, got {value}"
        )


def one_of(config, name: str, allowed) -> None:
    """ValueError naming the field unless its value is one of ``allowed``."""
    if getattr(config, name) not in allowed:
        raise ValueError(
            f"{name} must be one of {', '.join(map(str, allowed))}; got {getattr(config, name)!r}"
        )


def to_json(config) -> str:
    """A config as sorted JSON (nested dataclass fields as objects)."""
    return json.dumps(dataclasses.asdict(config), indent=2, sort_keys=True)


def at_least(config, name: str, low: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def preset(presets: dict, cls, preset: str, overrides: dict):
    if preset not in presets:
        raise ValueError(f"unknown preset {preset!r}; allowed: {sorted(presets)}")
    unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields: {sorted(unknown)}")
    return dataclasses.replace(presets[preset], **overrides).validate()


def from_json(cls, robot: str, text: str):
    """A ``cls`` config (validated) from its JSON; ValueError for another robot's or unknown
    fields. Nested dataclass fields (e.g. ``gradient``) are rebuilt from their objects."""
    fields = json.loads(text)
    if fields.get("robot") != robot:
        raise ValueError(f"config is for robot {fields.get('robot')!r}, not {robot!r}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(fields) - set(known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields: {sorted(unknown)}")
    for name, value in fields.items():
        default = known[name].default
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            fields[name] = type(default)(**value)
    return cls(**fields).validate()


_BOOLEANS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


def parse_value(item: str, name: str, hint, text: str):
    """``text``, the value of the ``--set`` string ``item``, as a value of the type ``hint``: bool,
    int, float, str, a Literal (checked by the config's ``validate``), ``X | None`` ("none") or a
    tuple (comma-separated).

    Raises:
      ValueError: ``text`` is not of that type; the message names the field.
    """
    args = typing.get_args(hint)
    if type(None) in args:
        if text.lower() == "none":
            return None
        hint = next(a for a in args if a is not type(None))
    if typing.get_origin(hint) is tuple:
        kind = typing.get_args(hint)[0]
        return tuple(parse_value(item, name, kind, t.strip()) for t in text.split(",") if t.strip())
    if typing.get_origin(hint) is Literal:
        return text
    try:
        return _BOOLEANS[text.lower()] if hint is bool else hint(text)
    except (KeyError, TypeError, ValueError):
        kind = "bool (true or false)" if hint is bool else hint.__name__
        raise ValueError(f"bad --set {item!r}: {name} takes a {kind}, got {text!r}") from None


def parse_overrides(items: tuple[str, ...], config_class) -> dict:
    """``FIELD=VALUE`` strings as overrides of ``config_class``'s fields, typed by its hints;
    ``FIELD.SUB=VALUE`` sets a field of a nested dataclass field (e.g. ``gradient.clip_norm=10``),
    the others keeping the class default's values."""
    hints = typing.get_type_hints(config_class)
    defaults = {f.name: f.default for f in dataclasses.fields(config_class)}
    nested = {name for name, value in defaults.items() if dataclasses.is_dataclass(value)}
    out, inner = {}, {}
    for item in items:
        name, sep, text = item.partition("=")
        outer, dot, sub = name.partition(".")
        if sep and dot and outer in nested:
            sub_hints = typing.get_type_hints(type(defaults[outer]))
            if sub not in sub_hints:
                raise ValueError(f"bad --set {item!r}: {outer} has the fields {sorted(sub_hints)}")
            inner.setdefault(outer, {})[sub] = parse_value(item, name, sub_hints[sub], text)
        elif sep and name in hints and name not in nested:
            out[name] = parse_value(item, name, hints[name], text)
        else:
            allowed = sorted(set(hints) - nested) + [f"{n}.FIELD" for n in sorted(nested)]
            raise ValueError(f"bad --set {item!r}: expected FIELD=VALUE with FIELD in {allowed}")
    for outer, fields in inner.items():
        out[outer] = dataclasses.replace(defaults[outer], **fields)
    return out
