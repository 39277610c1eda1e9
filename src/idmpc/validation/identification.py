"""Monte Carlo check of identification uncertainty (theory §2, §7).

Repeat M experiments y = G₀u + H₀e_m with a fixed input, identify each, and
compare what the estimates do with what the theory and the estimates say:
the sample covariance of θ̂ against λ₀ (N I)⁻¹, and the fraction of runs whose
own α-ellipsoid contains θ₀ (coverage) against α, with its Monte Carlo
standard error √(α(1−α)/M).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from idmpc import _checks
from idmpc.identification.fit import identify
from idmpc.parallel import parallel_map

__all__ = ["IdentificationStudy", "identification_study"]


@dataclass(frozen=True, eq=False)
class IdentificationStudy:
    """Results of :func:`identification_study`.

    Attributes
    ----------
    estimates : ndarray, shape (M, d)
        θ̂ of each run.
    theta0 : ndarray, shape (d,)
    sample_covariance : ndarray, shape (d, d)
        Sample covariance of θ̂ over the runs.
    predicted_covariance : ndarray, shape (d, d)
        λ₀ (N I)⁻¹ with the sample information of the noise-free data at θ₀.
    coverage : float
        Fraction of runs with θ₀ inside the run's own α-ellipsoid.
    coverage_true : float
        Fraction of runs with θ̂ inside the ellipsoid around θ₀ with the predicted
        covariance (E_SI of theory §2).
    stderr : float
        √(α(1−α)/M).
    alpha : float
    failures : int
        Runs where identification raised (excluded).
    """

    estimates: np.ndarray
    theta0: np.ndarray
    sample_covariance: np.ndarray
    predicted_covariance: np.ndarray
    coverage: float
    coverage_true: float
    stderr: float
    alpha: float
    failures: int

    def summary(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            The runs, α, the coverage of the estimates' own and of the identification
            ellipsoid with its standard error, and the failed runs.
        """
        return {
            "runs": int(self.estimates.shape[0]),
            "alpha": self.alpha,
            "coverage_own_ellipsoid": self.coverage,
            "coverage_si_ellipsoid": self.coverage_true,
            "stderr": self.stderr,
            "failures": self.failures,
            "theta0": self.theta0,
            "mean_estimate": self.estimates.mean(axis=0),
            "sample_std": np.sqrt(np.diag(self.sample_covariance)),
            "predicted_std": np.sqrt(np.diag(self.predicted_covariance)),
        }


@dataclass(frozen=True, eq=False)
class _Runs:
    """A chunk of identification runs (picklable, for the parallel map)."""

    model: object
    lambda0: float
    u: np.ndarray
    r2: float
    options: dict

    def __call__(self, seeds):
        N = self.u.size
        theta0 = np.asarray(self.model.theta, dtype=float)
        out = []
        for child in seeds:
            e = np.sqrt(self.lambda0) * np.random.default_rng(child).standard_normal(N)
            try:
                fit = identify(self.model, self.model.simulate(self.u, e), self.u, **self.options)
            except (ValueError, RuntimeError):
                out.append(None)
                continue
            delta = fit.theta - theta0
            out.append((fit.theta, bool(delta @ np.linalg.solve(fit.covariance, delta) <= self.r2)))
        return out


def identification_study(model, lambda0: float, u, runs: int, *, alpha: float = 0.95,
                         seed=None, jobs=1, **identify_options) -> IdentificationStudy:
    """M identification experiments with input ``u`` on the true ``model``.

    Parameters
    ----------
    model : idmpc model at θ₀ (also the structure identified and the PEM start).
    lambda0 : float
        Noise variance λ₀.
    u : array_like, shape (N,)
        Input used in every run.
    runs : int
        M.
    alpha : float
        Confidence level of the ellipsoids.
    seed : optional
        Root seed; run m uses the m-th child of ``SeedSequence(seed)``, so results
        do not depend on the order in which runs are done or on ``jobs``.
    jobs : int or Dask client/address
        Backend of :func:`idmpc.parallel_map`.
    identify_options : dict, optional
        Keyword options passed to :func:`idmpc.identify` in every run.

    Returns
    -------
    IdentificationStudy
        The estimates, their coverage of the confidence ellipsoid and their covariance.
    """
    lambda0 = _checks.positive(lambda0, "lambda0")
    u = _checks.vector(u, "u", min_length=1)
    runs = _checks.integer(runs, "runs", minimum=2)
    alpha = _checks.probability(alpha, "alpha")
    d = model.n_params
    children = _checks.seed_sequence(seed).spawn(runs)
    y0 = model.simulate(u)
    _, J0 = model.residual_jacobian(y0, u)
    predicted = lambda0 * np.linalg.inv(J0.T @ J0)
    r2 = chi2.ppf(alpha, d)
    theta0 = np.asarray(model.theta, dtype=float)
    task = _Runs(model, lambda0, u, r2, dict(identify_options))
    chunks = [children[i : i + 25] for i in range(0, runs, 25)]
    rows = [r for chunk in parallel_map(task, chunks, jobs=jobs) for r in chunk]
    failures = sum(r is None for r in rows)
    est = np.array([r[0] for r in rows if r is not None])
    inside_own = [r[1] for r in rows if r is not None]
    delta = est - theta0
    m_true = np.einsum("ni,in->n", delta, np.linalg.solve(predicted, delta.T))
    return IdentificationStudy(
        estimates=est, theta0=theta0, sample_covariance=np.cov(est.T).reshape(d, d),
        predicted_covariance=predicted, coverage=float(np.mean(inside_own)),
        coverage_true=float(np.mean(m_true <= r2)),
        stderr=float(np.sqrt(alpha * (1 - alpha) / len(est))), alpha=alpha, failures=failures,
    )
