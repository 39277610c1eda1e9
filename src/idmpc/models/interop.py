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

import numpy as np

from idmpc.errors import InputError, InputTypeError, UnsupportedError

__all__ = ["as_model", "from_control", "from_scipy", "q_to_z", "to_control", "to_scipy", "z_to_q"]

_TINY = 1e-14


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
    nz = np.flatnonzero(np.abs(c) > _TINY * big) if big > 0 else np.zeros(0, int)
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


def _trim(c: np.ndarray) -> np.ndarray:
    """Drop trailing q⁻¹ coefficients that are zero (they are not part of the polynomial)."""
    keep = np.flatnonzero(np.abs(c) > _TINY * max(np.max(np.abs(c)), 1e-300))
    return c[: keep[-1] + 1] if keep.size else c[:1]


def _polynomial_from_q(num_g, den_g, Ts, num_h=None, den_h=None):
    from idmpc.models.polynomial import box_jenkins, fir, output_error

    if not np.any(np.abs(num_g) > 0):
        raise InputError("the system's transfer function is zero: nothing to model")
    nk = int(np.flatnonzero(np.abs(num_g) > 0)[0])
    b = _trim(num_g[nk:])
    f = _trim(den_g)[1:]
    if num_h is None:
        model = output_error(b, f, nk=nk) if f.size else fir(b, nk=nk)
    else:
        if abs(num_h[0]) <= _TINY:
            raise InputError("the noise model H must be monic (H(∞) = 1, the innovations form): its "
                             "leading z-coefficients give h₀ = 0")
        c, d = _trim(num_h / num_h[0])[1:], _trim(den_h)[1:]
        model = box_jenkins(b, c, d, f, nk=nk)
    import dataclasses

    return dataclasses.replace(model, Ts=Ts)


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
    dt = None if dt is True else float(dt)
    if Ts is not None and dt is not None and abs(dt - float(Ts)) > 1e-9 * dt:
        raise InputError(f"{what} is sampled at dt = {dt:g} s, not Ts = {Ts:g} s", field="Ts")
    return num[0], np.asarray(tf.den, dtype=float), dt if dt is not None else (
        None if Ts is None else float(Ts))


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
    dt = sys.dt
    dt = None if dt is True else float(dt)
    if Ts is not None and dt is not None and abs(dt - float(Ts)) > 1e-9 * dt:
        raise InputError(f"{what} is sampled at dt = {dt:g} s, not Ts = {Ts:g} s", field="Ts")
    tf = control.tf(sys)
    return (np.asarray(tf.num[0][0], dtype=float), np.asarray(tf.den[0][0], dtype=float),
            dt if dt is not None else (None if Ts is None else float(Ts)))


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
    read = _control_siso_tf if _is_control(sys) else _scipy_siso_tf
    if _is_control(sys):
        import control

        continuous = control.isctime(sys, strict=True)
    else:
        continuous = getattr(sys, "dt", None) is None
    if continuous:
        raise InputError(f"{what} is continuous-time; sample it first (control.sample_system or "
                         "scipy's to_discrete)", field=what)
    num, den, _ = read(sys, None, what)
    return z_to_q(num, den, what=what)


def _is_control(obj) -> bool:
    return type(obj).__module__.split(".")[0] == "control"


def _is_scipy(obj) -> bool:
    import scipy.signal as ss

    return isinstance(obj, ss.lti | ss.dlti)


def as_model(obj, *, what: str = "model"):
    """``obj`` as an idmpc model: idmpc models unchanged, python-control and scipy.signal
    systems converted (:func:`from_control`, :func:`from_scipy`), anything else refused."""
    if hasattr(obj, "freqresp") and hasattr(obj, "theta") and hasattr(obj, "with_theta"):
        return obj
    if _is_control(obj):
        return from_control(obj)
    if _is_scipy(obj):
        return from_scipy(obj)
    raise InputTypeError(f"{what} must be an idmpc model (fir, arx, output_error, armax, box_jenkins, "
                         "dc_motor, GreyBoxModel, StateSpaceModel) or a python-control / scipy.signal "
                         f"system, got {type(obj).__name__}")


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
