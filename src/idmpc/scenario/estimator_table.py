"""[estimator]: what an MPC scenario's controller measures, and the filter class that
estimates the rest (its table's keys are the class's own arguments)."""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

from idmpc.nmpc.estimate import ExtendedKalmanFilter
from idmpc.nmpc.unscented import UnscentedKalmanFilter
from idmpc.scenario.base import fail, unknown_key

__all__ = ["ESTIMATORS", "EstimatorTable", "estimator_keys"]


#: The estimators an [estimator] table's kind builds ("none": the whole state is measured).
ESTIMATORS = {"ekf": ExtendedKalmanFilter, "ukf": UnscentedKalmanFilter}
#: The estimator's arguments that other tables give: the plant, the sample time and the
#: substeps ([mpc]: the filter predicts by the controller's model), the measurement noise
#: ([simulation]: the sensors' σ, which the filter assumes).
_FROM_OTHER_TABLES = ("plant", "Ts", "substeps", "measurement_noise")


def estimator_keys(cls) -> tuple[str, ...]:
    """The keys of an [estimator] table for the estimator class ``cls``: its constructor's
    arguments but those other tables give.

    Parameters
    ----------
    cls : type
        A class of :data:`ESTIMATORS`.

    Returns
    -------
    tuple of str
    """
    params = inspect.signature(cls.__init__).parameters
    return tuple(p for p in params if p != "self" and p not in _FROM_OTHER_TABLES)


@dataclass(frozen=True)
class EstimatorTable:
    """[estimator]: what the controller measures. ``kind`` "none": the whole state (with
    simulation.noise); a key of :data:`ESTIMATORS` ("ekf": the extended Kalman filter,
    "ukf": the square-root unscented filter): the table's other keys are that class's
    arguments (``measured``, ``process_noise``, ``integrator``, ``disturbance``,
    ``disturbance_noise``, ``compiled``), checked by the class when the scenario is built.

    Attributes
    ----------
    kind : str
        "none" or a key of :data:`ESTIMATORS`.
    options : dict
        The estimator's arguments, as the table gives them.
    """

    kind: str = "none"
    options: dict = field(default_factory=dict)

    @classmethod
    def from_table(cls, data: dict, where: str) -> EstimatorTable:
        """The section from its table.

        Parameters
        ----------
        data : dict
            The [estimator] table.
        where : str
            Its name ("estimator").

        Returns
        -------
        EstimatorTable
        """
        kind = data.get("kind", "none")
        return cls(kind, {k: v for k, v in data.items() if k != "kind"})

    def to_table(self, used_only: bool = False) -> dict:
        """The table this section parses from.

        Parameters
        ----------
        used_only : bool
            Unused (the table holds only what was given).

        Returns
        -------
        dict
        """
        return {"kind": self.kind, **self.options}

    def __post_init__(self):
        w = "estimator"
        if not isinstance(self.kind, str) or (self.kind != "none" and self.kind not in ESTIMATORS):
            fail(f"{w}.kind", "must be 'none' (the state is measured), "
                 + " or ".join(repr(k) for k in ESTIMATORS) + f", got {self.kind!r}")
        if not isinstance(self.options, dict):
            fail(w, f"must be a table, got {type(self.options).__name__}")
        valid = sorted({k for c in ESTIMATORS.values() for k in estimator_keys(c)})
        for key in self.options:
            if key not in valid:
                unknown_key(f"{w}.{key}", key, ["kind", *valid])
            if self.kind == "none":
                fail(f"{w}.{key}", "needs kind = " + " or ".join(repr(k) for k in ESTIMATORS)
                     + " (with kind = 'none' the whole state is measured)")
            if key not in estimator_keys(ESTIMATORS[self.kind]):
                fail(f"{w}.{key}", f"does not apply to kind = {self.kind!r}; remove it")
        if self.kind != "none" and not self.options.get("measured"):
            fail(f"{w}.measured", f"is required with kind = {self.kind!r} (the names of the measured "
                 "states, or \"output\": the plant's output map)")
