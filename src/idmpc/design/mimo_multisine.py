"""The least-power multisine for several inputs: one Hermitian PSD matrix per line.

    minimize  Σ_k tr P_k  (total input power)
    s.t.      N Ī(P) ⪰ R,   P_k ⪰ 0,   Σ_k (P_k)_cc ≤ p_c (optional per-channel powers)

with Ī(P) the per-sample information of :func:`~idmpc.identification.mimo_information.
line_information` (affine in P) and R the requirement — for an application ellipsoid of
level α, R = (γ χ²_α(d) / 2) V''_app, so that the identified model is good enough with
probability α. The off-diagonal entries of P_k are the inputs' cross-spectrum at ω_k: the
SDP chooses how the channels correlate, which is what decides the directions of θ that get
information in a strongly interacting plant. A real line u(t) = Re Σ_k c_k e^{iω_k t} has
P_k = c_k c_kᴴ / 2 and contributes Re P_k to the input covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, SolverError
from idmpc.identification.mimo_information import line_information, mimo_information_basis, whitened
from idmpc.status import Status, from_cvxpy

__all__ = ["MIMOMultisineDesign", "channel_bounds", "check_requirement", "design_mimo_multisine",
           "requirement_margin"]


@dataclass(frozen=True, eq=False)
class MIMOMultisineDesign:
    """A designed multisine for several inputs.

    Attributes
    ----------
    frequencies : ndarray, shape (L,)
        Line frequencies [rad/sample].
    powers : ndarray, shape (L, nu, nu), complex
        The Hermitian PSD line matrices P_k.
    total_power : float
        Σ_k tr P_k.
    channel_powers : ndarray, shape (nu,)
        Each input's power Σ_k (P_k)_cc.
    information : ndarray, shape (d, d)
        N Ī(P) of the design.
    requirement : ndarray, shape (d, d)
    margin : float
        Smallest eigenvalue of R^{-1/2} N Ī R^{-1/2} minus 1 (≥ 0 up to the solver's tolerance).
    status : Status
    """

    frequencies: np.ndarray
    powers: np.ndarray
    total_power: float
    channel_powers: np.ndarray
    information: np.ndarray
    requirement: np.ndarray
    margin: float
    status: Status

    def to_dict(self) -> dict:
        """JSON-ready data (line matrices as real and imaginary parts).

        Returns
        -------
        dict
            The design's fields, JSON-ready.
        """
        return {"frequencies": self.frequencies.tolist(), "powers_real": self.powers.real.tolist(),
                "powers_imag": self.powers.imag.tolist(), "total_power": self.total_power,
                "channel_powers": self.channel_powers.tolist(), "margin": self.margin,
                "status": str(self.status)}


def design_mimo_multisine(structure, N: int, frequencies, requirement, *, channel_power=None,
                          cross_spectrum: bool = True, noise_covariance=None,
                          solver: str = "CLARABEL") -> MIMOMultisineDesign:
    """The least total power multisine whose information meets ``requirement``.

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀, with Λ (or pass ``noise_covariance``).
    N : int
        Experiment length [samples].
    frequencies : array_like, shape (L,)
        Candidate lines in (0, π) [rad/sample] (e.g. a DFT grid 2πk/P).
    requirement : array_like, shape (d, d)
        R, symmetric PSD: the design meets N Ī ⪰ R.
    channel_power : array_like, shape (nu,), optional
        Upper bounds on each input's power.
    cross_spectrum : bool
        Let the inputs correlate (True), or keep them uncorrelated (diagonal line
        matrices: separate experiments run at once) — to see what the correlation saves.
    noise_covariance : array_like, shape (ny, ny), optional
    solver : str
        cvxpy conic solver.

    Returns
    -------
    MIMOMultisineDesign

    Raises
    ------
    SolverError
        Infeasible (the per-channel bounds cannot meet R, or R asks for information along a
        direction no input reaches) or a solver failure, with its status.
    """
    N = _checks.integer(N, "N", minimum=1)
    w = np.asarray(frequencies, dtype=float).reshape(-1)
    if w.size == 0 or np.any((w <= 0) | (w >= np.pi)):
        raise InputError("frequencies must be lines in (0, π) rad/sample", field="frequencies")
    W, _ = whitened(structure, w, noise_covariance)
    _, _, nu, d = W.shape
    R = check_requirement(requirement, d)
    noise = mimo_information_basis(structure, 0, noise_covariance=noise_covariance).noise
    # Ī_ij = noise_ij + Σ_k Σ_ab (P_k)_ab T_k[ab, ij],  T_k[ab, ij] = (W_jᴴ W_i)_ba at ω_k
    P, channels, cons, scale = _problem(W, noise, N, R, cross_spectrum)
    if channel_power is not None:
        cons.append(channels <= channel_bounds(channel_power, nu) / scale)
    prob = cp.Problem(cp.Minimize(cp.sum(channels)), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise SolverError(f"the multisine design failed in {solver}: {exc}", field="solver") from None
    status = from_cvxpy(prob.status)
    if status not in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE) or P[0].value is None:
        raise SolverError(f"the multisine design is {prob.status}: "
                          + ("the per-channel powers cannot give the required information"
                             if prob.status.startswith("infeasible") else "see the solver's status"),
                          field="requirement")
    powers = scale * np.array([0.5 * (Pk.value + Pk.value.conj().T) for Pk in P])
    powers = _psd(powers)
    achieved = N * line_information(structure, w, powers, noise_covariance=noise_covariance)
    return MIMOMultisineDesign(w, powers, float(np.trace(powers.sum(axis=0)).real),
                               powers.sum(axis=0).diagonal().real.copy(), achieved, R,
                               requirement_margin(achieved, R), status)


def _problem(W, noise, N: int, R, cross_spectrum: bool):
    """The scaled SDP's variables P̃_k, channel powers, constraints and the power scale s
    (P_k = s P̃_k).

    Ī_ij = noise_ij + Σ_k Σ_ab (P_k)_ab T_k[ab, ij] with T_k[ab, ij] = (W_jᴴ W_i)_ba at ω_k.
    So that the solver sees numbers near 1, D normalizes θ by the information a flat
    unit-power input gives, and s is the input power that roughly meets R with it.
    """
    L, _, nu, d = W.shape
    T = np.einsum("kyaj,kybi->kbaij", W.conj(), W)            # [k, a, b, i, j]
    flat = N * np.einsum("kaaij->ij", T).real / L
    D = 1.0 / np.sqrt(np.maximum(np.diag(flat + N * noise), 1e-300))
    DD = np.outer(D, D)
    Rs = R * DD
    s = max(np.linalg.eigvalsh(Rs)[-1], 1e-300) / max(np.linalg.eigvalsh(flat * DD)[-1], 1e-300)
    P = [cp.Variable((nu, nu), hermitian=True) for _ in range(L)]
    terms = [cp.real(cp.reshape(P[k], (nu * nu,), order="C") @ (T[k] * DD).reshape(nu * nu, d * d))
             for k in range(L)]                                   # rows a·nu + b
    M = cp.reshape(N * ((noise * DD).reshape(-1) + s * cp.sum(cp.vstack(terms), axis=0)), (d, d),
                   order="C")
    cons = [0.5 * (M + M.T) >> Rs] + [Pk >> 0 for Pk in P]
    if not cross_spectrum and nu > 1:
        off = ~np.eye(nu, dtype=bool)
        cons += [Pk[off] == 0 for Pk in P]
    channels = cp.sum(cp.vstack([cp.real(cp.diag(Pk)) for Pk in P]), axis=0)
    return P, channels, cons, s


def _psd(powers: np.ndarray) -> np.ndarray:
    """Line matrices with the solver's tiny negative eigenvalues set to zero (exactly PSD)."""
    out = np.empty_like(powers)
    for k, Pk in enumerate(powers):
        vals, vecs = np.linalg.eigh(Pk)
        out[k] = (vecs * np.maximum(vals, 0.0)) @ vecs.conj().T
    return out


def channel_bounds(channel_power, nu: int) -> np.ndarray:
    """Per-channel power bounds, checked: nu positive numbers.

    Parameters
    ----------
    channel_power : array_like, shape (nu,)
    nu : int

    Returns
    -------
    ndarray, shape (nu,)
    """
    bound = np.asarray(channel_power, dtype=float).reshape(-1)
    if bound.shape != (nu,) or not np.all(bound > 0):
        raise DimensionError(f"channel_power must be {nu} positive bounds, got {channel_power!r}",
                             field="channel_power")
    return bound


def check_requirement(requirement, d: int) -> np.ndarray:
    """The requirement R as a symmetric PSD d × d matrix, or an error naming it.

    Parameters
    ----------
    requirement : array_like, shape (d, d)
    d : int
        Number of parameters.

    Returns
    -------
    ndarray, shape (d, d)
    """
    R = _checks.matrix(requirement, "requirement", shape=(d, d))
    R = 0.5 * (R + R.T)
    low = np.linalg.eigvalsh(R)[0]
    if low < -1e-12 * max(np.abs(R).max(), 1e-300) or not np.abs(R).max() > 0:
        raise InputError(f"requirement R must be positive semidefinite and not zero (its smallest "
                         f"eigenvalue is {low:.3g}): it is information the experiment must give",
                         field="requirement")
    return R


def requirement_margin(info: np.ndarray, R: np.ndarray) -> float:
    """How far the information exceeds the requirement: λ_min(R^{-1/2} I R^{-1/2}) − 1 on R's
    range (≥ 0 when N Ī ⪰ R).

    Parameters
    ----------
    info, R : ndarray, shape (d, d)

    Returns
    -------
    float
    """
    vals, vecs = np.linalg.eigh(R)
    keep = vals > 1e-12 * max(vals.max(), 1e-300)
    S = vecs[:, keep] / np.sqrt(vals[keep])
    return float(np.linalg.eigvalsh(S.T @ info @ S)[0] - 1.0)
