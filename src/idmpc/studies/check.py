"""Is an identified model good enough for a design scenario's application? The scenario's
V_app, γ, α and containment test around the estimate (:func:`idmpc.validation.check.application_check`)."""

from __future__ import annotations

from idmpc.application.cost import ApplicationCost
from idmpc.errors import InputError
from idmpc.identification.plant import PlantModel
from idmpc.scenario.kinds import load_scenario
from idmpc.scenario.plant_design import PlantDesignScenario
from idmpc.scenario.schema import Scenario
from idmpc.studies.plant_design import plant_application_cost, plant_hessian
from idmpc.validation.check import ApplicationCheck, application_check

__all__ = ["check_against_scenario"]


def check_against_scenario(estimate, scenario, *, samples: int = 1000, seed=0, jobs: int = 1,
                           hessian=None) -> ApplicationCheck:
    """:func:`application_check` with a design scenario's application (V_app, γ, α, its test).

    The scenario's model structure must be the estimate's (same parameter names); its
    controller, reference and semantics are rebuilt on θ̂, and V''_app at θ̂ is estimated
    by the scenario's [hessian] method (as the design did at θ₀) unless given.

    Parameters
    ----------
    estimate : Estimate
        θ̂ and its covariance (``identify``, ``load_estimate``).
    scenario : Scenario, PlantDesignScenario, str or path
        The design scenario (file or built-in name); a plant design's for a plant model's
        estimate (``idmpc identify --plant``'s model.json): V_app is then its MPC's closed loop
        around θ̂, V''_app by its [hessian] method, the test the ellipsoid.
    samples : int
        Draws θ ~ N(θ̂, P) for the sampled probability.
    seed : seed
        Of the draws and the boundary rays.
    jobs : int
        Processes for the simulations.
    hessian : array_like, shape (d, d), optional
        V''_app at θ̂ (e.g. the design's); estimated by the scenario's method otherwise.

    Returns
    -------
    ApplicationCheck
        As :func:`application_check`.
    """
    s = scenario if isinstance(scenario, Scenario | PlantDesignScenario) else load_scenario(scenario)
    if isinstance(s, PlantDesignScenario):
        return _check_plant(estimate, s, samples, seed, jobs, hessian)
    if not isinstance(s, Scenario):
        raise InputError(f"scenario {s.name!r} is a {s.kind!r} scenario: the check reads a design's "
                         "application (kind 'design' or 'plant-design')", field="scenario")
    nominal = s.model.build()
    names = tuple(getattr(estimate.model, "names", ()))
    if tuple(nominal.names) != names:
        raise InputError(f"the estimate's parameters {list(names)} are not the scenario's model "
                         f"{list(nominal.names)} ({s.model.structure}); identify the structure the "
                         "design used", field="estimate")
    if s.application.controller not in ("p", "mpc"):
        raise InputError(f"the scenario's application is {s.application.controller!r}, not a controller to "
                         "simulate (application.controller 'p' or 'mpc'): the check needs V_app itself",
                         field="application.controller")
    model = estimate.model.with_theta(estimate.theta)
    cost = ApplicationCost(model, s.application.controller_spec(), s.application.reference.signal(),
                           semantics=s.application.resolved_semantics, metric=s.application.metric)
    if hessian is None:
        hessian = s.hessian.estimate(cost, gamma=s.experiment.gamma, jobs=jobs).matrix
    ex = s.experiment
    return application_check(estimate, cost, gamma=ex.gamma, alpha=ex.alpha, dof=ex.dof, hessian=hessian,
                             application_set=s.design.application_set,
                             boundary_directions=s.design.boundary_directions, samples=samples, seed=seed,
                             jobs=jobs)


def _check_plant(estimate, s: PlantDesignScenario, samples: int, seed, jobs, hessian) -> ApplicationCheck:
    """The check of a plant model's estimate against a plant design's application."""
    if not isinstance(estimate.model, PlantModel):
        raise InputError(f"scenario {s.name!r} designs for a plant: the estimate must be a plant model's "
                         "(idmpc identify --plant writes one), not a linear model's", field="estimate")
    nominal = s.build_model()
    if nominal.plant.name != estimate.model.plant.name or tuple(nominal.free) != tuple(estimate.model.free):
        raise InputError(f"the estimate is of plant {estimate.model.plant.name!r} with parameters "
                         f"{list(estimate.model.free)}; scenario {s.name!r} designs for "
                         f"{nominal.plant.name!r} with {list(nominal.free)}", field="estimate")
    model = nominal.with_theta(estimate.theta)
    cost = plant_application_cost(s, model)
    notes: list = []
    if hessian is None:
        hessian = plant_hessian(s, model, cost, jobs, False, notes)[1]
    ex = s.experiment
    res = application_check(estimate, cost, gamma=ex.gamma, alpha=ex.alpha, dof=ex.dof, hessian=hessian,
                            application_set="ellipsoid", samples=samples, seed=seed, jobs=jobs)
    res.notes.extend(notes)
    return res
