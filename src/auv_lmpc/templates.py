"""Commented TOML templates of the built-in scenarios and vehicles (``auv-lmpc show NAME``).

A scenario template lists every setting, table by table: the ones the built-in file
sets as values, every other one commented out at its default, each with its
description. Uncommenting a line leaves a valid scenario.

Examples
--------
>>> text = template("case1")
>>> print(text.splitlines()[0])
# Built-in scenario 'case1': save it, edit it, then: auv-lmpc run FILE.toml
>>> "# rk4_substeps = 1" in text
True
>>> load_scenario(tomllib.loads(text)) == load_scenario("case1")
True
"""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any

import tomli_w
from pydantic import BaseModel

from auv_lmpc.scenario import builtin_scenarios, controller_config_classes, load_scenario
from auv_lmpc.vehicle import BUILTIN_VEHICLES


class TemplateError(ValueError):
    """The name is neither a built-in scenario nor a built-in vehicle."""


def template(name: str) -> str:
    """The commented TOML template of the built-in scenario or vehicle ``name``.

    Raises
    ------
    TemplateError
        If ``name`` is neither.
    """
    scenarios = builtin_scenarios()
    if name in scenarios:
        return scenario_template(name)
    if name in BUILTIN_VEHICLES:
        path = resources.files("auv_lmpc") / "data" / "vehicles" / f"{name}.toml"
        header = (
            f"# Built-in vehicle {name!r}: save it, edit it, then set\n"
            '# [vehicle] model = "FILE.toml" in a scenario.\n'
        )
        return header + path.read_text()
    raise TemplateError(
        f"{name!r} is not a built-in scenario ({', '.join(scenarios)}) "
        f"or vehicle ({', '.join(BUILTIN_VEHICLES)})"
    )


def scenario_template(name: str) -> str:
    """The template of the built-in scenario ``name`` (see the module docstring)."""
    scenario = load_scenario(name)
    text = (resources.files("auv_lmpc") / "data" / "scenarios" / f"{name}.toml").read_text()
    in_file = tomllib.loads(text)
    resolved = tomllib.loads(scenario.resolved_toml())
    lines = [
        f"# Built-in scenario {name!r}: save it, edit it, then: auv-lmpc run FILE.toml",
        f"# (or change single settings: auv-lmpc run {name} --set controller.horizon=10).",
        "# Lines '# key = value' are the defaults; uncomment one to change it.",
        "",
    ]
    lines += _table(scenario, in_file, resolved, [])
    return "\n".join(lines).rstrip() + "\n"


def _scalar(value: Any) -> str:
    return tomli_w.dumps({"v": value}).strip()[len("v = ") :]


def _value(key: str, value: Any) -> str:
    """``key = value``, arrays of numbers or strings on one line."""
    if isinstance(value, list) and not any(isinstance(v, list | dict) for v in value):
        return f"{key} = [{', '.join(_scalar(v) for v in value)}]"
    return tomli_w.dumps({key: value}).strip()


def _table(
    model: BaseModel, in_file: dict[str, Any], resolved: dict[str, Any], path: list[str]
) -> list[str]:
    """Lines of one table (its keys, then its sub-tables)."""
    lines: list[str] = []
    subtables: list[tuple[str, BaseModel]] = []
    if path:
        lines.append(f"[{'.'.join(path)}]")
    if path == ["controller"]:
        lines.append(f"# kind: one of {', '.join(controller_config_classes())}")
    fields = type(model).model_fields
    for key, info in fields.items():
        if key == "base_dir":
            continue
        value = getattr(model, key)
        if isinstance(value, BaseModel):
            subtables.append((key, value))
            continue
        note = f"  # {info.description}" if info.description else ""
        if value is None and isinstance(resolved.get(key), dict):
            # an optional table left out (e.g. [controller.gains]): its resolved values as a
            # commented inline table (uncommented, it is valid in this table)
            inline = ", ".join(_value(k, v) for k, v in resolved[key].items())
            lines.append(f"# {key} = {{{inline}}}{note}")
            continue
        if key in in_file:
            lines.append(_value(key, resolved.get(key, in_file[key])) + note)
        elif key in resolved:
            lines.append("# " + _value(key, resolved[key]) + note)
        else:
            lines.append(f"# {key} = ...{note or '  # optional, no default'}")
    for key, sub in subtables:
        lines.append("")
        lines += _table(sub, in_file.get(key, {}), resolved.get(key, {}), [*path, key])
    return lines


__all__ = ["TemplateError", "scenario_template", "template"]
