"""How V''_app(θ₀) is estimated, as one settings object: the method by name and the settings
it reads (:class:`HessianSettings`). A scenario's ``[hessian]`` table builds it key for key;
from Python it is ``HessianSettings(method="fit", points=60).estimate(cost, gamma=…)``.
"""

from __future__ import annotations

from dataclasses import dataclass

from idmpc import _checks
from idmpc.application.hessian import (
    HessianEstimate,
    central_difference_hessian,
    ellipsoid_hessian,
    quadratic_fit_hessian,
)
from idmpc.errors import InputError

__all__ = ["HESSIAN_METHODS", "HessianSettings"]

#: The estimators by name, with the settings each reads (the others must keep their
#: defaults: a setting the method ignores is refused, never silently dropped).
HESSIAN_METHODS = {
    "central": ("level",),
    "richardson": ("level",),
    "fit": ("points", "seed"),
    "ellipsoid": ("points", "seed"),
}


@dataclass(frozen=True)
class HessianSettings:
    """How V''_app(θ₀) is estimated from the application cost.

    Parameters
    ----------
    method : {"central", "richardson", "fit", "ellipsoid"}
        Central differences (2d² + 1 evaluations), the same Richardson-extrapolated, a
        least-squares quadratic fit on sampled points, or the minimum-volume ellipsoid of
        boundary points of {V_app ≤ 1/γ} (:mod:`idmpc.application.hessian`).
    level : float
        Differences: the probes reach V_app ≈ level/γ, 0 < level < 1.
    points : int, optional
        Fit and ellipsoid: the sample size (default: the method's own).
    seed : int
        Fit and ellipsoid: the seed of their random points (≥ 0).

    Examples
    --------
    >>> idmpc.HessianSettings(method="fit", points=40).unused_fields()
    ('level',)
    """

    method: str = "central"
    level: float = 0.01
    points: int | None = None
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.method, str) or self.method not in HESSIAN_METHODS:
            names = list(HESSIAN_METHODS)
            raise InputError(f"method must be {', '.join(repr(n) for n in names[:-1])} or {names[-1]!r}, got "
                             f"{self.method!r}", field="method")
        level = _checks.positive(self.level, "level")
        if not level < 1:
            raise InputError(f"level must lie in (0, 1), got {self.level}", field="level")
        object.__setattr__(self, "level", level)
        if self.points is not None:
            object.__setattr__(self, "points", _checks.integer(self.points, "points", minimum=1))
        object.__setattr__(self, "seed", _checks.integer(self.seed, "seed", minimum=0))
        defaults = HessianSettings.__dataclass_fields__
        for name in self.unused_fields():
            if getattr(self, name) != defaults[name].default:
                raise InputError(f"{name} does not apply to method {self.method!r} (it reads "
                                 f"{', '.join(HESSIAN_METHODS[self.method])}); remove it", field=name)

    def unused_fields(self) -> tuple[str, ...]:
        """The settings the method does not read.

        Returns
        -------
        tuple of str
        """
        reads = HESSIAN_METHODS.get(self.method, ())
        return tuple(n for n in ("level", "points", "seed") if n not in reads)

    def estimate(self, cost, *, gamma: float, jobs: int = 1) -> HessianEstimate:
        """V''_app(θ₀) of ``cost`` by the method.

        Parameters
        ----------
        cost : callable
            θ ↦ V_app(θ), with ``theta0`` (an :class:`~idmpc.application.ApplicationCost`).
        gamma : float
            The accuracy γ (the probes' scale: V_app ≈ 1/γ on the boundary).
        jobs : int
            Parallel evaluations.

        Returns
        -------
        HessianEstimate
        """
        if self.method in ("central", "richardson"):
            return central_difference_hessian(cost, gamma=gamma, level=self.level,
                                              richardson=self.method == "richardson", jobs=jobs)
        if self.method == "fit":
            return quadratic_fit_hessian(cost, gamma=gamma, n_points=self.points, seed=self.seed, jobs=jobs)
        return ellipsoid_hessian(cost, gamma=gamma, n_directions=self.points, seed=self.seed, jobs=jobs)
