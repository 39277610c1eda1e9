"""Monte Carlo proof of a design (theory §7).

M experiments with the realized input (and, side by side, white noise of the
same power): y = G₀u + H₀e_m, identify θ̂_m, and record whether θ̂_m lies in
E_app = {½ΔᵀV''Δ ≤ 1/γ}, in E_SI = {(N/λ₀)ΔᵀIΔ ≤ χ²_α(k)} (I the designed
information), and whether the true V_app(θ̂_m) ≤ 1/γ. Each fraction is reported
with its Monte Carlo standard error √(p(1−p)/M).

Runs are grouped in chunks whose seeds are children of one SeedSequence, so
the numbers are identical whatever ``jobs`` is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.identification.data import IOData
from idmpc.identification.fit import identify
from idmpc.identification.pem_ss import pem_ss
from idmpc.identification.plant import PlantModel
from idmpc.identification.plant_fit import identify_plant
from idmpc.io import append_record, read_records
from idmpc.models.canonical import CanonicalStateSpace
from idmpc.models.mimo_greybox import MIMOGreyBox
from idmpc.parallel import parallel_map

__all__ = ["DesignValidation", "validate_design"]

_CHUNK = 25


def is_plant_model(model) -> bool:
    """A nonlinear plant's parameters (:class:`~idmpc.identification.plant.PlantModel`)."""
    return isinstance(model, PlantModel)


def is_multivariable(model) -> bool:
    """A linear structure with several inputs and outputs (canonical state space or grey box)."""
    return isinstance(model, CanonicalStateSpace | MIMOGreyBox)


def channels(model) -> int:
    """Input channels of an experiment on ``model`` (1 for a SISO model)."""
    if is_plant_model(model):
        return model.plant.m
    return model.matrices().nu if is_multivariable(model) else 1


def draw_noise(model, lambda0: float, N: int, rng) -> np.ndarray:
    """The measurement noise of one experiment: (N,) of variance λ₀ for a linear model; (N, ny)
    of variances λ₀ · noise_std² for a plant's measured quantities; (N, ny) of covariance λ₀ Λ
    for a multivariable structure (its innovations)."""
    if is_multivariable(model):
        Lam = model.matrices().noise_covariance
        if Lam is None:
            raise InputError("a multivariable structure's validation needs its noise covariance Λ "
                             "(InnovationsModel.noise_covariance)", field="noise_covariance")
        L = np.linalg.cholesky(lambda0 * Lam + 1e-300 * np.eye(Lam.shape[0]))
        return rng.standard_normal((N, Lam.shape[0])) @ L.T
    if is_plant_model(model):
        std = np.sqrt(lambda0 / model.weights)
        return rng.standard_normal((N, std.size)) * std
    return np.sqrt(lambda0) * rng.standard_normal(N)


def run_experiment(model, controller, excitation, e):
    """(y, u) of one experiment: open loop, or the closed loop u = r − C(q) y driven by r; for a
    plant its simulation from the operating point (under its own feedback) plus the noise."""
    if is_plant_model(model):
        return model.simulate(excitation) + e, excitation
    if is_multivariable(model):
        if controller is not None:
            raise InputError("closed-loop experiments on a multivariable structure are not offered: "
                             "give an open-loop excitation", field="controller")
        return model.matrices().simulate(excitation, e), excitation
    if controller is None:
        return model.simulate(excitation, e), excitation
    return closed_loop_experiment(model, controller, excitation, e)


def regression_skip(model) -> int:
    """Leading samples a FIR/ARX least-squares fit leaves out (complete regressors only)."""
    if getattr(model, "is_linear_regression", False):
        return max(model.na, model.nb + model.nk - 1)
    return 0


def identify_run(model, y, u, skip: int):
    """θ̂ of one Monte Carlo experiment as every validation identifies it (least squares from
    complete regressors with the minimum-norm deviation from θ₀ where singular, PEM from θ₀
    otherwise; for a plant output-error least squares from θ₀), or None when the
    identification fails."""
    try:
        if is_plant_model(model):
            return identify_plant(model, u, y, n_starts=0, criterion="output-error")
        if is_multivariable(model):   # PEM from θ₀, the predictor started at rest (as the data)
            est = pem_ss(model, IOData(u, y, Ts=model.Ts), x0="zero")
            return _Fit(est.theta, model.n_params) if est.converged else None
        if getattr(model, "is_linear_regression", False):
            return identify(model, y, u, skip=skip, allow_singular=True,
                            theta_ref=np.asarray(model.theta, dtype=float))
        return identify(model, y, u, allow_singular=True)
    except (ValueError, RuntimeError):
        return None


@dataclass(frozen=True)
class _Fit:
    """θ̂ of a multivariable run with the rank the validation records (full: PEM's
    information is checked nonsingular by pem_ss itself)."""

    theta: np.ndarray
    rank: int


def application_value(cost, theta) -> float:
    """V_app(θ̂); inf where no controller can even be designed from θ̂ (an ill-posed MPC for a
    wildly wrong model): such a model is unusable for the application."""
    try:
        with np.errstate(all="ignore"):
            return float(cost(theta))
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return float("inf")


@dataclass(frozen=True, eq=False)
class _Chunk:
    model: object
    inputs: tuple           # (u_design, u_white or None)
    lambda0: float
    cost: object | None     # ApplicationCost or None
    hessian: np.ndarray
    information: np.ndarray
    gamma: float
    r2: float               # χ²_α(k)
    skip: int
    controller: object | None = None  # closed-loop experiment u = r − C(q) y

    def _experiment(self, excitation, e):
        return run_experiment(self.model, self.controller, excitation, e)

    def __call__(self, seeds):
        th0 = np.asarray(self.model.theta, dtype=float)
        N = self.inputs[0].shape[0]
        out = []
        for seed in seeds:
            e = draw_noise(self.model, self.lambda0, N, np.random.default_rng(seed))
            row = []
            for u in self.inputs:
                if u is None:
                    row.append(None)
                    continue
                # common random numbers: the same e for the designed and the white excitation
                y, u = self._experiment(u, e)
                fit = identify_run(self.model, y, u, self.skip)
                if fit is None:
                    row.append((np.full(th0.size, np.nan), False, False, False, np.nan, 0))
                    continue
                theta, rank = fit.theta, fit.rank
                delta = theta - th0
                in_app = 0.5 * delta @ self.hessian @ delta <= 1.0 / self.gamma
                in_si = (N / self.lambda0) * delta @ self.information @ delta <= self.r2
                v = np.nan if self.cost is None else application_value(self.cost, theta)
                row.append((theta, bool(in_app), bool(in_si), bool(v <= 1.0 / self.gamma), v, rank))
            out.append(row)
        return out


@dataclass(frozen=True, eq=False)
class DesignValidation:
    """Monte Carlo results (designed input; white input of the same power alongside).

    Attributes
    ----------
    runs : int
    estimates, white_estimates : ndarray, shape (M, d)
    fraction_in_app_ellipsoid, fraction_in_si_ellipsoid, fraction_app_ok : float
    white_fraction_in_app_ellipsoid, white_fraction_app_ok : float
    stderr : dict
        Monte Carlo standard errors √(p(1−p)/M) of each fraction.
    v_app, white_v_app : ndarray, shape (M,)
        True V_app(θ̂) (NaN when V''_app was given as a matrix).
    min_rank : int
        Smallest identification rank seen (< d: singular design, minimum-norm estimates).
    failures : int
        Runs whose identification failed (left out of the fractions).
    """

    runs: int
    estimates: np.ndarray
    white_estimates: np.ndarray | None
    fraction_in_app_ellipsoid: float
    fraction_in_si_ellipsoid: float
    fraction_app_ok: float | None
    white_fraction_in_app_ellipsoid: float | None
    white_fraction_app_ok: float | None
    stderr: dict
    v_app: np.ndarray
    white_v_app: np.ndarray | None
    min_rank: int
    failures: int

    def summary(self) -> dict:
        """The Monte Carlo proof as JSON-ready data.

        Returns
        -------
        dict
            The runs, the fractions in the application and identification ellipsoids and with
            V_app ≤ 1/γ (design and white input), with their standard errors.
        """
        return {
            "runs": self.runs,
            "fraction_in_app_ellipsoid": self.fraction_in_app_ellipsoid,
            "fraction_in_si_ellipsoid": self.fraction_in_si_ellipsoid,
            "fraction_app_ok": self.fraction_app_ok,
            "white_fraction_in_app_ellipsoid": self.white_fraction_in_app_ellipsoid,
            "white_fraction_app_ok": self.white_fraction_app_ok,
            "stderr": self.stderr,
            "min_identification_rank": self.min_rank,
            "failures": self.failures,
            "median_v_app": float(np.nanmedian(self.v_app)) if np.any(np.isfinite(self.v_app)) else None,
        }


def closed_loop_experiment(model, controller, r, e):
    """y, u of the loop u = r − C(q) y, y = G₀u + H₀e, exactly (rational filtering).

    With G₀ = B_g/A_g, H₀ = B_h/A_h and C = N/D: y = G₀S₀ r + H₀S₀ e and u = r − C y,
    S₀ = A_g D / (A_g D + B_g N).
    """
    from numpy.polynomial import polynomial as P
    from scipy.signal import lfilter

    tf = model.discretize().transfer_functions() if hasattr(model, "discretize") else \
        model.transfer_functions()
    (bg, ag), (bh, ah) = tf
    num, den = np.asarray(controller.num, float), np.asarray(controller.den, float)
    char = P.polyadd(P.polymul(ag, den), P.polymul(bg, num))  # A_g D + B_g N
    y = lfilter(P.polymul(bg, den), char, r) + lfilter(P.polymul(bh, P.polymul(ag, den)),
                                                       P.polymul(ah, char), e)
    u = r - lfilter(num, den, y)
    return y, u


def _encode(chunk):
    return [[None if r is None else [list(map(float, r[0])), r[1], r[2], r[3], float(r[4]), int(r[5])]
             for r in row] for row in chunk]


def _decode(chunk):
    return [[None if r is None else (np.array(r[0]), r[1], r[2], r[3], r[4], r[5]) for r in row]
            for row in chunk]


def _read_chunks(path) -> dict:
    return {int(r["chunk"]): _decode(r["rows"]) for r in read_records(path)[1:] if "chunk" in r}


def _se(p: float, m: int) -> float:
    return float(np.sqrt(max(p * (1 - p), 0.0) / max(m, 1)))


def _run_chunks(task, children, checkpoint, jobs, progress) -> list:
    """Every run's row, chunk by chunk: the chunks logged in ``checkpoint`` read back, the
    others run (in parallel) and appended to it as each finishes."""
    chunks = [children[i : i + _CHUNK] for i in range(0, len(children), _CHUNK)]
    stored = _read_chunks(checkpoint) if checkpoint is not None else {}
    todo = [i for i in range(len(chunks)) if i not in stored]
    if progress is not None and stored:
        progress(len(chunks) - len(todo))

    def save(j, res):
        if checkpoint is not None:
            append_record(checkpoint, {"chunk": todo[j], "rows": _encode(res)})

    fresh = parallel_map(task, [chunks[i] for i in todo], jobs=jobs, progress=progress, on_result=save)
    by_index = {**stored, **dict(zip(todo, fresh, strict=True))}
    return [row for i in range(len(chunks)) for row in by_index[i]]


def _collect(results, k: int):
    """The rows of signal k (0 the design, 1 white) as arrays: (θ̂, in E_app, in E_SI,
    V_app ok, V_app, least rank, non-finite estimates), or None."""
    rows = [r[k] for r in results if r[k] is not None]
    if not rows:
        return None
    th = np.array([r[0] for r in rows])
    ok = np.all(np.isfinite(th), axis=1)
    return th, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]), \
        np.array([r[3] for r in rows]), np.array([r[4] for r in rows]), \
        min(r[5] for r in rows), int((~ok).sum())


def _summarize(design, white, M: int, has_cost: bool) -> DesignValidation:
    """The DesignValidation of the collected rows (:func:`_collect`) of M runs."""
    th, app, si, ok, v, rank, fail = design
    white_res = white
    stderr = {"fraction_in_app_ellipsoid": _se(app.mean(), M),
              "fraction_in_si_ellipsoid": _se(si.mean(), M)}
    if has_cost:
        stderr["fraction_app_ok"] = _se(ok.mean(), M)
    w_app = w_ok = None
    if white_res is not None:
        w_app = float(white_res[1].mean())
        stderr["white_fraction_in_app_ellipsoid"] = _se(w_app, M)
        if has_cost:
            w_ok = float(white_res[3].mean())
            stderr["white_fraction_app_ok"] = _se(w_ok, M)
    return DesignValidation(
        runs=M, estimates=th, white_estimates=None if white_res is None else white_res[0],
        fraction_in_app_ellipsoid=float(app.mean()), fraction_in_si_ellipsoid=float(si.mean()),
        fraction_app_ok=float(ok.mean()) if has_cost else None,
        white_fraction_in_app_ellipsoid=w_app, white_fraction_app_ok=w_ok, stderr=stderr,
        v_app=v, white_v_app=None if white_res is None else white_res[4], min_rank=int(rank),
        failures=fail + (white_res[6] if white_res is not None else 0),
    )


def validate_design(model, lambda0: float, u, *, hessian, information, gamma: float, r2: float,
                    runs: int, cost=None, white: bool = True, seed=None, jobs: int = 1,
                    progress=None, controller=None, checkpoint=None,
                    white_power: float | None = None) -> DesignValidation:
    """Run the Monte Carlo validation of a design (see the module docstring).

    ``u`` is the designed input, or with a ``controller`` (closed-loop experiment
    u = r − C(q) y) the designed reference r; identification then uses the loop's
    (y, u), as a direct prediction-error method does.

    ``checkpoint``: a JSONL file (its first line a header written by the caller); each
    finished chunk of runs is appended as it completes, and chunks found there are not
    run again — an interrupted validation resumes where it stopped, with the same numbers.

    Parameters
    ----------
    model : idmpc model
        The true system θ₀ (also the identified structure).
    lambda0 : float
        Noise variance.
    u : array_like, shape (N,)
        The designed input (the reference with a ``controller``).
    hessian : array_like, shape (d, d)
        V''_app (for θ̂ ∈ E_app).
    information : array_like, shape (d, d)
        The designed per-sample information (for θ̂ ∈ E_SI).
    gamma, r2 : float
        Accuracy γ and the χ² quantile of the ellipsoids.
    runs : int
        Monte Carlo experiments M.
    cost : ApplicationCost, optional
        The true V_app (for V_app(θ̂) ≤ 1/γ).
    white : bool
        Also run white noise of the same power.
    seed : seed
    jobs : int
    progress : callable, optional
        Called with the number of chunks finished.
    controller : LinearFeedback, optional
        Closed-loop experiment.
    checkpoint : path, optional
        JSONL log of finished chunks (resumable).
    white_power : float, optional
        Power of the white excitation per channel (default: the design's, mean u²). A plant
        design whose objective is the applied input's power compares white noise of the same
        applied power (its excitation is then smaller: the feedback amplifies it).

    Returns
    -------
    DesignValidation
    """
    u = np.asarray(u, dtype=float)
    power = float(np.mean(u**2)) if white_power is None else _checks.positive(white_power, "white_power")
    u_white = None
    root = _checks.seed_sequence(seed)
    if white:
        ss_white, ss_runs = root.spawn(2)
        u_white = np.sqrt(power) * np.random.default_rng(ss_white).standard_normal(u.shape)
    else:
        ss_runs = root
    skip = regression_skip(model)
    task = _Chunk(model, (u, u_white), lambda0, cost, np.asarray(hessian, float),
                  np.asarray(information, float), gamma, r2, skip, controller)
    results = _run_chunks(task, ss_runs.spawn(runs), checkpoint, jobs, progress)
    return _summarize(_collect(results, 0), _collect(results, 1), len(results), cost is not None)
