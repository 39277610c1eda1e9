"""A multivariable model from measured data, end to end: identify (one method or an order
range), pick the order, validate output by output, and write the results.

Order selection: on validation data by the mean simulation fit over the outputs, otherwise
by BIC = N log det Λ̂ + d log N (or AIC = N log det Λ̂ + 2 d), with N the samples and d the
estimated parameters.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idmpc.errors import InputError, NumericalError
from idmpc.identification.data import IOData
from idmpc.identification.mimo_spec import parse_mimo_spec
from idmpc.identification.subspace import SubspaceResult
from idmpc.identification.validate_mimo import MIMOValidation, validate_mimo
from idmpc.io import write_json
from idmpc.plotting import mimo_compare_figure, singular_value_figure

__all__ = ["MIMOIdentification", "identify_mimo"]

_CRITERIA = ("fit", "aic", "bic")


@dataclass(frozen=True, eq=False)
class MIMOIdentification:
    """The result of :func:`identify_mimo`.

    Attributes
    ----------
    data : IOData
        The estimation data.
    spec : str
        The --model SPEC.
    estimate : SSEstimate, SubspaceResult or ARXEstimate
        The chosen model.
    subspace : SubspaceResult or None
        The subspace step of the chosen model (its singular values).
    validation : MIMOValidation
        Fits and tests on the validation data (or the estimation data when none).
    estimation_tests : MIMOValidation
        The same on the estimation data.
    table : list of dict
        One row per candidate: label, parameters, log det Λ̂, AIC, BIC, validation fit.
    best : int
        Index of the chosen row.
    criterion : str
    validation_source : str or None
    notes : tuple of str
    """

    data: IOData
    spec: str
    estimate: object
    subspace: SubspaceResult | None
    validation: MIMOValidation
    estimation_tests: MIMOValidation
    table: list
    best: int
    criterion: str
    validation_source: str | None
    notes: tuple

    @property
    def model(self):
        """The chosen :class:`~idmpc.models.innovations.InnovationsModel` (with Λ̂)."""
        return self.estimate.model

    def to_dict(self) -> dict:
        """result.json's content."""
        d = self.data
        return {
            "data": {"source": d.source, "N": len(d), "Ts": d.Ts, "experiments": d.n_experiments,
                     "inputs": [{"name": n, "unit": u} for n, u in zip(d.input_names, d.input_units,
                                                                      strict=True)],
                     "outputs": [{"name": n, "unit": u} for n, u in zip(d.output_names, d.output_units,
                                                                       strict=True)],
                     "offsets": {"u": d.offsets[0], "y": d.offsets[1]},
                     "validation": self.validation_source},
            "model_spec": self.spec,
            "estimate": {"structure": self.table[self.best]["structure"], **self.estimate.to_dict()},
            "validation": {"on": "validation" if self.validation_source else "estimation",
                           **self.validation.to_dict()},
            "residuals_estimation": self.estimation_tests.to_dict(),
            "order_selection": {"criterion": self.criterion, "best": self.table[self.best]["structure"],
                                "table": self.table} if len(self.table) > 1 else None,
            "notes": list(self.notes),
        }

    def write(self, folder, extra: dict | None = None) -> list[Path]:
        """result.json, model.json, compare.png (one panel per output) and, after a subspace
        step, singular_values.png into ``folder``.

        Parameters
        ----------
        folder : path
        extra : dict, optional
            More top-level entries of result.json (timing, provenance).

        Returns
        -------
        list of Path
            The files written.
        """
        out = Path(folder)
        written = [write_json(out / "model.json", self.model.to_dict()),
                   mimo_compare_figure(out / "compare.png", self.validation,
                                       title=f"{self.table[self.best]['structure']} on "
                                       f"{self.validation_source or self.data.source or 'the data'}")]
        if self.subspace is not None:
            written.append(singular_value_figure(out / "singular_values.png", self.subspace))
        written.append(write_json(out / "result.json", {**self.to_dict(), **(extra or {})}))
        return written


def _row(label: str, est, data: IOData, validation: IOData | None) -> dict:
    m = est.model
    lam = m.noise_covariance
    N = len(data)
    d = int(est.theta.size) if hasattr(est, "theta") else _subspace_params(m)
    logdet = float(np.linalg.slogdet(lam)[1])
    row = {"structure": label, "order": m.order, "parameters": d, "logdet_lambda": logdet,
           "aic": N * logdet + 2 * d, "bic": N * logdet + d * np.log(N)}
    if validation is not None:
        row["validation_fit_percent"] = float(np.mean(validate_mimo(est, validation).simulation_fit))
    return row


def _subspace_params(m) -> int:
    """The free parameters of an order-n innovations model: the canonical form's count
    (:meth:`~idmpc.models.canonical.CanonicalStateSpace.n_params_for` for any indices)."""
    n, nu, ny = m.order, m.nu, m.ny
    return n * ny + n * nu + n * ny


def identify_mimo(data: IOData, spec: str, validation: IOData | None = None, *, criterion: str | None = None,
                  horizon: int = 5, lags: int = 25, level: float = 0.99,
                  x0: str = "estimate") -> MIMOIdentification:
    """Identify, choose and validate a multivariable model.

    Parameters
    ----------
    data : IOData
        Estimation data (signals around zero: ``data.detrend()``).
    spec : str
        Method and orders (:func:`~idmpc.identification.mimo_spec.parse_mimo_spec`):
        ``ss``, ``ss(n=2:6)``, ``n4sid(n=4)``, ``arx(na=2, nb=2, nk=1)``, ``quadtank``.
    validation : IOData, optional
        Fresh data for the fits, the tests and the order choice.
    criterion : {"fit", "aic", "bic"}, optional
        How an order range picks its model; default "fit" with validation data, else "bic".
    horizon : int
        k of the k-step prediction fit.
    lags : int
        Largest lag of the residual tests.
    level : float
        Confidence of each test.
    x0 : {"estimate", "zero"}
        Estimate the initial state (data that do not start at rest) or start at zero
        (data from rest: estimating x₀ with a free noise model lets a slow predictor mode
        absorb low-frequency noise).

    Returns
    -------
    MIMOIdentification
    """
    methods = parse_mimo_spec(spec)
    if validation is not None and (validation.nu, validation.ny) != (data.nu, data.ny):
        raise InputError(f"the validation data have {validation.nu} inputs and {validation.ny} outputs, the "
                         f"estimation data {data.nu} and {data.ny}", field="--validation")
    criterion = criterion or ("fit" if validation is not None else "bic")
    if criterion not in _CRITERIA:
        raise InputError(f"criterion must be one of {_CRITERIA} for several channels, got {criterion!r}",
                         field="--criterion")
    if criterion == "fit" and validation is None:
        raise InputError("criterion 'fit' needs --validation data", field="--criterion")
    runs, table = [], []
    for m in methods:
        try:
            est, sub = m.run(data, x0)
        except NumericalError as exc:
            if len(methods) == 1:
                raise
            # one order of a range the data cannot determine (over-parametrized): say so, go on
            table.append({"structure": m.label, "failed": str(exc)})
            runs.append(None)
            continue
        runs.append((est, sub))
        table.append(_row(m.label, est, data, validation))
    key = {"fit": lambda r: -r["validation_fit_percent"], "aic": lambda r: r["aic"],
           "bic": lambda r: r["bic"]}[criterion]
    ok = [i for i, r in enumerate(runs) if r is not None]
    if not ok:
        raise NumericalError(f"no candidate of {spec!r} could be identified: "
                             + "; ".join(f"{r['structure']}: {r['failed']}" for r in table), field="--model")
    best = min(ok, key=lambda i: key(table[i]))
    est, sub = runs[best]
    check = validation if validation is not None else data
    val = validate_mimo(est, check, horizon=horizon, lags=lags, level=level)
    on_est = val if validation is None else validate_mimo(est, data, horizon=horizon, lags=lags, level=level)
    notes = _notes(est, sub, on_est, level)
    notes += [f"{r['structure']} was not identified: {r['failed']}" for r in table if "failed" in r]
    return MIMOIdentification(data, spec, est, sub, val, on_est, table, best, criterion,
                              None if validation is None else (validation.source or "validation data"),
                              tuple(notes))


def _notes(est, sub, tests: MIMOValidation, level: float) -> list[str]:
    notes = []
    if not getattr(est, "converged", True):
        notes.append(f"the prediction-error optimizer did not converge ({est.status}; {est.iterations} "
                     "Λ updates): the estimate and its covariance may be off")
    if sub is not None and sub.suggested_order != sub.order:
        notes.append(f"the singular values suggest order {sub.suggested_order}, order {sub.order} was used "
                     "(see singular_values.png)")
    for i, name in enumerate(tests.output_names):
        if tests.whiteness_p[i] < 1 - level:
            notes.append(f"the residuals of {name} are not white (p = {tests.whiteness_p[i]:.3g}): the order "
                         "or the noise model is too small; its covariance is then not reliable")
        for j, u in enumerate(tests.input_names):
            if tests.independence_p[i, j] < 1 - level:
                notes.append(f"the residuals of {name} depend on {u} (p = {tests.independence_p[i, j]:.3g}): "
                             f"the dynamics from {u} to {name} are not captured (order, delay)")
    poles = est.model.predictor_poles()
    if np.abs(poles).max() >= 1:
        notes.append(f"the predictor is unstable (|pole| up to {np.abs(poles).max():.3g})")
    return notes
