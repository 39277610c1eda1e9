"""Model structures as text and as JSON.

``parse_structures("oe(nb=2, nf=1:3, nk=1)")`` reads the command line's ``--model`` SPEC
(orders may be ranges ``lo:hi``, inclusive, for order selection) and returns one model
structure per combination, θ at zero (polynomials) or at the nominal values (the DC
motor). :func:`model_to_dict` and :func:`model_from_dict` write and read a model with its
θ, so an estimate can be saved and used again (``idmpc check``, the design's model).
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import re

import numpy as np

from idmpc.errors import InputError
from idmpc.models.dcmotor import DCMotorParameters, dc_motor
from idmpc.models.greybox import GreyBoxModel
from idmpc.models.polynomial import PolynomialModel

__all__ = ["SPEC_PATTERN", "model_from_dict", "model_to_dict", "order_values", "parse_structures"]

# name: (order keys in θ order, defaults); nb ≥ 1, the rest ≥ 0
_POLY = {
    "fir": ("nb", "nk"),
    "arx": ("na", "nb", "nk"),
    "oe": ("nb", "nf", "nk"),
    "armax": ("na", "nb", "nc", "nk"),
    "bj": ("nb", "nc", "nd", "nf", "nk"),
}
_DEFAULTS = {"nk": 1}
#: NAME(key=value, …) of a --model SPEC.
SPEC_PATTERN = re.compile(r"^\s*(?P<name>[A-Za-z_]\w*)\s*(?:\((?P<args>.*)\))?\s*$")


def order_values(text: str, key: str, spec: str, minimum: int | None = None) -> list[int]:
    """The orders ``text`` names: an integer or an inclusive range ``LO:HI``.

    Parameters
    ----------
    text : str
        The value after ``key=``.
    key : str
        The order's name (``nb`` must be ≥ 1, the others ≥ 0).
    spec : str
        The whole SPEC, for messages.
    minimum : int, optional
        The least value allowed (default 1 for ``nb``, 0 otherwise).

    Returns
    -------
    list of int
    """
    m = re.fullmatch(r"\s*(-?\d+)\s*(?::\s*(-?\d+)\s*)?", text)
    if not m:
        raise InputError(f"--model {spec!r}: {key}={text.strip()!r} must be an integer or a range "
                         "LO:HI (inclusive), e.g. nb=2 or nf=1:3", field="--model")
    lo = int(m.group(1))
    hi = int(m.group(2)) if m.group(2) is not None else lo
    if hi < lo:
        raise InputError(f"--model {spec!r}: the range {key}={lo}:{hi} is empty (LO > HI)", field="--model")
    least = (1 if key == "nb" else 0) if minimum is None else minimum
    if lo < least:
        raise InputError(f"--model {spec!r}: {key} must be ≥ {least}, got {lo}", field="--model")
    return list(range(lo, hi + 1))


def _polynomial(name: str, orders: dict[str, int]):
    n = {k: orders.get(k, 0) for k in ("na", "nb", "nc", "nd", "nf")}
    d = sum(n.values())
    return PolynomialModel(np.zeros(d), **n, nk=orders.get("nk", 1), structure=name)


def parse_structures(spec: str, *, Ts: float | None = None) -> list:
    """The model structures a SPEC names (several when an order is a range).

    Parameters
    ----------
    spec : str
        ``fir(nb, nk)``, ``arx(na, nb, nk)``, ``oe(nb, nf, nk)``, ``armax(na, nb, nc, nk)``,
        ``bj(nb, nc, nd, nf, nk)`` with keyword orders (``nk`` defaults to 1; ranges
        ``lo:hi``), or ``dcmotor`` / ``dcmotor(free=kS+fS+J2+ka)`` (the grey box at its
        nominal parameters).
    Ts : float, optional
        Sampling period [s] of the data; the structures take it.

    Returns
    -------
    list of models

    Examples
    --------
    >>> [m.names for m in idmpc.parse_structures("arx(na=1:2, nb=1)")]
    [('a1', 'b1'), ('a1', 'a2', 'b1')]
    """
    m = SPEC_PATTERN.match(spec or "")
    if not m:
        raise InputError(f"--model {spec!r}: expected NAME(key=value, ...), e.g. oe(nb=2, nf=2, nk=1)",
                         field="--model")
    name, args = m.group("name").lower(), (m.group("args") or "").strip()
    known = [*_POLY, "dcmotor"]
    if name not in known:
        near = difflib.get_close_matches(name, known, n=1)
        raise InputError(f"--model {spec!r}: unknown structure {name!r}"
                         + (f"; did you mean {near[0]!r}?" if near else f"; choose from {', '.join(known)}"),
                         field="--model")
    pairs = []
    for part in filter(None, (p.strip() for p in args.split(","))):
        if "=" not in part:
            raise InputError(f"--model {spec!r}: {part!r} must be key=value (orders are named: "
                             f"{name}({', '.join(k + '=…' for k in _POLY.get(name, ('free',)))}))",
                             field="--model")
        key, val = (s.strip() for s in part.split("=", 1))
        pairs.append((key, val))
    if name == "dcmotor":
        kwargs = {}
        for key, val in pairs:
            if key == "free":
                kwargs["free"] = tuple(v.strip() for v in val.split("+") if v.strip())
            elif key == "Ts":
                try:
                    kwargs["Ts"] = float(val)
                except ValueError:
                    raise InputError(f"--model {spec!r}: Ts={val!r} must be a sampling period in seconds",
                                     field="--model") from None
            else:
                raise InputError(f"--model {spec!r}: dcmotor takes free=NAME+NAME… and Ts=SECONDS, "
                                 f"not {key!r}", field="--model")
        if Ts is not None:
            if "Ts" in kwargs and abs(kwargs["Ts"] - Ts) > 1e-9 * Ts:
                raise InputError(f"--model {spec!r}: Ts={kwargs['Ts']:g} but the data are sampled at "
                                 f"{Ts:g} s", field="--model")
            kwargs["Ts"] = Ts
        return [dc_motor(**kwargs)]
    keys = _POLY[name]
    given = {}
    for key, val in pairs:
        if key not in keys:
            raise InputError(f"--model {spec!r}: {name} has orders {', '.join(keys)}, not {key!r}",
                             field="--model")
        given[key] = order_values(val, key, spec)
    missing = [k for k in keys if k not in given and k not in _DEFAULTS]
    if missing:
        raise InputError(f"--model {spec!r}: give {', '.join(k + '=…' for k in missing)} "
                         f"(e.g. {name}({', '.join(k + '=2' for k in keys if k != 'nk')}, nk=1))",
                         field="--model")
    grid = [given.get(k, [_DEFAULTS.get(k, 0)]) for k in keys]
    out = []
    for combo in itertools.product(*grid):
        model = _polynomial(name, dict(zip(keys, combo, strict=True)))
        out.append(dataclasses.replace(model, Ts=Ts) if Ts is not None else model)
    return out


def model_to_dict(model) -> dict:
    """A JSON-ready description of ``model`` with its θ (polynomial, state-space and DC motor)."""
    if isinstance(model, PolynomialModel):
        return {"structure": model.structure, **{f"n{k}": v for k, v in model.orders.items()},
                "nk": model.nk, "integrators": model.integrators, "Ts": model.Ts,
                "names": list(model.names), "theta": model.theta.tolist()}
    if isinstance(model, GreyBoxModel) and model.structure == "dcmotor":
        fixed = model.continuous.keywords["fixed"]
        return {"structure": "dcmotor", "Ts": model.Ts, "free": list(model.names),
                "parameters": dataclasses.asdict(fixed), "names": list(model.names),
                "theta": model.theta.tolist()}
    return {"structure": getattr(model, "structure", type(model).__name__),
            "names": list(getattr(model, "names", ())), "theta": np.asarray(model.theta).tolist(),
            "Ts": getattr(model, "Ts", None), "restorable": False}


def model_from_dict(d: dict, *, where: str = "model"):
    """The model :func:`model_to_dict` wrote."""
    try:
        structure = d["structure"]
        theta = np.asarray(d["theta"], dtype=float)
        if structure in _POLY or structure == "polynomial":
            return PolynomialModel(theta, na=d.get("na", 0), nb=d["nb"], nc=d.get("nc", 0),
                                   nd=d.get("nd", 0), nf=d.get("nf", 0), nk=d.get("nk", 1),
                                   structure=structure, integrators=d.get("integrators", 0),
                                   Ts=d.get("Ts"))
        if structure == "dcmotor":
            params = DCMotorParameters(**d.get("parameters", {}))
            return dc_motor(Ts=d["Ts"], free=tuple(d["free"]), parameters=params).with_theta(theta)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: not a model description written by idmpc ({type(exc).__name__}: "
                         f"{exc})", field=where) from None
    raise InputError(f"{where}: a {structure!r} model cannot be rebuilt from JSON (its structure is a "
                     "user function); pass the model itself", field=where)
