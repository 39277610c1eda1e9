"""A fixed, known LTI feedback for closed-loop experiments: u = r − C(q) y."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P
from scipy.signal import ss2tf

from idmpc import _checks
from idmpc.errors import InputError, InputTypeError
from idmpc.models.interop import is_control, is_scipy, system_tf

__all__ = ["LinearFeedback", "as_feedback", "feedback_from_linear_form"]


@dataclass(frozen=True, eq=False)
class LinearFeedback:
    """C(q) = num(q⁻¹) / den(q⁻¹) in the loop u = r − C(q) y.

    Parameters
    ----------
    num, den : array_like
        Coefficients in powers of q⁻¹ (den[0] ≠ 0). A P controller is
        ``LinearFeedback([K], [1])``.
    """

    num: np.ndarray
    den: np.ndarray = (1.0,)

    def __post_init__(self):
        num = _checks.vector(np.atleast_1d(self.num), "num", min_length=1)
        den = _checks.vector(np.atleast_1d(self.den), "den", min_length=1)
        if den[0] == 0:
            raise InputError("den[0] must be nonzero (a causal controller)")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    def freqresp(self, omega) -> np.ndarray:
        """C(e^{iω}), shape (n_omega,).

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        ndarray, shape (n_omega,), complex
            C(e^{iω}).
        """
        z1 = np.exp(-1j * np.asarray(omega, dtype=float))
        return P.polyval(z1, self.num) / P.polyval(z1, self.den)


def feedback_from_linear_form(Ac, Bc, Cc, Dc) -> LinearFeedback:
    """C(q) of u = −C(q) y + (reference terms) from a controller's state-space form.

    Parameters
    ----------
    Ac, Bc, Cc, Dc : array_like
        The controller's state-space matrices; its inputs are (y, ρ).

    Returns
    -------
    LinearFeedback

    (Ac, Bc, Cc, Dc) has inputs (y, ρ); only the y → u channel is the feedback of the
    experiment u = r − C(q) y (its excitation r enters at the plant input).
    """
    Ac = np.atleast_2d(np.asarray(Ac, dtype=float))
    n = Ac.shape[0] if Ac.size else 0
    if n == 0:
        return LinearFeedback([-float(np.asarray(Dc)[0, 0])], [1.0])
    num, den = ss2tf(Ac, np.asarray(Bc, float)[:, :1], np.asarray(Cc, float), np.asarray(Dc, float)[:, :1])
    # ss2tf's z-coefficients have equal lengths: the same arrays are coefficients of q⁻¹
    return LinearFeedback(-num[0], den)


def as_feedback(controller, *, what: str = "controller"):
    """``controller`` as the fixed LTI feedback C(q) of a closed-loop experiment u = r − C(q) y.

    Accepts a :class:`LinearFeedback` (unchanged), any controller with a
    ``linear_feedback(what=...)`` method (:class:`~idmpc.control.PController`: C = K; an
    unconstrained :class:`~idmpc.control.LinearMPC`: its exact LTI form; an MPC with active
    bounds is not linear and refuses), and python-control or
    scipy.signal discrete systems K(z) of the loop u = −K y + r (C = K). None stays None
    (open loop).

    Parameters
    ----------
    controller : LinearFeedback, PController, LinearMPC, python-control or scipy system, or None
        The controller of the loop.
    what : str
        The argument's name in error messages.

    Returns
    -------
    LinearFeedback or None
        The controller as C(q) = N(q)/D(q) (None passes through: an open-loop experiment).
    """
    if controller is None or isinstance(controller, LinearFeedback):
        return controller
    if hasattr(controller, "linear_feedback"):   # idmpc's controllers (and their settings) say it
        return controller.linear_feedback(what=what)
    if is_control(controller) or is_scipy(controller):   # K(z) of u = −K y + r: C = K
        return LinearFeedback(*system_tf(controller, what=what))
    if hasattr(controller, "freqresp") and not hasattr(controller, "theta"):
        return controller   # a user's own LTI feedback with C(e^{iω}) (a model is not a controller)
    raise InputTypeError(f"{what} must be a LinearFeedback, PController, unconstrained LinearMPC or a "
                         f"python-control / scipy.signal discrete system, got {type(controller).__name__}",
                         field=what)
