"""The cart on a finite track: a user's plant with a hard state bound that the best
swing-up rides (``idmpc bench mpc``, task ``cart-track``).

The plant is written here as a user writes one, through :class:`idmpc.Plant` (not a
built-in): a pole on a cart, swung up from hanging with |F| ≤ 10 N on a track of
±0.5 m. Unconstrained, the swing-up travels about 1.05 m; on the short track the
optimal trajectory runs into the track's end and stays on it for a while, so the hard
bound is active and decides the solution. The compiled engine (its interior point) and
IPOPT solve the same problem from the same perturbed starts.
"""

from __future__ import annotations

import time

import numpy as np

from idmpc import NMPCSettings, Plant
from idmpc.errors import IdmpcError
from idmpc.nmpc.engines import make_controller
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.nmpc.settings import wrap_angle
from idmpc.sim.nonlinear import simulate_mpc

__all__ = ["TRACK", "cart_on_track", "cart_settings", "run_cart"]

TRACK = 0.5   # [m], |position| ≤ TRACK


def _dynamics(x, u, p):
    import casadi as ca

    s, c = ca.sin(x[2]), ca.cos(x[2])
    mc, mp, l, g = p["mc"], p["mp"], p["l"], p["g"]
    den = mc + mp * s**2
    xdd = (u[0] + mp * s * (l * x[3] ** 2 + g * c)) / den
    thdd = (-u[0] * c - mp * l * x[3] ** 2 * c * s - (mc + mp) * g * s) / (l * den)
    return [x[1], xdd, x[3], thdd]


def cart_on_track(**parameters):
    """x = [position m, velocity m/s, angle rad (0 hanging), rate rad/s], u = [force N]."""
    p = {"mc": 1.0, "mp": 0.3, "l": 0.8, "g": 9.81, **parameters}
    return Plant("cart_on_track", ("position", "velocity", "angle", "rate"), ("force",), _dynamics, p,
                 ((-10.0,), (10.0,)), x_scale=(1.0, 2.0, np.pi, 5.0))


def cart_settings(penalty: str = "hard", **changes):
    """The swing-up MPC: upright target, the track bound on the position (stages 1…T).

    Two SQP iterations per sample: with one (the real-time iteration) the plan's first
    state comes from a linearization along the shifted plan, and where the swing-up
    turns the cart hard at the track's end that prediction is off by up to 8e-6 m (the
    closed loop crosses the bound by as much); the second linearization, along the new
    plan, brings it to 4e-7 m (20 starts).
    """
    inf = np.inf
    kw = dict(Ts=0.05, horizon=40, iterations=2, state_weight=[1.0, 0.3, 3.0, 0.3], input_weight=[0.05],
              target=[0.0, 0.0, np.pi, 0.0], wrap=(2,),
              x_bounds=([-TRACK, -inf, -inf, -inf], [TRACK, inf, inf, inf]), state_bound_penalty=penalty)
    kw.update(changes)
    return NMPCSettings(**kw)


def _starts(count: int, seed: int) -> np.ndarray:
    """Perturbed hanging starts: position ±0.2 m, velocity ±0.3 m/s, angle ±0.3 rad,
    rate ±0.5 rad/s (uniform, from ``seed``)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(count, 4)) * np.array([0.2, 0.3, 0.3, 0.5])


def swung_up(plant, settings, run, hold: float = 1.0, tolerance: float = 0.1) -> bool:
    """The pole within ``tolerance`` rad of upright for the last ``hold`` seconds."""
    n = max(1, round(hold / settings.Ts))
    err = wrap_angle(run.x[-n:, 2] - settings.target[2])
    return bool(run.status == "completed" and np.max(np.abs(err)) <= tolerance)


def run_cart(engines=("kernel", "ipopt"), *, starts: int = 20, seed: int = 0, duration: float = 8.0) -> dict:
    """Closed loops of each engine from the same perturbed starts: successes, the bound's
    largest violation over every sample, step times (pooled medians and 95th
    percentiles) and closed-loop costs."""
    plant, s = cart_on_track(), cart_settings()
    K = round(duration / s.Ts)
    out = {"track_m": TRACK, "starts": starts, "seed": seed, "steps": K, "horizon": s.horizon,
           "penalty": s.state_bound_penalty}
    x0s = _starts(starts, seed)
    for eng in engines:
        t0 = time.perf_counter()
        ctrl = IpoptMPC(plant, s) if eng == "ipopt" else make_controller(plant, s, eng)
        load = time.perf_counter() - t0
        times, ok, viol, costs, softened, failures = [], 0, 0.0, [], 0, 0
        for x0 in x0s:
            try:
                run = simulate_mpc(plant, ctrl, x0, K)
            except IdmpcError as exc:
                run = getattr(exc, "partial", None)
                if run is None:
                    failures += 1
                    continue
            times.append(run.step_seconds)
            ok += swung_up(plant, s, run)
            viol = max(viol, float(np.max(np.abs(run.x[:, 0])) - TRACK))
            costs.append(run.closed_loop_cost)
            softened += ctrl.stats.get("softened", 0)
            ctrl.stats["softened"] = 0
        t = np.concatenate(times) if times else np.array([np.nan])
        out[eng] = {"swung_up": int(ok), "bound_violation_m": max(viol, 0.0),
                    "median_us": float(np.median(t) * 1e6), "p95_us": float(np.percentile(t, 95) * 1e6),
                    "max_us": float(np.max(t) * 1e6),
                    "p95_over_median": float(np.percentile(t, 95) / np.median(t)),
                    "median_closed_loop_cost": float(np.median(costs)) if costs else None,
                    "softened_steps": int(softened), "failed_runs": int(failures), "load_seconds": load,
                    "solver": getattr(ctrl, "solver", "ipopt")}
    if "kernel" in out and "ipopt" in out:
        out["kernel_speedup_vs_ipopt"] = out["ipopt"]["median_us"] / out["kernel"]["median_us"]
    return out
