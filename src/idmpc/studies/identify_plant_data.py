"""A nonlinear plant's physical parameters from measured files, against a linear model of the
same data: ``idmpc identify --data est.csv --validation val.csv --plant tank.py --free …``.

The plant comes from the user's file (:mod:`idmpc.plants.user`); the record starts wherever
the rig was, so its initial state is estimated with θ (several starts). The validation
follows the nonlinear benchmarks' protocol (:func:`~idmpc.identification.plant_fit.
validate_plant`): x̂(0) from a stated initial window, then the RMS error in the outputs'
units and the NRMSE fit over the rest. A linear state-space model (subspace, then
prediction error, order by the validation fit) identified on the same data, with the
operating point removed, is simulated on the same record and scored over the same samples:
the physical model earns its place only if it beats it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idmpc.errors import InputError
from idmpc.identification.data import IOData, load_data
from idmpc.identification.mimo_spec import parse_mimo_spec
from idmpc.identification.miso_fit import LINEAR_FAMILIES, miso_order_selection, miso_structures
from idmpc.identification.plant import PlantModel
from idmpc.identification.plant_delay import DELAY_SEARCHES, estimate_plant_delay
from idmpc.identification.plant_fit import PlantValidation, identify_plant, validate_plant
from idmpc.identification.validate import nrmse_fit, order_selection, predict
from idmpc.io import to_jsonable, write_json
from idmpc.models.spec import parse_structures
from idmpc.plant_plots import plant_validation_figure
from idmpc.plants.plant import Plant
from idmpc.plants.user import load_user_plant
from idmpc.report import write_report
from idmpc.scenario.plant_spec import build_plant
from idmpc.studies.identify_mimo import identify_mimo

__all__ = ["LINEAR_FAMILIES", "PlantIdentification", "identify_from_scenario", "identify_plant_data"]

#: the linear baselines: prediction-error state space (subspace start) and least-squares ARX,
#: which also fits an integrating plant (a motor's angle) that the state-space start refuses


@dataclass(frozen=True, eq=False)
class PlantIdentification:
    """The physical model, its validation, and the linear model's beside it.

    Attributes
    ----------
    estimate : Estimate
        θ̂ with its covariance; ``estimate.model.x0`` is x̂(0) of the estimation record.
    validation : PlantValidation
    linear : dict or None
        The best linear model's family, structure and, on the same samples, its RMS error and
        fit per output (None when it could not be identified, with the reason in ``notes``).
    notes : list of str
    record : IOData
        The validation record (the first experiment of it).
    linear_y_sim : ndarray, shape (N, ny), or None
        The linear model's simulation of the validation record.
    delay_search : DelayEstimate or None
        The input delay's search, when it was estimated.
    """

    estimate: object
    validation: PlantValidation
    linear: dict | None
    notes: list
    record: IOData
    linear_y_sim: np.ndarray | None = None
    delay_search: object = None

    def to_dict(self) -> dict:
        e, v = self.estimate, self.validation
        m = e.model
        return {"plant": m.plant.name, "free": list(m.free), "theta": e.theta,
                "std": np.sqrt(np.diag(e.covariance)), "covariance": e.covariance,
                "lambda_hat": e.lambda_hat, "converged": e.converged, "method": e.method,
                "x0_estimate": list(m.x0),
                "measured": list(m.measured) if m.measured != "output" else "output",
                "outputs": self.output_channels(),
                "starts": _starts_summary(e), "validation": v.summary(), "linear": self.linear,
                "delay": list(m.delay),
                "delay_search": None if self.delay_search is None else self.delay_search.to_dict(),
                "notes": list(self.notes)}

    def output_channels(self) -> list[dict]:
        """Each output's name and unit (the validation's RMS errors are in it): the record's
        own, else what the plant declares (``Plant.outputs``, ``output_units``, state units).

        Returns
        -------
        list of dict
        """
        m, rec = self.estimate.model, self.record
        plant = m.plant
        out = []
        units = rec.output_units if len(rec.output_units) == len(rec.output_names) else ("",) * len(
            rec.output_names)
        for i, (name, unit) in enumerate(zip(rec.output_names, units, strict=True)):
            if not unit and m.measured == "output" and plant.output_units:
                unit = plant.output_units[i]
            elif not unit and m.measured != "output" and plant.state_units:
                unit = plant.state_units[plant.states.index(m.measured[i])]
            sigma = m.output_std
            out.append({"name": name, "unit": unit, "noise_std": None if sigma is None else float(sigma[i])})
        return out

    def write(self, out, extra: dict | None = None, *, figures: bool = True) -> list:
        """result.json, model.json (θ̂ with its covariance, for ``idmpc check`` and ``idmpc mpc
        --model``), validation.png (measured and simulated outputs, each model) and report.html
        in ``out``."""
        out = Path(out)
        data = {**self.to_dict(), **(extra or {})}
        written = [plant_validation_figure(out / "validation.png", self,
                                           title=f"{self.estimate.model.plant.name} on the validation record")
                   ] if figures else []
        written.append(write_json(out / "result.json", data))
        written.append(self.estimate.save(out / "model.json"))
        figures_written = [p for p in written if p.suffix == ".png"]
        written.append(write_report(out / "report.html", to_jsonable(data), figures_written,
                                    title=f"{self.estimate.model.plant.name}: identified from data"))
        return written


def _starts_summary(est) -> dict | None:
    """How many starts reached the best loss (within 1e-6 of it) and where the others ended."""
    if not est.minima:
        return None
    best = est.minima[0][0]
    same = [abs(loss - best) <= 1e-6 * max(best, 1e-300) for loss, _ in est.minima]
    return {"starts_converged": len(est.minima), "reached_best": int(sum(same)),
            "minima": [{"loss": loss, "theta": th} for loss, th in est.minima]}


def identify_plant_data(data: IOData, plant_file: str, free, *, validation: IOData | None = None,
                        measured=None, u_op=None, x_op=None, x0="estimate", window: int = 20,
                        n_starts: int = 8, seed=0, linear=LINEAR_FAMILIES,
                        criterion: str = "multiple-shooting", segment_length: int | None = None,
                        lags: int = 25, level: float = 0.99, delay=None,
                        bounds=None, horizon: int = 5) -> PlantIdentification:
    """Identify a plant of the user's own from measured data and validate it.

    Parameters
    ----------
    data : IOData
        Estimation record in the plant's units: u the plant's inputs (all of them), y the
        measured quantities; several experiments (``IOData.merge``) each get their own
        initial state.
    plant_file : str or Plant
        ``file.py`` or ``file.py:name`` (the Plant or the function returning it; "plant"), or
        the plant itself.
    free : sequence of str
        Parameters to identify.
    validation : IOData, optional
        A record the model is not fitted on (default: the estimation record itself).
    measured : sequence of str, optional
        The states y holds (default: y's channel names when they are states, else the
        plant's output map).
    u_op, x_op : array_like, optional
        The operating input and state (the start of the initial-state fit); default zeros.
    x0 : "estimate", "given" or sequence of str
        The estimation record's initial state (as :func:`identify_plant`).
    window : int
        Samples of each record's initial-state fit; errors exclude them.
    n_starts : int
        Random starts besides the plant's own θ.
    seed : seed
    linear : str, sequence of str, or None
        The linear model families compared (specs of :func:`~idmpc.studies.identify_mimo.
        identify_mimo`), each at its order picked by the validation fit; the best of them is
        reported (default: state-space orders 2–6 and ARX orders 1–4; None: no comparison).
    criterion : "multiple-shooting" or "output-error"
        How each start reaches its minimum (as :func:`identify_plant`).
    segment_length : int, optional
        Samples per shooting segment.
    lags, level : int, float
        The validation's residual tests (:func:`validate_plant`).
    delay : int, sequence of int, "auto", "auto-each" or (search, max), optional
        Input delays in samples (:class:`~idmpc.identification.plant.PlantModel`); "auto":
        one delay for every input estimated among 0 … 10 samples (or 0 … max) by the fit of
        least loss, "auto-each": one per input
        (:func:`~idmpc.identification.plant_delay.estimate_plant_delay`).
    bounds : (array_like, array_like), optional
        Lower and upper bounds of θ (as :func:`identify_plant`).
    horizon : int
        k of the k-step-ahead prediction of every model (0: none): the plant's through an
        EKF (:func:`~idmpc.identification.plant_predict.plant_prediction`), the linear
        models' through their own predictors.

    Returns
    -------
    PlantIdentification
    """
    auto = isinstance(delay, str) or (isinstance(delay, tuple | list) and delay and isinstance(delay[0], str))
    model = _structure(data, plant_file, free, measured, x_op, u_op, None if auto else delay)
    for spec in [] if linear is None else [linear] if isinstance(linear, str) else list(linear):
        _check_linear_spec(spec, data)   # a misspelt baseline is the user's error, before any fitting
    notes = [] if validation is not None else ["validated on the estimation record (no --validation)"]
    us, ys = _records(data, model)
    delay_search = _delay_search(model, us, ys, delay, x0, notes) if auto else None
    if delay_search is not None:
        model = dataclasses.replace(model, delay=delay_search.delay)
    est = identify_plant(model, us, ys, x0=x0, n_starts=n_starts, seed=seed, criterion=criterion,
                         segment_length=segment_length, bounds=bounds)
    val = _validation_record(validation if validation is not None else data, notes)
    # the validation record's initial-state fit starts from the operating point, not x̂(0)
    check = validate_plant(dataclasses.replace(est.model, x0=model.x0), val.U - np.asarray(model.u_op), val.Y,
                           window=window, lags=lags, level=level, horizon=horizon,
                           measurement_std=np.sqrt(est.lambda_hat / est.model.weights))
    if not est.converged:
        notes.append("the optimizer stopped at its evaluation cap: θ̂ may be off")
    lin, lin_sim = (None, None) if linear is None else _linear(data, val, linear, window, model, notes,
                                                                 horizon)
    return PlantIdentification(est, check, lin, notes, val, lin_sim, delay_search)


def _records(data: IOData, model: PlantModel):
    """(u, y) of the estimation record, the operating input removed: arrays, or lists of them
    (each experiment of the record, IOData.merge, with its own initial state)."""
    us = [uk.reshape(uk.shape[0], -1) - np.asarray(model.u_op) for _, uk in data.segments()]
    ys = [yk.reshape(yk.shape[0], -1) for yk, _ in data.segments()]
    return (us, ys) if len(us) > 1 else (us[0], ys[0])


def _validation_record(val: IOData, notes: list) -> IOData:
    """The record a simulation validates on: one experiment (the first, said in a note)."""
    if val.n_experiments > 1:
        notes.append(f"validated on the first of the {val.n_experiments} experiments of the record")
        val = val.experiments()[0]
    return val


def _delay_search(model: PlantModel, us, ys, delay, x0, notes: list):
    """The input delay estimated for ``delay`` = a search's name or (name, max), with its note."""
    word = delay if isinstance(delay, str) else delay[0]
    top = 10 if isinstance(delay, str) else (delay[1] if len(delay) == 2 else None)
    if word not in DELAY_SEARCHES or isinstance(top, bool) or not isinstance(top, int | np.integer):
        raise InputError(f"delay must be numbers, one of {', '.join(map(repr, DELAY_SEARCHES))}, or such a "
                         f"name and a largest delay in samples, e.g. ('auto', 8); got {delay!r}",
                         field="delay")
    top = int(top)
    found = estimate_plant_delay(model, us, ys, max_delay=top, x0=x0, per_input=DELAY_SEARCHES[word])
    what = (f"{found.delay} samples" if isinstance(found.delay, int)
            else f"{', '.join(map(str, found.delay))} samples (one per input)")
    notes.append(f"input delay estimated: {what} (of 0 … {top}; the next best fit's loss is "
                 f"{found.ratio:.3g}× the least)")
    return found


def _measured_by_name(names: tuple, plant: Plant):
    """What the data's output channels measure, by their names: states of the plant, or the
    outputs it declares (``Plant.outputs``, in its order); unnamed channels (y, y0, y1 …) are
    the plant's outputs in order."""
    if all(n in plant.states for n in names):
        return names
    if plant.output is None:
        raise InputError(f"the data's outputs ({', '.join(names)}) are not states of plant {plant.name!r} "
                         f"({', '.join(plant.states)}) and it has no output map", field="--y")
    if plant.outputs is None or all(n == "y" or (n[:1] == "y" and n[1:].isdigit()) for n in names):
        return "output"
    if tuple(names) == plant.outputs:
        return "output"
    if set(names) == set(plant.outputs):
        raise InputError(f"the data's outputs ({', '.join(names)}) are plant {plant.name!r}'s in another "
                         f"order; give them in its order: --y {','.join(plant.outputs)}", field="--y")
    unknown = [n for n in names if n not in plant.outputs]
    raise InputError(f"the data's outputs {unknown} are neither states of plant {plant.name!r} "
                     f"({', '.join(plant.states)}) nor its outputs ({', '.join(plant.outputs)})", field="--y")


def _structure(data: IOData, plant_file, free, measured, x_op, u_op, delay) -> PlantModel:
    """The PlantModel of the plant (or its file) that the data's channels fit."""
    if isinstance(plant_file, Plant):
        plant = plant_file
    else:
        path, _, name = str(plant_file).partition(":")
        plant = load_user_plant(path, name or "plant")
    if data.nu != plant.m:
        raise InputError(f"the data have {data.nu} input channels, plant {plant.name!r} has {plant.m} inputs "
                         f"({', '.join(plant.inputs)})", field="--u")
    if measured is None:
        measured = _measured_by_name(tuple(data.output_names), plant)
    model = PlantModel(plant, tuple(free), Ts=data.Ts, measured=measured,
                       x0=None if x_op is None else tuple(x_op), u_op=None if u_op is None else tuple(u_op),
                       delay=delay)
    if model.n_outputs != data.ny:
        raise InputError(f"the data have {data.ny} output channels, the model measures {model.n_outputs}",
                         field="--y")
    return model


# the polynomial families a record also takes as baselines (OE and BJ on several channels)
POLYNOMIAL_FAMILIES = ("oe", "bj", "armax")


def _check_linear_spec(spec: str, data: IOData) -> None:
    """A baseline spec: a method for several channels, a polynomial family of
    :func:`~idmpc.models.spec.parse_structures` for one input and one output, or OE/BJ (one
    multi-input model per output) for several."""
    name = spec.split("(", 1)[0].strip().lower()
    try:
        if name not in POLYNOMIAL_FAMILIES:
            parse_mimo_spec(spec)
        elif data.nu == 1 and data.ny == 1:
            parse_structures(spec, Ts=data.Ts)
        else:
            miso_structures(spec, data.nu, data.Ts)
    except InputError as exc:     # (the structure grammar names --model: here it is a baseline)
        msg = str(exc).removeprefix("--model: ").replace("--model ", "--linear ", 1)
        raise InputError(msg, field="--linear") from None


def _polynomial(spec: str, est_data: IOData, val: IOData, horizon: int):
    """(structure, order, y_sim, y_pred or None) of the best polynomial model of a family by its
    validation fit (both records with the operating point removed; the simulation from rest);
    for several channels, the best multi-input model of each output."""
    if est_data.nu > 1 or est_data.ny > 1:
        sel = miso_order_selection(spec, est_data, val)
        return (sel.structure, sel.n_poles, sel.predict(val),
                sel.predict(val, horizon) if horizon else None)
    rows, best = order_selection(parse_structures(spec, Ts=est_data.Ts), est_data, val, criterion="fit")
    est = rows[best]["estimate"]
    y_sim = predict(est, val)[:, None]
    y_pred = predict(est, val, horizon)[:, None] if horizon else None
    (_, den), _ = est.model.transfer_functions()
    return rows[best]["structure"], int(np.size(den) - 1), y_sim, y_pred     # order: G's poles


def _linear(data: IOData, val: IOData, specs, window: int, model: PlantModel, notes: list, horizon: int = 5):
    """The best linear model of the same data (operating point removed) among the families
    ``specs``, each scored like the plant's; (its dict with every family's numbers, its
    simulation)."""
    y_op = _operating_outputs(model)
    u_op = np.asarray(model.u_op)
    Y = val.Y

    def shift(d):
        return d.remove_levels(u_op, y_op)

    families, best = [], None
    for spec in [specs] if isinstance(specs, str) else list(specs):
        try:
            if spec.split("(", 1)[0].strip().lower() in POLYNOMIAL_FAMILIES:
                structure, order, y_sim, y_pred = _polynomial(spec, shift(data), shift(val), horizon)
            else:
                res = identify_mimo(shift(data), spec, shift(val), horizon=max(horizon, 1))
                structure, order = res.table[res.best]["structure"], int(res.model.order)
                y_sim, y_pred = res.validation.y_sim, res.validation.y_pred
        except (ValueError, ArithmeticError) as exc:
            notes.append(f"linear family {spec} gave no model for the comparison: {exc}")
            continue
        y_sim = y_sim + y_op
        err = Y[window:] - y_sim[window:]
        row = {"family": spec, "structure": structure, "order": order,
               "rms": np.sqrt(np.mean(err**2, axis=0)),
               "fit_percent": np.array([nrmse_fit(Y[window:, i], y_sim[window:, i])
                                        for i in range(Y.shape[1])])}
        if horizon:       # the linear model's own k-step predictor, scored like the plant's
            y_pred = y_pred + y_op
            start = max(window, horizon)
            perr = Y[start:] - y_pred[start:]
            row["prediction"] = {"horizon": horizon, "rms": np.sqrt(np.mean(perr**2, axis=0)),
                                 "fit_percent": np.array([nrmse_fit(Y[start:, i], y_pred[start:, i])
                                                          for i in range(Y.shape[1])])}
        families.append(row)
        if best is None or np.mean(row["fit_percent"]) > np.mean(best[0]["fit_percent"]):
            best = (row, y_sim)
    if best is None:
        return None, None
    return {**best[0], "families": families}, best[1]


def _operating_outputs(model: PlantModel) -> np.ndarray:
    """The measured quantities at the operating point x_op."""
    return model.simulate(np.zeros((1, model.plant.m)))[0]


def identify_from_scenario(sc) -> PlantIdentification:
    """A ``plant-identification`` scenario run: its files read, its plant identified and
    validated (:func:`identify_plant_data` with the scenario's settings and bounds).

    Parameters
    ----------
    sc : PlantIdentificationScenario

    Returns
    -------
    PlantIdentification
    """
    d, mo, ex, ide, va = sc.data, sc.model, sc.experiment, sc.identification, sc.validation

    def read(path, where):
        try:
            return load_data(path, u=list(d.u) or None, y=list(d.y) or None, Ts=d.Ts or None)
        except InputError as exc:    # the file's own error, under the scenario's field
            raise InputError(f"{where}: {exc}", field=where) from None

    records = [read(f, "data.files") for f in d.files]
    data = records[0].merge(*records[1:]) if len(records) > 1 else records[0]
    return identify_plant_data(
        data, build_plant(sc.plant), list(mo.free),
        validation=read(d.validation, "data.validation") if d.validation else None,
        measured=("output" if tuple(mo.measured) == ("output",) else mo.measured) if mo.measured else None,
        u_op=ex.u_op or None, x_op=ex.x_op or None, x0=ex.x0, window=va.window, n_starts=ide.starts,
        seed=sc.seed, linear=list(va.linear) or None, criterion=ide.criterion,
        segment_length=ide.segment_length or None, lags=va.lags, level=va.level,
        delay=(mo.delay_search, mo.max_delay) if mo.max_delay >= 0 else (list(mo.delay) or None),
        bounds=(mo.lower, mo.upper) if mo.lower else None,
        horizon=va.horizon)
