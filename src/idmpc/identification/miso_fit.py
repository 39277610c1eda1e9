"""Output-error and Box–Jenkins models of records with several inputs and outputs: one
multi-input model per output (:class:`~idmpc.models.miso.MISOPolynomial`), each by
prediction-error minimization from single-channel OE starts, its orders chosen by the
validation record's simulation fit.

The orders come from the single-channel structure grammar (``oe(nb=1:3,nf=1:3,nk=1)``,
``bj(nb=…,nc=…,nd=…,nf=…,nk=…)``): each structure of the grid gives every input of an output
the same orders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc.errors import InputError, StabilityError
from idmpc.identification.data import IOData
from idmpc.identification.estimate import Estimate
from idmpc.identification.fit import check_miso_data, identify, pem
from idmpc.identification.validate import nrmse_fit
from idmpc.models.miso import MISOPolynomial
from idmpc.models.spec import parse_structures
from idmpc.models.structures import fir, output_error

__all__ = ["LINEAR_FAMILIES", "MISOSelection", "identify_miso", "miso_order_selection", "miso_structures"]

# the families a record of several channels takes one model per output of
MISO_FAMILIES = ("oe", "bj")

# the linear baselines a plant model is compared with, by default (every record: one input
# and one output, or several)
LINEAR_FAMILIES = ("ss(n=2:6)", "arx(na=1:4,nb=1:4,nk=1)", "oe(nb=1:3,nf=1:3,nk=1)")


def miso_structures(spec: str, nu: int, Ts: float) -> list[MISOPolynomial]:
    """The multi-input structures of a family spec (every input the same orders).

    Parameters
    ----------
    spec : str
        ``oe(...)`` or ``bj(...)`` in the structure grammar of :func:`~idmpc.parse_structures`.
    nu : int
        Inputs.
    Ts : float
        Sampling period [s].

    Returns
    -------
    list of MISOPolynomial
        At zero θ.
    """
    name = spec.split("(", 1)[0].strip().lower()
    if name not in MISO_FAMILIES:
        raise InputError(f"--linear {spec!r}: the multi-input polynomial families are "
                         f"{' and '.join(MISO_FAMILIES)} (one model per output), not {name}; armax is "
                         "single-channel only, and ss(…), arx(…) are the multivariable families",
                         field="--linear")
    out = []
    for s in parse_structures(spec, Ts=Ts):
        o = s.orders
        d = nu * (o["b"] + o["f"]) + o["c"] + o["d"]
        out.append(MISOPolynomial(np.zeros(d), (o["b"],) * nu, (o["f"],) * nu, (s.nk,) * nu, o["c"], o["d"],
                                  Ts))
    return out


def _output(data: IOData, j: int) -> IOData:
    """Output j of a record, with every input and the experiments' boundaries."""
    return IOData(data.U, data.Y[:, j], data.Ts, input_name=data.input_names,
                  output_name=data.output_names[j], starts=data.starts, source=data.source)


def _siso(b0, f0, nk: int, u: np.ndarray, y: np.ndarray, data: IOData):
    """(b, f) of the single-channel OE (FIR where nf = 0) of y on one input, from (b0, f0)
    or, where they are None, its ARX start."""
    model = (output_error(np.zeros(b0.size), np.zeros(f0.size), nk=nk) if f0.size
             else fir(np.zeros(b0.size), nk=nk))
    d = IOData(u, y, data.Ts, starts=data.starts)
    if not f0.size:
        return identify(model, d).theta, f0
    start = np.concatenate([b0, f0]) if np.any(b0) else "arx"
    th = identify(model, d, theta_init=start).theta
    return th[: b0.size], th[b0.size :]


def _start(structure: MISOPolynomial, data: IOData) -> np.ndarray:
    """θ for the joint minimization: each input's single-channel OE with the others' part
    as noise (consistent for independent inputs), then once more on the output less the
    other inputs' fitted parts (a backfitting pass)."""
    U, y = data.U, data.Y[:, 0]
    nu = structure.n_inputs
    b = [np.zeros(n) for n in structure.nb]
    f = [np.zeros(n) for n in structure.nf]

    def part(i):
        m = MISOPolynomial(np.concatenate([b[i], f[i]]), (structure.nb[i],), (structure.nf[i],),
                           (structure.nk[i],))
        return np.concatenate([m.simulate(uu) for _, uu in IOData(U[:, i], y, data.Ts, starts=data.starts)
                               .segments()])

    for sweep in range(2):
        for i in range(nu):
            others = sum((part(j) for j in range(nu) if j != i), np.zeros_like(y)) if sweep else 0.0
            b[i], f[i] = _siso(b[i], f[i], structure.nk[i], U[:, i], y - others, data)
    return np.concatenate([*b, *f, np.zeros(structure.nc + structure.nd)])


def identify_miso(structure: MISOPolynomial, data: IOData, **options) -> Estimate:
    """θ̂ of one output's multi-input model by prediction-error minimization from the
    single-channel starts (:func:`~idmpc.identification.fit.pem`: exact Jacobians, cov θ̂ = λ̂ (ΣψψᵀW)⁻¹).

    Parameters
    ----------
    structure : MISOPolynomial
        The orders (its θ unused).
    data : IOData
        The inputs and the one output (operating point removed).
    **options
        ``skip``, ``max_iterations``, ``tol``, ``allow_singular`` of pem.

    Returns
    -------
    Estimate
    """
    check_miso_data(structure.n_inputs, data)
    return pem(structure, data, theta_init=_start(structure, data), **options)


@dataclass(frozen=True, eq=False)
class MISOSelection:
    """The best multi-input model of each output by the validation fit.

    Attributes
    ----------
    estimates : list of Estimate
        One per output (``estimate.model`` a MISOPolynomial).
    rows : list of list of dict
        Per output, every structure tried: ``structure``, ``fit_percent`` (or ``error``).
    """

    estimates: list
    rows: list

    def __post_init__(self):
        object.__setattr__(self, "estimates", list(self.estimates))

    @property
    def structure(self) -> str:
        """The chosen structures, output by output."""
        return "; ".join(e.model.label for e in self.estimates)

    @property
    def n_poles(self) -> int:
        return sum(e.model.n_poles for e in self.estimates)

    def predict(self, data: IOData, horizon: int | None = None) -> np.ndarray:
        """ŷ of every output on ``data`` (each experiment from rest).

        Parameters
        ----------
        data : IOData
            The same inputs and outputs as the estimation record.
        horizon : int, optional
            k of k-step-ahead predictions; None: the simulation.

        Returns
        -------
        ndarray, shape (N, ny)
        """
        return np.column_stack([
            np.concatenate([e.model.predict(y[:, 0] if y.ndim == 2 else y, u, horizon)
                            for y, u in _output(data, j).segments()])
            for j, e in enumerate(self.estimates)])


def miso_order_selection(spec: str, data: IOData, validation: IOData, **options) -> MISOSelection:
    """Per output, the structure of the family ``spec`` whose estimate simulates the
    validation record best (NRMSE fit).

    Parameters
    ----------
    spec : str
        ``oe(…)`` or ``bj(…)`` with order ranges.
    data, validation : IOData
        Estimation and validation records (the same channels; operating point removed).
    **options
        Passed to :func:`identify_miso`.

    Returns
    -------
    MISOSelection

    Raises
    ------
    InputError
        A family other than OE/BJ.
    StabilityError
        No structure of an output gave a stable model.
    """
    structures = miso_structures(spec, data.nu, data.Ts)
    estimates, rows = [], []
    for j in range(data.ny):
        est_j, val_j = _output(data, j), _output(validation, j)
        best, tried = None, []
        for s in structures:
            try:
                e = identify_miso(s, est_j, **options)
                e.model.check_predictor()
            except (ValueError, ArithmeticError) as exc:   # (StabilityError, SolverError …)
                tried.append({"structure": s.label, "error": str(exc)})
                continue
            y_sim = np.concatenate([e.model.simulate(u) for _, u in val_j.segments()])
            fit = nrmse_fit(val_j.y, y_sim)
            tried.append({"structure": s.label, "fit_percent": fit})
            if best is None or fit > best[1]:
                best = (e, fit)
        if best is None:
            raise StabilityError(f"--linear {spec!r}: no structure gave a stable model of output "
                                 f"{data.output_names[j]!r}: " + "; ".join(r["error"] for r in tried))
        estimates.append(best[0])
        rows.append(tried)
    return MISOSelection(estimates, rows)
