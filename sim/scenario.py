"""Scenarios: a TOML file that maps one to one onto `sim.trial.TrialConfig`, validated on load.

The mapping is built from the dataclasses' fields and type hints, so a field added to any config
works in scenario files without a change here. A table is a nested dataclass (`[nav.vpr]`), an
array of tables is a list of perturbations, each naming its class in `sim.perturb.PERTURBATIONS`:

    scene = "lab"
    variant = "short"          # the scene's route
    seed = 0
    [repeat]
    laps = 1
    [nav.vpr]
    N = 10
    [[repeat_conditions]]
    type = "lighting"          # a key of sim.perturb.PERTURBATIONS
    level = "dark"             # that perturbation's fields

Unknown keys, wrong types and out-of-range values (the dataclasses check ranges in `__post_init__`)
raise `ConfigError` naming the file and the full key path: `lab.toml: nav.vpr.N: ...`.
"""
from __future__ import annotations

import dataclasses
import difflib
import enum
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union

import numpy as np

import scenes
from nav.errors import ConfigError
from sim.navigators import NAVIGATORS
from sim.perturb import PERTURBATIONS, Perturbation
from sim.trial import TrialConfig

_Path = tuple[str | int, ...]
"""A key path inside a scenario: field names and list indices, ("nav", "vpr", "N")."""


def key_path(path: _Path) -> str:
    """`("repeat_conditions", 0, "level")` -> `"repeat_conditions[0].level"`."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _fail(source: str, path: _Path, message: str) -> ConfigError:
    where = key_path(path)
    return ConfigError(f"{source}: {where}: {message}" if where else f"{source}: {message}")


# ---------------------------------------------------------------------------------------------
# reading: plain data (TOML / JSON) -> dataclasses
# ---------------------------------------------------------------------------------------------

def load_scenario(path: str | Path) -> TrialConfig:
    """Read a scenario TOML file into a validated `TrialConfig`."""
    path = Path(path)
    config = scenario_from_dict(read_toml(path), source=str(path))
    if config.robot is not None:  # the robot's MJCF path is relative to the scenario file
        from sim.robot_check import resolve

        config = dataclasses.replace(config, robot=resolve(config.robot, path))
    return config


def loads_scenario(text: str, source: str = "<scenario>") -> TrialConfig:
    """Parse scenario TOML text into a validated `TrialConfig`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    return scenario_from_dict(data, source)


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file as a dict; a missing or malformed file is a ConfigError naming it."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> TrialConfig:
    """Plain data (a parsed TOML file, or `scenario_to_dict` output) -> a validated `TrialConfig`;
    also checks that the scene, its variant and the navigator exist."""
    config = from_data(TrialConfig, data, source)
    if config.scene not in scenes.names():
        raise _fail(source, ("scene",), f"unknown scene {config.scene!r}: choose one of {', '.join(scenes.names())}")
    variants = scenes.variants(config.scene)
    if config.variant not in variants:
        raise _fail(source, ("variant",), f"scene {config.scene!r} has no variant {config.variant!r}: "
                                          f"choose one of {', '.join(variants)}")
    if config.navigator not in NAVIGATORS:
        raise _fail(source, ("navigator",), f"unknown navigator {config.navigator!r}: "
                                            f"choose one of {', '.join(sorted(NAVIGATORS))}")
    if config.route is not None:  # the user's route, checked against the scene as built
        from sim.user_route import check_route

        check_route(scenes.build(config.scene, config.variant), config.route, source)
    return config


def from_data(hint: Any, value: Any, source: str, path: _Path = (), default: Any = None) -> Any:
    """Convert plain data to the type `hint` (a dataclass, int, float, bool, str, tuple, list, dict,
    Optional, Literal, Enum, Path, or a registered perturbation), raising ConfigError at `path`.
    A table for a dataclass overrides the fields of `default` when that is an instance of it."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is None and len(options) < len(args):
            return None
        for option in options:
            try:
                return from_data(option, value, source, path, default)
            except ConfigError:
                if len(options) == 1:
                    raise
        raise _fail(source, path, f"expected {' or '.join(_describe(a) for a in options)}, got {_show(value)}")
    if origin is Literal:
        for choice in args:
            if value == choice and type(value) is type(choice):
                return value
        raise _fail(source, path, f"expected one of {', '.join(repr(a) for a in args)}, got {_show(value)}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise _fail(source, path, f"expected an array, got {_show(value)}")
        if origin is list or (len(args) == 2 and args[1] is Ellipsis) or not args:
            item = args[0] if args else Any
            items = [from_data(item, v, source, (*path, i)) for i, v in enumerate(value)]
        else:
            if len(value) != len(args):
                raise _fail(source, path, f"expected an array of {len(args)} values, got {len(value)}")
            items = [from_data(a, v, source, (*path, i)) for i, (a, v) in enumerate(zip(args, value))]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise _fail(source, path, f"expected a table, got {_show(value)}")
        return {k: from_data(args[1] if args else Any, v, source, (*path, k)) for k, v in value.items()}
    if isinstance(hint, type):
        if issubclass(hint, Perturbation):
            return _perturbation_from(hint, value, source, path)
        if dataclasses.is_dataclass(hint):
            return _dataclass_from(hint, value, source, path, default)
        if hint is bool:
            if isinstance(value, bool):
                return value
            raise _fail(source, path, f"expected true or false, got {_show(value)}")
        if hint is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            raise _fail(source, path, f"expected an integer, got {_show(value)}")
        if hint is float:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
            raise _fail(source, path, f"expected a number, got {_show(value)}")
        if hint is str:
            if isinstance(value, str):
                return value
            raise _fail(source, path, f"expected a string, got {_show(value)}")
        if issubclass(hint, Path):
            if isinstance(value, str):
                return Path(value)
            raise _fail(source, path, f"expected a path (a string), got {_show(value)}")
        if issubclass(hint, enum.Enum):
            for member in hint:
                if value == member.value or value == member.name:
                    return member
            raise _fail(source, path, f"expected one of {', '.join(repr(m.value) for m in hint)}, got {_show(value)}")
    raise _fail(source, path, f"fields of type {hint!r} cannot be set from a scenario file")


def _dataclass_from(cls: type, data: Any, source: str, path: _Path, base: Any = None) -> Any:
    """Build `cls` from a table; keys the table leaves out keep `base`'s values (the enclosing
    config's default for this field) or else the class defaults."""
    if not isinstance(data, dict):
        raise _fail(source, path, f"expected a table of {cls.__name__} fields, got {_show(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            near = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise _fail(source, (*path, key), f"unknown key{hint}; {cls.__name__} has {', '.join(fields) or 'no keys'}")
    hints = typing.get_type_hints(cls)
    start = {n: getattr(base, n) for n in fields} if isinstance(base, cls) else {}
    given = {}
    for name, f in fields.items():
        default = start.get(name, _default_of(f))
        if name in data:
            given[name] = from_data(hints[name], data[name], source, (*path, name), default=default)
        elif name not in start and default is dataclasses.MISSING:
            raise _fail(source, (*path, name), f"missing key: {cls.__name__} needs it")
    try:
        return cls(**{**start, **given})
    except (ConfigError, ValueError, TypeError) as exc:
        raise _fail(source, (*path, *_culprit(cls, start, given, str(exc))), str(exc)) from None


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _culprit(cls: type, start: dict[str, Any], given: dict[str, Any], message: str) -> tuple[str, ...]:
    """The one given key that makes `cls` fail on its own (range checks name fields in their own
    words, so try each key alone); () when it takes several together."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    required = {k: v for k, v in given.items() if k not in start and _default_of(fields[k]) is dataclasses.MISSING}
    alone = []
    for key, value in given.items():
        try:
            cls(**{**start, **required, key: value})
        except Exception:
            alone.append(key)
    if len(alone) > 1:
        alone = [k for k in alone if _mentions(message, k)] or alone
    if not alone:
        alone = [k for k in given if _mentions(message, k)]
    return (alone[0],) if len(alone) == 1 else ()


def _mentions(message: str, key: str) -> bool:
    return re.search(rf"\b{re.escape(key)}\b", message) is not None


def _perturbation_from(base: type, data: Any, source: str, path: _Path) -> Perturbation:
    choices = ", ".join(sorted(PERTURBATIONS)) or "(no perturbations are registered)"
    if not isinstance(data, dict):
        raise _fail(source, path, f"expected a table with type = \"<perturbation>\" ({choices}), got {_show(data)}")
    if "type" not in data:
        raise _fail(source, (*path, "type"), f"missing key: name the perturbation ({choices})")
    name = data["type"]
    cls = PERTURBATIONS.get(name) if isinstance(name, str) else None
    if cls is None or not issubclass(cls, base):
        near = difflib.get_close_matches(str(name), list(PERTURBATIONS), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise _fail(source, (*path, "type"), f"unknown perturbation {name!r}{hint}: choose one of "
                                             f"{choices} (sim.perturb.PERTURBATIONS)")
    rest = {k: v for k, v in data.items() if k != "type"}
    if dataclasses.is_dataclass(cls):
        return _dataclass_from(cls, rest, source, path)
    if rest:
        raise _fail(source, (*path, next(iter(rest))), f"unknown key: perturbation {name!r} has no parameters")
    return cls()


def _describe(hint: Any) -> str:
    names = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}
    if typing.get_origin(hint) is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    return names.get(hint, getattr(hint, "__name__", str(hint)))


def _show(value: Any) -> str:
    kind = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", tuple: "array",
            dict: "table", type(None): "nothing"}.get(type(value), type(value).__name__)
    text = repr(value)
    return f"{text if len(text) <= 60 else text[:57] + '...'} ({kind})"


# ---------------------------------------------------------------------------------------------
# writing: dataclasses -> plain data (JSON-able; TOML-able once None is left out)
# ---------------------------------------------------------------------------------------------

def scenario_to_dict(config: TrialConfig) -> dict[str, Any]:
    """Every field of `config`, defaults included, as plain JSON-able data that `scenario_from_dict`
    reads back to an equal config. Perturbations carry their registered name as `type`."""
    return to_data(config)


def to_data(obj: Any) -> Any:
    """A dataclass (or a value inside one) as plain data: tables, arrays, numbers, strings."""
    if isinstance(obj, Perturbation):
        name = next((n for n, c in PERTURBATIONS.items() if type(obj) is c), None)
        if name is None:
            raise ConfigError(f"perturbation {type(obj).__name__} is not registered in sim.perturb.PERTURBATIONS: "
                              f"decorate it with @register(\"<name>\")")
        body = {f.name: to_data(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init} \
            if dataclasses.is_dataclass(obj) else {}
        return {"type": name, **body}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_data(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_data(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_data(v) for k, v in obj.items()}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


def dumps_scenario(config: TrialConfig) -> str:
    """`config` as scenario TOML text (every field written out)."""
    import tomli_w

    data = _drop_none(scenario_to_dict(config))
    if scenario_from_dict(data, "<written scenario>") != config:
        raise ConfigError("this scenario cannot be written as TOML: a field that defaults to a value is None, "
                          "and TOML has no null")
    return tomli_w.dumps(data)


def save_scenario(config: TrialConfig, path: str | Path) -> Path:
    """Write `config` as a scenario TOML file (atomically) that `load_scenario` reads back equal."""
    from nav.atomic import atomic_write

    text = dumps_scenario(config)
    return atomic_write(path, lambda f: f.write(text.encode()))


def _drop_none(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _drop_none(v) for k, v in data.items() if v is not None}
    if isinstance(data, list):
        return [_drop_none(v) for v in data]
    return data
