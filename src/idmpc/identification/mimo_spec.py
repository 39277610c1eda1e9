"""Multivariable identification methods named as text (``idmpc identify --model SPEC``).

* ``ss`` / ``ss(n=4)`` / ``ss(n=2:6)``: subspace start, then prediction error in the
  canonical form, G first and then the noise model (the order from the singular values
  when n is not given; a range is an order selection); ``ss(n=4, noise=0)`` for output
  error.
* ``n4sid`` / ``n4sid(n=4)``: the subspace estimate alone.
* ``arx(na=2, nb=2, nk=1)``, ``fir(nb=10, nk=1)``: least squares (nb, nk for every pair).
* ``quadtank`` / ``quadtank(point=non-minimum-phase)``: the quadruple tank's grey box in
  (γ₁, γ₂, k₁, k₂), started at the published values.
"""

from __future__ import annotations

import difflib
import itertools
from dataclasses import dataclass, field

import numpy as np

from idmpc.errors import InputError, NumericalError
from idmpc.identification.arx_mimo import arx_mimo
from idmpc.identification.data import IOData
from idmpc.identification.pem_ss import pem_ss
from idmpc.identification.subspace import n4sid
from idmpc.models.canonical import canonical_form
from idmpc.models.quadtank import quadtank_greybox
from idmpc.models.spec import SPEC_PATTERN, order_values
from idmpc.plants.quadtank import OPERATING_POINTS

__all__ = ["MIMO_METHODS", "MIMOMethod", "parse_mimo_spec"]

#: method → its order keys.
MIMO_METHODS = {"ss": ("n", "noise"), "n4sid": ("n",), "arx": ("na", "nb", "nk"), "fir": ("nb", "nk"),
                "quadtank": ("point",)}


@dataclass(frozen=True)
class MIMOMethod:
    """One multivariable identification to run.

    Attributes
    ----------
    method : str
        A key of :data:`MIMO_METHODS`.
    options : dict
        Its orders and options (``n`` None: read from the singular values).
    """

    method: str
    options: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        """SPEC text of this one method, e.g. ``ss(n=4)``."""
        args = ", ".join(f"{k}={v}" for k, v in self.options.items() if v is not None)
        return f"{self.method}({args})" if args else self.method

    def run(self, data: IOData, x0: str = "estimate"):
        """Identify on ``data``.

        Parameters
        ----------
        data : IOData
            Multivariable data (signals around zero).
        x0 : {"estimate", "zero"}
            The prediction-error step's initial state (see :func:`pem_ss`).

        Returns
        -------
        tuple
            (estimate, subspace result or None): an SSEstimate, a SubspaceResult or an
            ARXEstimate, and the subspace step that started it.
        """
        o = self.options
        if self.method in ("ss", "n4sid"):
            sub = n4sid(data, order=o.get("n"))
            if self.method == "n4sid":
                return sub, sub
            return _state_space(sub, data, bool(o.get("noise", 1)), x0), sub
        if self.method == "quadtank":
            gb = quadtank_greybox(o.get("point", "minimum-phase"), Ts=data.Ts)
            return pem_ss(gb, data, x0=x0), None
        na = o.get("na", 0) if self.method == "arx" else 0
        return arx_mimo(data, na, o["nb"], o.get("nk", 1)), None


def _state_space(sub, data: IOData, noise: bool, x0: str):
    """Prediction error in the canonical form from a subspace estimate: G first (output
    error from the subspace A, B, C), then the noise model from K = 0, and also from the
    subspace K; the lower criterion wins. A subspace K fitted to poor VARX innovations can
    sit where no path of stable predictors leads to the optimum; K = 0 after an output-error
    fit always starts inside."""
    oe = pem_ss(canonical_form(sub.model, noise=False)[0], data, x0=x0)
    if not noise:
        return oe
    m = oe.model
    from_oe = pem_ss(canonical_form(m.with_noise(np.zeros((m.order, m.ny)), None))[0], data, x0=x0)
    try:
        from_sub = pem_ss(canonical_form(sub.model)[0], data, x0=x0)
    except NumericalError:
        return from_oe
    return min((from_oe, from_sub), key=lambda e: e.cost)


def parse_mimo_spec(spec: str) -> list[MIMOMethod]:
    """The methods a SPEC names (several when an order is a range).

    Parameters
    ----------
    spec : str
        See the module docstring.

    Returns
    -------
    list of MIMOMethod
    """
    m = SPEC_PATTERN.match(spec or "")
    if not m:
        raise InputError(f"--model {spec!r}: expected NAME(key=value, ...), e.g. ss(n=4)", field="--model")
    name, args = m.group("name").lower(), (m.group("args") or "").strip()
    if name not in MIMO_METHODS:
        near = difflib.get_close_matches(name, MIMO_METHODS, n=1)
        raise InputError(f"--model {spec!r}: {name!r} is not a method for several inputs or outputs"
                         + (f"; did you mean {near[0]!r}?" if near else
                            f"; use one of {', '.join(MIMO_METHODS)}"), field="--model")
    keys = MIMO_METHODS[name]
    grid: dict = {}
    for part in filter(None, (p.strip() for p in args.split(","))):
        key, eq, val = (s.strip() for s in part.partition("="))
        if not eq or key not in keys:
            raise InputError(f"--model {spec!r}: {name} takes {', '.join(k + '=…' for k in keys)}, not "
                             f"{part!r}", field="--model")
        if key == "point":
            if val not in OPERATING_POINTS:
                raise InputError(f"--model {spec!r}: point must be one of {sorted(OPERATING_POINTS)}",
                                 field="--model")
            grid[key] = [val]
            continue
        values = order_values(val, key, spec, minimum=1 if key in ("n", "nb") else 0)
        if key == "noise" and not set(values) <= {0, 1}:
            raise InputError(f"--model {spec!r}: noise must be 1 (estimate K) or 0 (output error)",
                             field="--model")
        grid[key] = values
    if name in ("arx", "fir") and "nb" not in grid:
        raise InputError(f"--model {spec!r}: give nb=… (coefficients per input–output pair)", field="--model")
    if name == "arx" and "na" not in grid:
        raise InputError(f"--model {spec!r}: give na=… (0 is FIR)", field="--model")
    names = list(grid)
    return [MIMOMethod(name, dict(zip(names, combo, strict=True)))
            for combo in itertools.product(*(grid[k] for k in names))]
