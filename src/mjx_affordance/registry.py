"""Robot name -> :class:`types.Robot`: the only place that knows the robots' names.

The package's robots are registered here by module path and imported on first use (so that
``import mjx_affordance`` stays light and the generic code never imports a robot). Bring your own:
``registry.register("snake", MySnake())`` (a ``types.Robot``), then ``mjx-affordance train snake``
from a script that registered it, or ``algorithm.train(config, out)``.
"""

import importlib
import json

from mjx_affordance import types

# name -> "module:attribute" of a types.Robot subclass (instantiated on first use).
_BUILTIN = {
    "reacher": "mjx_affordance.robots.reacher:Reacher",
    "hexapod": "mjx_affordance.robots.hexapod:Hexapod",
    "ant": "mjx_affordance.robots.ant:Ant",
}
_robots: dict[str, types.Robot] = {}


def register(name: str, robot: types.Robot) -> None:
    """Adds (or replaces) a robot under ``name``."""
    if not isinstance(robot, types.Robot):
        raise TypeError(f"a robot must be a types.Robot, got {type(robot).__name__}")
    if robot.name != name:
        raise ValueError(f"robot.name is {robot.name!r}, not {name!r}")
    _robots[name] = robot


def names() -> list[str]:
    """The registered robots' names, sorted."""
    return sorted(set(_BUILTIN) | set(_robots))


def get(name: str) -> types.Robot:
    """The robot registered as ``name``; ValueError naming the known ones otherwise."""
    if name not in _robots:
        if name not in _BUILTIN:
            raise ValueError(f"unknown robot {name!r}; known: {', '.join(names())}")
        module, attribute = _BUILTIN[name].split(":")
        _robots[name] = getattr(importlib.import_module(module), attribute)()
    return _robots[name]


def config(robot: str, preset: str = "paper", **overrides) -> types.Config:
    """A validated preset of ``robot`` with field overrides (``types.Robot.config``)."""
    return get(robot).config(preset, **overrides)


def config_from_json(text: str) -> types.Config:
    """A run's config, of whichever registered robot its ``robot`` field names, from its JSON
    (validated; ValueError naming an unknown robot or field)."""
    from mjx_affordance import configs

    fields = json.loads(text)
    robot = fields.get("robot") if isinstance(fields, dict) else None
    if not isinstance(robot, str) or robot not in names():
        raise ValueError(f"config is for unknown robot {robot!r}; allowed: {names()}")
    return configs.from_json(get(robot).config_class, robot, text)


def robot_of(config: types.Config) -> types.Robot:
    """The robot a config belongs to (its ``robot`` field)."""
    return get(config.robot)
