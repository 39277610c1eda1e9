"""What a design constraint reads to add itself to the SDP: :class:`DesignContext`, made by
:func:`idmpc.design.problem.build` and handed to each constraint's ``sdp_constraints``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DesignContext"]


@dataclass(frozen=True, eq=False)
class DesignContext:
    """What a constraint reads to add itself to the design SDP (made by
    :func:`idmpc.design.problem.build`; the units are the SDP's scaled ones).

    Attributes
    ----------
    model : model
        The model structure (its sensitivities, for frequency-wise bounds).
    family : object
        The spectrum family (which bounds apply to it).
    N : int
        Samples of the experiment.
    lambda0 : float
        Noise variance λ₀.
    closed_loop : bool
        Whether the design is a reference spectrum (a closed-loop experiment).
    T : ndarray, shape (d, d)
        The congruence of every information LMI (T I T ⪰ T R T).
    scaled_information : cvxpy expression, shape (d, d)
        T I(c) T.
    information : cvxpy expression, shape (d, d)
        I(c), unscaled.
    sigma : float
        The scale of the spectrum parameters (c = σ c̃).
    scaled_parameters : cvxpy Variable, shape (K,)
        c̃.
    parameters : cvxpy expression, shape (K,)
        c = σ c̃.
    power : dict
        "input", "output", "reference" → the power as an affine expression of c.
    scale_variable : str or None
        ``"inverse_N"`` or ``"gamma"`` when the design is a dual (shortest N, best γ).
    maps : AffineMaps
        The family's information and powers per parameter.
    scale : cvxpy Variable or None
        The dual's variable t (the application requirement is scaled by it).
    """

    model: object
    family: object
    N: int
    lambda0: float
    closed_loop: bool
    T: np.ndarray
    scaled_information: object
    information: object
    sigma: float
    scaled_parameters: object
    parameters: object
    power: dict
    maps: object = None
    scale_variable: str | None = None
    scale: object | None = None

    @property
    def d(self) -> int:
        """The number of parameters."""
        return self.T.shape[0]

    def scaled(self, rhs):
        """``rhs`` multiplied by the dual's variable t, when there is one."""
        return rhs if self.scale is None else rhs * self.scale
