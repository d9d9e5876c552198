"""Configuration helpers: field validation, presets, JSON.

Each robot's config (``robots/<name>/config.py``) is a frozen dataclass whose ``validate()`` uses
these helpers and raises ValueError naming the first bad field, before anything is compiled. The
command line makes every field a flag (``cli.py``, tyro).
"""

import dataclasses
import json
import math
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
