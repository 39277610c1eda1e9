"""What every scenario file shares: its error type, the checks of a section's fields
against their annotations, the build of a section from its TOML table (unknown keys named,
the nearest valid key suggested), dotted overrides (``--set``), and reading a scenario
file or a built-in by name.

Each scenario kind (linear design, plant design, MPC, MPC with excitation) writes only its
own sections; everything here is written once and read by all of them.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import numbers
import re
import tomllib
import types
import typing
from pathlib import Path

from idmpc._checks import unknown_key_message
from idmpc.errors import InputError, message_body
from idmpc.scenario.builtin import builtin_path, builtin_scenarios

__all__ = [
    "ScenarioError",
    "as_table",
    "build_fields",
    "build_section",
    "build_with_overrides",
    "check_fields",
    "check_header",
    "check_name",
    "coerce",
    "fail",
    "merge_overrides",
    "read_scenario",
    "reject_unused",
    "unknown_key",
    "used_dict",
]


class ScenarioError(InputError):
    """An invalid scenario (file or dictionary)."""


def fail(where: str, msg: str):
    raise ScenarioError(f"{where}: {msg}", field=where)


def check_fields(obj, where: str, *, inf_ok=()) -> None:
    """Check every field of a spec dataclass against its annotation (types, array lengths,
    finiteness; lists become tuples), so the API and the TOML files get the same checks.

    NaN is never a valid setting; ±inf only in the fields named in ``inf_ok``.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        tp = hints[f.name]
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(tp) or tp is dict or typing.get_origin(tp) is dict:
            continue
        path = f"{where}.{f.name}" if where else f.name
        object.__setattr__(obj, f.name, coerce(value, tp, path, allow_inf=f.name in inf_ok))


def differs(obj, name: str) -> bool:
    """Whether field ``name`` was set to something other than its default."""
    f = {g.name: g for g in dataclasses.fields(obj)}[name]
    default = f.default if f.default is not dataclasses.MISSING else (
        f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
    return getattr(obj, name) != default


def as_table(obj, used_only: bool = False) -> dict:
    """A scenario (or a section) as the table it parses from: dataclass fields by name,
    sections as tables, recursively; a section with a ``to_table(used_only)`` method (one
    whose table builds a library class, e.g. [application]) writes its own.

    Parameters
    ----------
    obj : dataclass
        A scenario or one of its sections.
    used_only : bool
        Leave out every section's fields that its chosen variant does not read
        (``unused_fields``), at any depth, so a result's provenance lists only what ran.

    Returns
    -------
    dict
    """
    if hasattr(obj, "to_table"):
        return obj.to_table(used_only)
    unused = obj.unused_fields() if used_only and hasattr(obj, "unused_fields") else set()
    out = {}
    for f in dataclasses.fields(obj):
        if f.name in unused:
            continue
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[f.name] = as_table(value, used_only)
        elif isinstance(value, list | tuple) and value and all(
                dataclasses.is_dataclass(v) and not isinstance(v, type) for v in value):
            out[f.name] = [as_table(v, used_only) for v in value]
        else:
            out[f.name] = copy.deepcopy(value)
    return out


def used_dict(obj) -> dict:
    """:func:`as_table` of the settings that run (``used_only``).

    Parameters
    ----------
    obj : dataclass
        A scenario or one of its sections.

    Returns
    -------
    dict
    """
    return as_table(obj, used_only=True)


def reject_unused(obj, where: str, why: str) -> None:
    """Fields set (away from their defaults) that the chosen variant does not read are errors."""
    for name in sorted(obj.unused_fields()):
        if differs(obj, name):
            fail(f"{where}.{name}", f"does not apply {why}; remove it")


def check_header(scenario, kind: str, what: str = "") -> None:
    """The fields every scenario file has: a plain ``name``, its ``kind``, an integer ``seed`` ≥ 0.

    Parameters
    ----------
    scenario : object
        A scenario dataclass (its ``name``, ``kind`` and, where it has one, ``seed``).
    kind : str
        The kind its class parses.
    what : str
        How the error names the kind's scenarios ("a design scenario"), optional.
    """
    check_name(scenario.name)
    if scenario.kind != kind:
        fail("kind", f"must be {kind!r}" + (f" for {what}" if what else "") + f", got {scenario.kind!r}")
    seed = getattr(scenario, "seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        fail("seed", f"must be an integer ≥ 0, got {seed!r}")


def check_name(name: str) -> None:
    """A scenario's name names its results folder: a plain file name, so it cannot escape it."""
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,127}", name):
        fail("name", "must be a plain file name (letters, digits, '.', '_', '-', '+'; it names the "
              f"results folder), got {name!r}")



def type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp)).replace("typing.", "")


def coerce(value, tp, where: str, *, allow_inf: bool = False):
    """Check and convert a TOML value to the annotated type (no silent broadcasting).

    Floats must not be NaN, and must be finite unless ``allow_inf``.
    """
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(value, a, where, allow_inf=allow_inf)
            except ScenarioError as exc:
                errors.append(str(exc))
        raise ScenarioError(errors[0] if errors else f"{where}: invalid value {value!r}", field=where)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict) and hasattr(tp, "from_value"):
            value = tp.from_value(value)     # a section written in a short form (e.g. a list)
        if not isinstance(value, dict):
            fail(where, f"must be a table, got {type(value).__name__}")
        return build_section(tp, value, where)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            fail(where, f"must be an array, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{where}[{i}]", allow_inf=allow_inf)
                         for i, v in enumerate(value))
        if len(value) != len(args):
            fail(where, f"must be an array of {len(args)} values, got {len(value)}")
        return tuple(coerce(v, a, f"{where}[{i}]", allow_inf=allow_inf)
                     for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            fail(where, f"must be a number, got {type(value).__name__} {value!r}")
        v = float(value)
        if v != v:
            fail(where, "must be a number, got nan")
        if not allow_inf and v in (float("inf"), float("-inf")):
            fail(where, f"must be finite, got {v}")
        return v
    if tp is int:
        if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
            value = int(value)          # 500.0 from a computation is the integer 500
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            fail(where, f"must be an integer, got {type(value).__name__} {value!r}")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            fail(where, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(where, f"must be a string, got {type(value).__name__} {value!r}")
        return value
    return value


def build_section(cls, data: dict, where: str):
    """``cls`` from its table ``data``: each key checked against the field's annotation
    (:func:`coerce`), an unknown key named with the nearest valid one. A class with a
    ``from_table(data, where)`` classmethod builds itself (a table that picks a library
    class by a kind, e.g. [application]).

    Parameters
    ----------
    cls : type
        A dataclass.
    data : dict
        Its table.
    where : str
        The table's dotted name, for error messages.

    Returns
    -------
    object
        The instance.
    """
    if hasattr(cls, "from_table"):
        return cls.from_table(data, where)
    return build_fields(cls, data, where)


def unknown_key(path: str, key: str, valid) -> None:
    """Raise the error of an unknown key: the nearest valid key, or all of them.

    Parameters
    ----------
    path : str
        The key's dotted name.
    key : str
        The key.
    valid : sequence of str
        The keys the table accepts.
    """
    fail(path, unknown_key_message(key, valid))


def build_fields(cls, data: dict, where: str, extra=()):
    """``cls(**data)`` with each value coerced to its field's annotation (±inf allowed:
    the class decides). A key that is no field of ``cls`` is an error naming the nearest of
    the fields and of ``extra`` (other keys the same table accepts).

    Parameters
    ----------
    cls : type
        A dataclass.
    data : dict
        The keys of the table for ``cls``.
    where : str
        The table's dotted name.
    extra : sequence of str
        Keys of the same table that other classes read (suggested for a misspelt key).

    Returns
    -------
    object
        The instance; a ValueError or TypeError of its constructor is a ScenarioError
        naming ``where.field`` when the error names its field.
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in data.items():
        path = f"{where}.{key}" if where else key
        if key not in names:
            unknown_key(path, key, [*names, *extra])
        kwargs[key] = coerce(value, hints[key], path, allow_inf=True)  # inf: the class decides
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        f, msg = getattr(exc, "field", None), str(exc)
        if f and re.split(r"[\[.]", f)[0] in names and not isinstance(exc, ScenarioError):
            fail(f"{where}.{f}" if where else f, message_body(exc))
        fail(where or "scenario", msg)


#: Fields that choose a variant of their section (the fields the others read depend on them).
SELECTORS = ("model.structure", "application.controller", "design.family", "design.frequencies",
             "design.application_set",
             "experiment.loop", "hessian.method", "task.reference", "mpc.terminal", "mpc.Q", "mpc.R",
             "mpc.P")


def build_with_overrides(cls, data: dict, overrides: dict, where: str = ""):
    """``cls`` from ``data`` with dotted ``overrides`` merged in.

    An override of a selector (``model.structure = "arx"``, ``application.controller =
    "hessian"``…) makes some fields of the file inapplicable, in its own section or another
    (a given Hessian has no boundary set to search); those, and only those (never a field
    the user gave in the overrides, never without a selector override), are dropped instead
    of reported.
    """
    merged = merge_overrides(data, overrides)
    selected = any(k in SELECTORS for k in overrides)
    for _ in range(64):
        try:
            return build_section(cls, merged, where)
        except ScenarioError as exc:
            f = exc.field
            if (not f or "does not apply" not in str(exc) or f in overrides or not selected
                    or not drop_field(merged, f)):
                raise
    raise ScenarioError("scenario: too many fields made inapplicable by the overrides")


def drop_field(data: dict, dotted: str) -> bool:
    node = data
    *parents, last = dotted.split(".")
    for p in parents:
        node = node.get(p) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            return False
    return node.pop(last, None) is not None


def merge_overrides(data: dict, overrides: dict) -> dict:
    out = copy.deepcopy(data)
    for dotted, value in overrides.items():
        node = out
        parts = dotted.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{dotted}: {p} is not a table (it holds {node!r}); set {p} "
                                    "itself", field=dotted)
        node[parts[-1]] = value
    return out


def read_scenario(source) -> tuple[dict, Path]:
    """The TOML table of a scenario file, or of a built-in scenario by name.

    Parameters
    ----------
    source : str or path
        A TOML file, or the name of a built-in scenario (see :func:`builtin_scenarios`).

    Returns
    -------
    data : dict
        The file's tables, unvalidated.
    path : Path
        The file that was read.
    """
    path = Path(source)
    if not path.is_file() and not path.suffix:  # a built-in name (even if a folder has that name)
        names = builtin_scenarios()
        if source not in names:
            near = difflib.get_close_matches(str(source), names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ScenarioError(f"scenario {source!r} is neither a file nor a built-in{hint} "
                                f"(built-ins: {', '.join(names)})")
        path = builtin_path(source)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from exc
    return data, path
