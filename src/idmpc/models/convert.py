"""idmpc models out to scipy.signal and python-control, and the coefficient conventions.

idmpc's polynomials are in powers of q⁻¹ (a[0] first); scipy.signal and python-control
take descending powers of z. :func:`q_to_z` and :func:`z_to_q` convert between the two;
:func:`to_scipy` and :func:`to_control` hand a model's G or H over. Reading systems in is
:mod:`idmpc.models.interop`.
"""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError, UnsupportedError

__all__ = ["TINY", "is_control", "is_scipy", "q_to_z", "to_control", "to_scipy", "z_to_q"]

#: Coefficients below this fraction of the largest are rounding, not structure.
TINY = 1e-14


def q_to_z(num, den) -> tuple[np.ndarray, np.ndarray]:
    """q⁻¹ coefficient arrays → descending powers of z, of equal length."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    n = max(num.size, den.size)
    return np.pad(num, (0, n - num.size)), np.pad(den, (0, n - den.size))


def _lead_trim(c) -> np.ndarray:
    """Drop leading z-coefficients that are zero to rounding (a sampled system's delay comes
    out as 1e-17, not 0; kept, it would read as a direct feedthrough)."""
    c = np.atleast_1d(np.asarray(c, dtype=float))
    big = np.max(np.abs(c)) if c.size else 0.0
    nz = np.flatnonzero(np.abs(c) > TINY * big) if big > 0 else np.zeros(0, int)
    return c[nz[0]:] if nz.size else c[:0]


def z_to_q(num, den, *, what: str = "the system") -> tuple[np.ndarray, np.ndarray]:
    """Descending powers of z → q⁻¹ coefficient arrays with den[0] = 1 (proper systems only)."""
    num, den = _lead_trim(num), _lead_trim(den)
    if den.size == 0:
        raise InputError(f"{what} has a zero denominator")
    if num.size > den.size:
        raise InputError(f"{what} is improper (numerator degree {num.size - 1} > denominator degree "
                         f"{den.size - 1}): not causal in discrete time")
    num = np.pad(num, (den.size - num.size, 0))
    scale = den[0]
    return num / scale, den / scale


def is_control(obj) -> bool:
    """Whether ``obj`` is a python-control object (by its module, without importing control)."""
    return type(obj).__module__.split(".")[0] == "control"


def is_scipy(obj) -> bool:
    """Whether ``obj`` is a ``scipy.signal`` LTI system."""
    import scipy.signal as ss

    return isinstance(obj, ss.lti | ss.dlti)


def _transfer(model, which: str):
    if which not in ("G", "H"):
        raise InputError(f"which must be 'G' (input to output) or 'H' (noise), got {which!r}",
                         field="which")
    (ng, dg), (nh, dh) = model.transfer_functions()
    return q_to_z(*((ng, dg) if which == "G" else (nh, dh)))


def to_scipy(model, which: str = "G"):
    """G (or H) of an idmpc model as a ``scipy.signal.dlti`` transfer function.

    ``dt`` is the model's Ts when it has one, else True (unspecified, ω in rad/sample).
    """
    import scipy.signal as ss

    num, den = _transfer(model, which)
    Ts = getattr(model, "Ts", None)
    # leading zeros of the numerator are the delay; scipy would warn about them
    return ss.dlti(np.trim_zeros(num, "f") if np.any(num) else num, den, dt=Ts if Ts else True)


def to_control(model, which: str = "G", *, form: str = "tf"):
    """G (or H) of an idmpc model as a python-control system with its dt.

    ``form`` "tf" gives a TransferFunction, "ss" a StateSpace (the model's own
    matrices for a state-space or grey-box model, a realization of the transfer
    function otherwise).
    """
    try:
        import control
    except ImportError:  # pragma: no cover
        raise UnsupportedError("python-control is not installed: pip install 'idmpc[control]'") from None
    if form not in ("tf", "ss"):
        raise InputError(f"form must be 'tf' or 'ss', got {form!r}", field="form")
    Ts = getattr(model, "Ts", None)
    dt = Ts if Ts else True
    if form == "ss" and which == "G":
        ss_model = model.discretize() if hasattr(model, "discretize") else model
        if hasattr(ss_model, "A") and hasattr(ss_model, "B") and np.ndim(ss_model.A) == 2:
            return control.ss(ss_model.A, ss_model.B, ss_model.C, ss_model.D, dt)
    num, den = _transfer(model, which)
    sys = control.tf(num, den, dt)
    return control.ss(sys) if form == "ss" else sys
