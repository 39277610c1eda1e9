"""The P controller u = −K (y − r) (thesis §4.2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.models.feedback import LinearFeedback

__all__ = ["PController"]


@dataclass(frozen=True)
class PController:
    """Proportional feedback u_k = −K (y_k − r_k); a fixed gain, so ``design`` ignores the model.

    Parameters
    ----------
    gain : float
        K.

    Attributes
    ----------
    path : str
        Always "feedback" (a fixed linear law: no QP).
    """

    gain: float = 1.0
    path: ClassVar[str] = "feedback"

    def __post_init__(self):
        val = float(self.gain)
        if not np.isfinite(val):
            raise InputError(f"gain must be finite, got {self.gain}", field="gain")
        object.__setattr__(self, "gain", val)

    def design(self, model) -> PController:
        """A P controller does not depend on the model.

        Parameters
        ----------
        model : object
            Ignored.

        Returns
        -------
        PController
            This controller.
        """
        return self

    def initial_state(self, u_prev: float = 0.0) -> np.ndarray:
        """A fresh state: a P controller has none.

        Parameters
        ----------
        u_prev : float
            Ignored (no memory).

        Returns
        -------
        ndarray, shape (0,)
        """
        return np.zeros(0)

    def preview(self, r, k: int) -> float:
        """The reference the controller reads at sample ``k``: r_k alone (no preview).

        Parameters
        ----------
        r : array_like, shape (N,)
            The reference signal.
        k : int
            The sample.

        Returns
        -------
        float
            r_k.
        """
        return float(r[k])

    def reference_signal(self, r) -> np.ndarray:
        """ρ_k = K r_k.

        Parameters
        ----------
        r : array_like, shape (N,)
            The reference signal.

        Returns
        -------
        ndarray, shape (N,)
            ρ_k = K r_k.
        """
        return self.gain * _checks.vector(r, "reference")

    def step(self, state, y: float, reference: float) -> tuple[float, np.ndarray, None]:
        """u_k = −K (y_k − r_k).

        Parameters
        ----------
        state : ndarray, shape (0,)
            The controller's state (:meth:`initial_state`; a P controller has none).
        y : float
            The measured output y_k.
        reference : float
            The reference r_k (:meth:`preview`).

        Returns
        -------
        u : float
            The input u_k.
        state : ndarray, shape (0,)
            ``state``, unchanged.
        record : None
        """
        return -self.gain * (y - reference), state, None

    def linear_feedback(self, *, what: str = "controller") -> LinearFeedback:
        """C(q) = K of this controller in the loop u = r − C(q) y of a closed-loop experiment.

        Parameters
        ----------
        what : str
            The argument's name in error messages.

        Returns
        -------
        LinearFeedback
        """
        return LinearFeedback([self.gain], [1.0])

    def linear_form(self):
        """(Ac, Bc, Cc, Dc) with no state: u = −K y + ρ.

        Returns
        -------
        tuple of ndarray
            (Ac (0, 0), Bc (0, 2), Cc (1, 0), Dc (1, 2)).
        """
        return np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[-self.gain, 1.0]])
