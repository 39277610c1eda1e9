"""Sections whose selector key picks a library class (``controller``, ``kind``): the
section's own keys beside the chosen class's fields, in one flat table, built and written
back the same way for every such section ([application] of each design kind)."""

from __future__ import annotations

import copy
import dataclasses

from idmpc.scenario.base import as_table, build_fields, fail, unknown_key

__all__ = ["build_chosen", "check_choice", "chosen_table", "field_names"]


def field_names(cls) -> tuple[str, ...]:
    """The fields of a dataclass, in order."""
    return tuple(f.name for f in dataclasses.fields(cls))


def check_choice(kind, path: str, kinds) -> None:
    """A selector's value must be one of ``kinds`` (named in the error)."""
    if kind not in kinds:
        words = ", ".join(repr(k) for k in kinds[:-1]) + f" or {kinds[-1]!r}"
        fail(path, f"must be {words}, got {kind!r}")


def build_chosen(cls, data: dict, where: str, *, registry: dict, selector: str, slot: str, kinds=None):
    """A section whose ``selector`` key picks a library class of ``registry``: the section's
    own fields from the table, its other keys that class's fields, built into the field
    ``slot`` (so every setting of the class is a key, checked by the class itself).

    A key of another class of the registry is refused only when it differs from that class's
    default (as for every section, a field that does not apply is an error when changed).

    Parameters
    ----------
    cls : type
        The section's dataclass (its fields: ``selector``, ``slot`` and its own).
    data : dict
        The table.
    where : str
        Its dotted name.
    registry : dict
        Selector value → library class.
    selector, slot : str
        The field that picks the class and the field that holds its instance.
    kinds : sequence of str, optional
        Every valid selector value (default the registry's; others build no class).

    Returns
    -------
    object
        The section.
    """
    kinds = tuple(kinds or registry)
    default = {f.name: f.default for f in dataclasses.fields(cls)}[selector]
    kind = data.get(selector, default)
    if isinstance(kind, str):
        check_choice(kind, f"{where}.{selector}", kinds)
    chosen = registry.get(kind) if isinstance(kind, str) else None
    own = [n for n in field_names(cls) if n != slot]
    names = field_names(chosen) if chosen is not None else ()
    rest = {k: v for k, v in data.items() if k not in own}
    foreign = {}
    for key, value in rest.items():
        owners = [c for c in registry.values() if key in field_names(c)]
        if key in names:
            continue
        if not owners:
            unknown_key(f"{where}.{key}", key, [*own, *names])
        foreign[key] = (value, owners[0])
    settings = (build_fields(chosen, {k: v for k, v in rest.items() if k in names}, where, extra=own)
                if chosen is not None else None)
    spec = build_fields(cls, {**{k: v for k, v in data.items() if k in own}, slot: settings}, where)
    for key, (value, owner) in foreign.items():
        if value != {f.name: f.default for f in dataclasses.fields(owner)}[key]:
            fail(f"{where}.{key}", f"does not apply to {selector} {kind!r}; remove it")
    return spec


def chosen_table(obj, slot: str, used_only: bool = False) -> dict:
    """The flat table :func:`build_chosen` reads back into ``obj``: its own fields (those its
    variant reads, with ``used_only``) beside the chosen class's.

    Parameters
    ----------
    obj : dataclass
        A section built by :func:`build_chosen`.
    slot : str
        The field holding the chosen class's instance.
    used_only : bool
        Leave out the section's fields its variant does not read.

    Returns
    -------
    dict
    """
    unused = obj.unused_fields() if used_only and hasattr(obj, "unused_fields") else set()
    out = {}
    for name in field_names(type(obj)):
        value = getattr(obj, name)
        if name == slot:
            if value is not None:
                out.update(as_table(value))
        elif name not in unused:
            out[name] = (as_table(value, used_only) if dataclasses.is_dataclass(value)
                         else copy.deepcopy(value))
    return out
