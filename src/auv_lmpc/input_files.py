"""Reading the user's TOML files (scenarios, vehicles) and explaining their mistakes.

:func:`read_toml` turns every way a file can be unreadable — not UTF-8, not TOML,
nested too deeply for the parser — into one error naming the file (and the line or
byte). :func:`describe_validation_error` turns pydantic's errors into one line per
field: the dotted field path, the problem, what was given, and for a misspelt key the
nearest valid one ("did you mean `horizon`?").

Examples
--------
>>> from pydantic import BaseModel, ConfigDict, ValidationError
>>> class Settings(BaseModel):
...     model_config = ConfigDict(extra="forbid")
...     horizon: int = 7
>>> try:
...     Settings.model_validate({"horizn": 3})
... except ValidationError as exc:
...     print(describe_validation_error(exc, Settings)[0])
  horizn: unknown key; did you mean `horizon`? (remove it or check its spelling)
"""

from __future__ import annotations

import difflib
import re
import tomllib
import types
import typing
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, ValidationError


def read_toml(data: bytes, source: str, error: type[ValueError] = ValueError) -> dict[str, Any]:
    """Parse the bytes of the TOML file ``source``; raise ``error`` naming the file.

    Examples
    --------
    >>> read_toml(b"a = 1", "x.toml")
    {'a': 1}
    >>> read_toml(b"# caf\\xe9", "x.toml")
    Traceback (most recent call last):
    ...
    ValueError: x.toml: not UTF-8 text (byte 0xe9 at line 1, offset 5); save the file as UTF-8
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error(
            f"{source}: not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line}, offset "
            f"{exc.start}); save the file as UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(
            f"{source}: arrays or tables are nested too deeply to read; a scenario needs at"
            " most two levels"
        ) from None


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation may hold (through ``X | None``, ``Annotated``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _models_in(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]
    return []


def valid_keys(root: type[BaseModel], location: Sequence[str | int]) -> list[str]:
    """The keys a table at ``location`` (dotted path below ``root``) may hold; empty if
    the location is not a table of a known model. A part that names a tagged-union member
    (pydantic inserts the ``kind`` tag: ``controller.lmpc``) selects that member.

    Examples
    --------
    >>> from auv_lmpc.scenario import Scenario
    >>> "horizon" in valid_keys(Scenario, ["controller", "lmpc"])
    True
    """
    models: list[type[BaseModel]] = [root]
    for part in location:
        nxt: list[type[BaseModel]] = []
        for model in models:
            field = model.model_fields.get(str(part))
            if field is not None:
                nxt += _models_in(field.annotation)
        tagged = [
            m
            for m in models
            if "kind" in m.model_fields
            and str(part) in typing.get_args(m.model_fields["kind"].annotation)
        ]
        models = nxt or tagged
        if not models:
            return []
    if len(models) > 1:
        return []
    return [
        name
        for name, field in models[0].model_fields.items()
        if not field.exclude and name != "base_dir"
    ]


def nearest_key(key: str, candidates: Sequence[str]) -> str | None:
    """The candidate closest to a misspelt ``key``, if one is close enough.

    Examples
    --------
    >>> nearest_key("horizn", ["horizon", "Q", "R"])
    'horizon'
    >>> nearest_key("zzz", ["horizon"]) is None
    True
    """
    matches = difflib.get_close_matches(key, list(candidates), n=1, cutoff=0.6)
    if not matches:
        lowered = {c.lower(): c for c in candidates}
        if key.lower() in lowered:
            return lowered[key.lower()]
        return None
    return matches[0]


def describe_validation_error(
    exc: ValidationError, root: type[BaseModel], *, kinds: Sequence[str] = ()
) -> list[str]:
    """One indented line per error of ``exc``: ``  field.path: problem (got value)``.

    ``root`` is the model that was validated (for the valid keys near a misspelt one);
    ``kinds`` are the tags of its tagged union (``controller.kind``): the tag pydantic
    inserts into a location (``controller.lmpc.horizon``) is dropped, and an unknown or
    missing tag lists them. A whole-model error whose message starts with a field name
    (``"duration must ..."``) is filed under that field.
    """
    lines: list[str] = []
    for err in exc.errors():
        raw = [str(p) for p in err["loc"]]
        loc = [p for i, p in enumerate(raw) if not (i == 1 and p in kinds)]
        msg = str(err["msg"]).removeprefix("Value error, ")
        if not loc:
            named = re.match(r"([a-z_]+(?:\.[a-z_]+)*)", msg)
            if named and named.group(1).split(".")[0] in root.model_fields:
                loc = [named.group(1)]
        field = ".".join(loc) or "(top level)"
        kind_list = ", ".join(kinds)
        if err["type"] == "union_tag_not_found":
            field = f"{field}.kind"
            msg = f"required key is missing; use one of: {kind_list}"
        elif err["type"] == "union_tag_invalid":
            tag = (err.get("ctx") or {}).get("tag")
            msg = f"unknown {loc[-1] if loc else ''} kind {str(tag)!r}; use one of: {kind_list}"
        elif err["type"] == "extra_forbidden":
            owners = _other_kinds_with(root, raw, kinds)
            near = nearest_key(raw[-1], valid_keys(root, raw[:-1]))
            if owners:
                msg = (
                    f"not a setting of {raw[0]}.kind = {raw[1]!r} (only of"
                    f" {', '.join(repr(k) for k in owners)}); remove it or change the kind"
                )
            elif near is not None:
                msg = f"unknown key; did you mean `{near}`? (remove it or check its spelling)"
            else:
                msg = "unknown key (remove it or check its spelling)"
        elif (
            err["type"] == "missing"
            and loc
            and loc[-1].isdigit()
            and isinstance(err.get("input"), list | tuple)
        ):  # an entry of a fixed-length array
            field = ".".join(loc[:-1])
            needed = 1 + max(
                int(e["loc"][-1])
                for e in exc.errors()
                if e["type"] == "missing" and e["loc"][:-1] == err["loc"][:-1]
            )
            msg = f"needs {needed} entries, {len(err['input'])} given"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif err["type"] == "too_long" and "max_length" in (err.get("ctx") or {}):
            ctx = err["ctx"]
            msg = f"too many entries: {ctx['actual_length']} given, at most {ctx['max_length']}"
        value = err.get("input")
        quiet = ("missing", "extra_forbidden", "union_tag_not_found", "union_tag_invalid")
        shown = "" if err["type"] in quiet or isinstance(value, dict) else f" (got {_short(value)})"
        line = f"  {field}: {msg.removeprefix(f'{field}: ')}{shown}"
        if line not in lines:  # one line for the entries missing from one array
            lines.append(line)
    return lines


def _other_kinds_with(root: type[BaseModel], raw: Sequence[str], kinds: Sequence[str]) -> list[str]:
    """The other kinds of a tagged union whose table takes the key ``raw[-1]`` that the
    kind ``raw[1]`` rejected (``["controller", "pid", "horizon"]`` -> lmpc, nmpc, ...)."""
    if len(raw) < 3 or raw[1] not in kinds:
        return []
    return [
        k for k in kinds if k != raw[1] and raw[-1] in valid_keys(root, [raw[0], k, *raw[2:-1]])
    ]


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


__all__ = [
    "describe_validation_error",
    "nearest_key",
    "read_toml",
    "valid_keys",
]
