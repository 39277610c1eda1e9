"""Models in and out: python-control and scipy.signal systems ↔ idmpc models.

idmpc writes transfer functions in powers of q⁻¹ (``B = [0, b₁, b₂]`` is b₁q⁻¹ + b₂q⁻²);
python-control and scipy.signal write them in descending powers of z. The two agree
once numerator and denominator have the same length: multiplying both by zⁿ turns one
into the other. Passing idmpc's q⁻¹ arrays of unequal length straight to
``scipy.signal.dlti`` silently shifts the numerator's powers, so use :func:`to_scipy`.

Going in, a discrete system G(z) becomes an output-error model y = B/F u + e (or FIR
when F = 1, Box–Jenkins when a noise model H is given), whose coefficients are θ: usable
for simulation, information, applications and the linear MPC, and as the starting
structure of an identification. A continuous system needs ``Ts`` for its zero-order-hold
sampling. Systems with more than one input or output are refused (idmpc's models are
SISO).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from idmpc.errors import InputError, InputTypeError, UnsupportedError
from idmpc.models.convert import TINY, is_control, is_scipy, q_to_z, to_control, to_scipy, z_to_q
from idmpc.models.structures import box_jenkins, fir, output_error

__all__ = ["as_model", "from_control", "from_scipy", "q_to_z", "system_tf", "to_control", "to_scipy",
           "z_to_q"]

def _trim(c: np.ndarray) -> np.ndarray:
    """Drop trailing q⁻¹ coefficients that are zero (they are not part of the polynomial)."""
    keep = np.flatnonzero(np.abs(c) > TINY * max(np.max(np.abs(c)), 1e-300))
    return c[: keep[-1] + 1] if keep.size else c[:1]


def _polynomial_from_q(num_g, den_g, Ts, num_h=None, den_h=None):
    if not np.any(np.abs(num_g) > 0):
        raise InputError("the system's transfer function is zero: nothing to model")
    nk = int(np.flatnonzero(np.abs(num_g) > 0)[0])
    b = _trim(num_g[nk:])
    f = _trim(den_g)[1:]
    if num_h is None:
        model = output_error(b, f, nk=nk) if f.size else fir(b, nk=nk)
    else:
        if abs(num_h[0]) <= TINY:
            raise InputError("the noise model H must be monic (H(∞) = 1, the innovations form): its "
                             "leading z-coefficients give h₀ = 0")
        c, d = _trim(num_h / num_h[0])[1:], _trim(den_h)[1:]
        model = box_jenkins(b, c, d, f, nk=nk)
    return dataclasses.replace(model, Ts=Ts)


def _discrete_dt(dt, Ts, what: str):
    """The sampling period [s] of a discrete system's timebase ``dt`` checked against ``Ts``.

    python-control and scipy write a discrete system's timebase as a period (a float), as
    ``True`` (discrete, period unspecified) or, in python-control, as ``None`` (timebase
    unspecified: it combines with any). The last two take ``Ts`` when given, else the model
    counts samples (Ts = None).
    """
    if dt is None or dt is True:
        return None if Ts is None else float(Ts)
    if isinstance(dt, bool) or not isinstance(dt, int | float | np.floating | np.integer) or not dt > 0:
        raise InputError(f"{what} has the timebase dt = {dt!r}; idmpc reads a period > 0 [s], True "
                         "or None (unspecified)", field="Ts")
    dt = float(dt)
    if Ts is not None and abs(dt - float(Ts)) > 1e-9 * dt:
        raise InputError(f"{what} is sampled at dt = {dt:g} s, not Ts = {Ts:g} s", field="Ts")
    return dt


def _scipy_siso_tf(sys, Ts, what: str):
    """(num_z, den_z, dt) of a SISO scipy.signal system; continuous ones sampled by ZOH."""
    import scipy.signal as ss

    if not isinstance(sys, ss.lti | ss.dlti):
        raise InputTypeError(f"{what} must be a scipy.signal lti/dlti system, got {type(sys).__name__}")
    dt = getattr(sys, "dt", None)
    if dt is None:  # continuous
        if Ts is None:
            raise InputError(f"{what} is continuous-time: pass Ts (the sampling period [s]) for its "
                             "zero-order-hold sampling", field="Ts")
        import warnings

        with warnings.catch_warnings():  # the sampled numerator's zero-to-rounding leading term
            warnings.simplefilter("ignore", ss.BadCoefficients)
            sys = sys.to_discrete(float(Ts), method="zoh")
            tf = sys.to_tf() if not isinstance(sys, ss.TransferFunction) else sys
        dt = float(Ts)
    else:
        tf = sys.to_tf() if not isinstance(sys, ss.TransferFunction) else sys
    num = np.atleast_2d(tf.num)
    if num.shape[0] != 1:
        raise UnsupportedError(f"{what} has {num.shape[0]} outputs; idmpc's models are single-input "
                               "single-output: pass one channel")
    if isinstance(sys, ss.StateSpace) and np.shape(sys.B)[1] != 1:
        raise UnsupportedError(f"{what} has {np.shape(sys.B)[1]} inputs; pass one channel")
    return num[0], np.asarray(tf.den, dtype=float), _discrete_dt(dt, Ts, what)


def from_scipy(sys, noise=None, *, Ts: float | None = None):
    """An idmpc model from a scipy.signal system.

    Parameters
    ----------
    sys : scipy.signal.dlti or lti (TransferFunction, ZerosPolesGain, StateSpace)
        G, SISO. A continuous system is sampled by zero-order hold at ``Ts``.
    noise : scipy.signal.dlti, optional
        H, monic (H(∞) = 1); gives a Box–Jenkins model. Default: output error (H = 1).
    Ts : float, optional
        Sampling period [s] (required for continuous systems; checked against dt).

    Returns
    -------
    PolynomialModel
        FIR, OE or BJ with the system's coefficients as θ and its Ts.

    Examples
    --------
    >>> import scipy.signal
    >>> idmpc.from_scipy(scipy.signal.dlti([1.0], [1.0, -0.5], dt=1.0))
    PolynomialModel[oe](b1=1, f1=-0.5, nk=1)
    """
    return _from_system(_scipy_siso_tf, sys, noise, Ts)


def _from_system(read, sys, noise, Ts):
    """The polynomial model of G (and H) read by ``read`` (the scipy or python-control reader)."""
    num, den, dt = read(sys, Ts, "sys")
    ng, dg = z_to_q(num, den, what="sys")
    if noise is None:
        return _polynomial_from_q(ng, dg, dt)
    numh, denh, _ = read(noise, dt, "noise")
    nh, dh = z_to_q(numh, denh, what="noise")
    return _polynomial_from_q(ng, dg, dt, nh, dh)


def _control_siso_tf(sys, Ts, what: str):
    try:
        import control
    except ImportError:  # pragma: no cover - the extra is missing
        raise UnsupportedError("python-control is not installed: pip install 'idmpc[control]'") from None
    if not isinstance(sys, control.LTI):
        raise InputTypeError(f"{what} must be a python-control system, got {type(sys).__name__}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise UnsupportedError(f"{what} has {sys.ninputs} inputs and {sys.noutputs} outputs; idmpc's "
                               "models are single-input single-output: pass one channel")
    if control.isctime(sys, strict=True):
        if Ts is None:
            raise InputError(f"{what} is continuous-time: pass Ts (the sampling period [s]) for its "
                             "zero-order-hold sampling", field="Ts")
        sys = control.sample_system(sys, float(Ts), method="zoh")
    dt = _discrete_dt(sys.dt, Ts, what)
    tf = control.tf(sys)
    return np.asarray(tf.num[0][0], dtype=float), np.asarray(tf.den[0][0], dtype=float), dt


def from_control(sys, noise=None, *, Ts: float | None = None):
    """An idmpc model from a python-control system (TransferFunction or StateSpace).

    Same rules as :func:`from_scipy`: G SISO, continuous systems sampled by ZOH at ``Ts``,
    an optional monic noise model H gives Box–Jenkins, else output error.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        G, SISO.
    noise : control system, optional
        H, monic; gives a Box–Jenkins model.
    Ts : float, optional
        Sampling period [s] (required for continuous systems).

    Returns
    -------
    PolynomialModel
        An OE (or BJ, with a noise model) model with the system's sampling period.
    """
    return _from_system(_control_siso_tf, sys, noise, Ts)


def system_tf(sys, what: str = "system"):
    """(num, den) in q⁻¹, den[0] = 1, of a discrete SISO python-control or scipy.signal system
    (the readers' checks: SISO, proper; a continuous one is refused, naming how to sample it)."""
    read = _control_siso_tf if is_control(sys) else _scipy_siso_tf
    if is_control(sys):
        import control

        continuous = control.isctime(sys, strict=True)
    else:
        continuous = getattr(sys, "dt", None) is None
    if continuous:
        raise InputError(f"{what} is continuous-time; sample it first (control.sample_system or "
                         "scipy's to_discrete)", field=what)
    num, den, _ = read(sys, None, what)
    return z_to_q(num, den, what=what)


def as_model(obj, *, what: str = "model"):
    """``obj`` as an idmpc model: idmpc models unchanged, python-control and scipy.signal
    systems converted (:func:`from_control`, :func:`from_scipy`), anything else refused."""
    if hasattr(obj, "freqresp") and hasattr(obj, "theta") and hasattr(obj, "with_theta"):
        return obj
    if is_control(obj):
        return from_control(obj)
    if is_scipy(obj):
        return from_scipy(obj)
    raise InputTypeError(f"{what} must be an idmpc model (fir, arx, output_error, armax, box_jenkins, "
                         "dc_motor, GreyBoxModel, StateSpaceModel) or a python-control / scipy.signal "
                         f"system, got {type(obj).__name__}")


