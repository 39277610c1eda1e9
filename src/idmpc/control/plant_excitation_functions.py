"""The CasADi functions of the excitation MPC for a nonlinear plant, one set per model
structure and horizon (θ symbolic: a new θ̂ needs no rebuild): the MPC's prediction and
linearization, the stabilized predictor's step and sensitivity, and the planned window's
sensitivities and their Jacobian in the planned inputs."""

from __future__ import annotations

import dataclasses

import numpy as np

from idmpc._jit import casadi_jit_options
from idmpc.errors import UnsupportedError

__all__ = ["ExcitationFunctions", "refuse_outputs_of_the_input"]


def refuse_outputs_of_the_input(model) -> None:
    """The excitation MPC and its loop measure outputs of the state alone: an output map that
    reads the input (output(x, u, p)) is refused, naming ``model.measured``. (The loop
    measures before it acts, so y(t) reads u(t − 1), while a record pairs y(t) with u(t); and
    the plan's information would need ∂y/∂u.)

    Parameters
    ----------
    model : PlantModel
    """
    p = model.plant
    if model.measured == "output" and p.output_reads_input:
        raise UnsupportedError(f"plant {p.name!r}'s outputs read the input (output(x, u, p)): the "
                               "excitation MPC measures outputs of the state alone; measure states "
                               "(model.measured = state names) or an output map of x",
                               field="model.measured")


class ExcitationFunctions:
    """CasADi functions of one model structure (θ symbolic: a new θ̂ needs no rebuild)."""

    def __init__(self, model, horizon: int, mpc_substeps: int):
        import casadi as ca

        p = model.plant
        refuse_outputs_of_the_input(model)
        n, m, d = p.n, p.m, model.n_params
        x, u, th = model._symbols()
        pdict = model._pdict(th)
        # the MPC's prediction and its linearization: (x, u, θ) → (x⁺, A, B)
        mpc_model = dataclasses.replace(model, substeps=mpc_substeps, _cache={})
        xn = mpc_model._discrete(x, u, th)
        step = ca.Function("lin", [x, u, th], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
        T = horizon
        U = ca.MX.sym("U", m, T)
        TH = ca.MX.sym("th", d)
        Xk = ca.MX.sym("X", n, T)
        self.linearize = ca.Function("linearize", [Xk, U, TH],
                                     list(step.map(T, "serial")(Xk, U, ca.repmat(TH, 1, T))))
        # the stabilized predictor: the plant's state x (the data, or its prediction in the
        # plan), the predictor's x̂ and S = ∂x̂/∂θ; u is the applied input
        xh = ca.SX.sym("xh", n)
        S = ca.SX.sym("S", n, d)
        if model.feedback is not None:
            K = ca.DM(model.feedback[0])
            ua = u + K @ (x - xh)            # r − K(x̂ − x_op) with r = u + K(x − x_op)
        else:
            ua = u
        xhn = model._discrete(xh, ua, th)
        Sn = ca.jacobian(xhn, xh) @ S + ca.jacobian(xhn, th)
        xn_pred = model._discrete(x, u, th)
        y = model._output_expr(xh, u, pdict)   # (h of x alone: refused above otherwise)
        sw = ca.DM(np.sqrt(model.weights))
        psi = ca.diag(sw) @ (ca.jacobian(y, xh) @ S + ca.jacobian(y, th))     # (ny, d), weighted
        self.psi = ca.Function("psi", [xh, S, th], [psi])
        self.advance = ca.Function("advance", [x, xh, S, u, th], [xn_pred, xhn, Sn])
        # the plan's ψ and ∂ψ/∂U by the chain rule along the plan: z = (x, x̂, vec S) with
        # z⁺ = Φ(z, u) and ψ = Ψ(z); per sample the small Jacobians Φ_z, Φ_u, Ψ_z, then
        # ∂z_k/∂U = Φ_z ∂z_{k−1}/∂U + Φ_u e_{k−1} in numpy (an SX graph of the whole plan's
        # Jacobian has 1.5 M instructions for the pendulum and costs 13 ms; this costs < 1 ms)
        z = ca.vertcat(x, xh, ca.vec(S))
        zn = ca.vertcat(xn_pred, xhn, ca.vec(Sn))
        zstep = ca.Function("zstep", [x, xh, S, u, th], [zn, ca.jacobian(zn, z), ca.jacobian(zn, u)])
        zs = ca.SX.sym("z", z.shape[0])
        zsplit = (zs[:n], zs[n:2 * n], ca.reshape(zs[2 * n:], n, d))
        zf = _compiled(ca.Function("zf", [zs, u, th], zstep(*zsplit, u, th)))
        pz = ca.vec(self.psi(*zsplit[1:], th))
        zpsi = _compiled(ca.Function("zpsi", [zs, th], [pz, ca.jacobian(pz, zs)]))
        Z0 = ca.MX.sym("z0", z.shape[0])
        Zs, Az, Bz = zf.mapaccum("plan", T, [0], [0])(Z0, U, ca.repmat(TH, 1, T))
        Pz, Jz = zpsi.map(T, "serial")(Zs, ca.repmat(TH, 1, T))
        self.plan = ca.Function("plan", [Z0, U, TH], [Pz, Jz, Az, Bz])
        zv = ca.Function("zv", [zs, u, th], [zstep(*zsplit, u, th)[0]])
        Zv = zv.mapaccum("values", T, [0], [0])(Z0, U, ca.repmat(TH, 1, T))
        self.plan_values = ca.Function("plan_values", [Z0, U, TH],
                                       [zpsi.map(T, "serial")(Zv, ca.repmat(TH, 1, T))[0]])
        self._past_funs = {}
        self._zh_step = None
        self.nz = int(z.shape[0])
        self.ny = model.n_outputs
        self.n, self.m, self.d, self.T = n, m, d, T


    def past(self, P: int):
        """Function (z0 = (x̂₀, vec S₀), X (n×(P−1)), U (m×(P−1)), θ) → (vec ψ of the first P−1
        samples (ny d × (P−1)), the predictor's (x̂, vec S) after them): the window's past,
        compiled once per length."""
        import casadi as ca

        if P not in self._past_funs:
            if self._zh_step is None:
                n, m, d = self.n, self.m, self.d
                zh, xj, uj = ca.SX.sym("zh", n + n * d), ca.SX.sym("x", n), ca.SX.sym("u", m)
                th = ca.SX.sym("th", d)
                xh, S = zh[:n], ca.reshape(zh[n:], n, d)
                _, xhn, Sn = self.advance(xj, xh, S, uj, th)
                outs = [ca.vertcat(xhn, ca.vec(Sn)), ca.vec(self.psi(xh, S, th))]
                self._zh_step = _compiled(ca.Function("zh_step", [zh, xj, uj, th], outs))
            Z0 = ca.MX.sym("z0", self.n + self.n * self.d)
            X, U = ca.MX.sym("X", self.n, P - 1), ca.MX.sym("U", self.m, P - 1)
            TH = ca.MX.sym("th", self.d)
            Zs, Ps = self._zh_step.mapaccum("past", P - 1)(Z0, X, U, ca.repmat(TH, 1, P - 1))
            self._past_funs[P] = ca.Function("past", [Z0, X, U, TH], [Ps, Zs[:, -1]])
        return self._past_funs[P]


def _compiled(fun):
    """``fun`` compiled to C by the system compiler (once per structure, ~1 s; evaluated 5–10×
    faster than CasADi's virtual machine), or ``fun`` itself where no compiler works."""
    import casadi as ca

    try:
        out = ca.Function(fun.name(), fun.sx_in(), fun.call(fun.sx_in()), casadi_jit_options(("-O1",)))
        out(*[np.zeros(fun.size_in(i)) for i in range(fun.n_in())])   # fail here, not in a step
        return out
    except Exception:      # no compiler: interpreted (slower, same numbers to rounding)
        return fun
