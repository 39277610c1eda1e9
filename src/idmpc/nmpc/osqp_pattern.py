"""The OSQP engine's fixed QP: its sparsity, scaling and the index maps that refill it.

The successive-linearization QP in z = (x₀…x_T, u₀…u_{T−1}, state-bound slacks, slacks of
the general rows) has the same sparsity at every sample; only the values of A_k, B_k (and
with an output cost the state blocks of P), q and the rows' sides change. This module lays
the pattern out once (:func:`qp_pattern`): the entries of P (upper triangle) and A in a
fixed order, their permutation into CSC order, the per-entry scale factors of the scaled
QP (P̃ = S P S, Ã = D A S), the constant values, and where each changing value goes.
:class:`~idmpc.nmpc.slmpc.SLMPC` fills it every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["QPPattern", "csc_permutation", "qp_pattern"]


@dataclass(frozen=True, eq=False)
class QPPattern:
    """The fixed QP of one SLMPC (see the module docstring); arrays are read, and the three
    buffers (``q_buf``, ``lo_buf``, ``hi_buf``) written in place, every sample.

    Attributes
    ----------
    nz, n_con : int
        Variables and constraint rows.
    row_u, row_du, row_xb, row_gen : int
        First rows of the input bounds, rate bounds, soft state bounds and general rows.
    yrows : list of (int, int, int)
        (general row, stage, output) of each output bound.
    cross, hard : bool
        x_k × u_k blocks in P (a cross weight S, or an output cost on outputs that read the
        input); hard state rows (their slacks fixed at 0).
    Prows, Pcols, Arows, Acols : ndarray of int
        The entries of P (upper) and A in the pattern's order.
    Pperm : ndarray of int
        Pattern order → CSC order of P; ``Pshape_csc`` the CSC matrix of that pattern.
    Pfac, scale, row_scale : ndarray
        Scale factor of every P entry, variable and row.
    Pu, Ps : ndarray
        The input blocks' and slacks' constant P values (pattern order).
    Pv_const : ndarray
        P's values in CSC order without an output cost (scaled).
    Av_csc : ndarray
        A's constant values in CSC order (scaled); ``ia_csc``, ``ib_csc`` where A_k, B_k go,
        ``Afac_a``, ``Afac_b`` their scale factors (with the sign of −A_k, −B_k).
    triu_n : (ndarray, ndarray)
        The upper triangle of an n × n block.
    y_csc, y_fac, y_k, y_a, y_hi_rows, y_lo, y_hi : ndarray or None
        The output rows: their coefficients' CSC positions and factors, stages, outputs,
        rows, and bounds.
    dlo_T, dhi_T : ndarray or None
        The rate bounds over the horizon.
    slack_rows : ndarray of int
        The rows s ≤ 0 of hard bounds (opened when the hard QP is infeasible).
    q_buf, lo_buf, hi_buf : ndarray
        The per-sample q and sides, their constant parts filled.
    Pu_uu, Pu_xu : ndarray of int or None
        Where in ``Pu`` each stage's input block (its upper triangle, (T, m(m+1)/2)) and
        x_k × u_k block ((T, n m), row-major; None without them) sit: an output cost on
        outputs that read the input adds to both each sample.
    """

    nz: int
    n_con: int
    row_u: int
    row_du: int
    row_xb: int
    row_gen: int
    yrows: list
    cross: bool
    hard: bool
    Prows: np.ndarray
    Pcols: np.ndarray
    Arows: np.ndarray
    Acols: np.ndarray
    Pperm: np.ndarray
    Pshape_csc: object
    Pfac: np.ndarray
    scale: np.ndarray
    row_scale: np.ndarray
    Pu: np.ndarray
    Ps: np.ndarray
    Pv_const: np.ndarray
    Av_csc: np.ndarray
    ia_csc: np.ndarray
    ib_csc: np.ndarray
    Afac_a: np.ndarray
    Afac_b: np.ndarray
    triu_n: tuple
    y_csc: np.ndarray
    y_fac: np.ndarray
    y_k: np.ndarray
    y_a: np.ndarray
    y_hi_rows: np.ndarray
    y_lo: np.ndarray | None
    y_hi: np.ndarray | None
    dlo_T: np.ndarray | None
    dhi_T: np.ndarray | None
    slack_rows: np.ndarray
    q_buf: np.ndarray
    lo_buf: np.ndarray
    hi_buf: np.ndarray
    Pu_uu: np.ndarray | None = None
    Pu_xu: np.ndarray | None = None


def csc_permutation(rows, cols, shape):
    """(pattern order → CSC order, the CSC matrix of the pattern) of entries (rows, cols)."""
    M = sp.coo_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape).tocsc()
    M.sort_indices()
    return (M.data.astype(int) - 1), M


@dataclass(frozen=True)
class _Index:
    """Where the blocks of z sit: the states x_k, inputs u_k and state-bound slacks of stage k."""

    n: int
    m: int
    T: int
    nb: int

    @property
    def nx(self) -> int:
        return (self.T + 1) * self.n

    def x(self, k):
        return np.arange(k * self.n, (k + 1) * self.n)

    def u(self, k):
        return self.nx + np.arange(k * self.m, (k + 1) * self.m)

    def slack(self, k):
        return self.nx + self.T * self.m + np.arange((k - 1) * self.nb, k * self.nb)


def qp_pattern(problem, settings, n: int, m: int, T: int) -> QPPattern:
    """The fixed QP of the SLMPC of ``problem`` (an MPCProblem) with ``settings``.

    Parameters
    ----------
    problem : MPCProblem
        Weights, bounds, scales, general and output rows.
    settings : NMPCSettings
        The state-bound penalty and its weight.
    n, m, T : int
        States, inputs, horizon.

    Returns
    -------
    QPPattern
    """
    bounded = problem.bounded_states
    du = None if problem.du_lower is None else (problem.du_lower, problem.du_upper)
    idx = _Index(n, m, T, bounded.size)
    gen = problem.general_rows()     # linear constraints, terminal bounds
    # output bounds: general rows whose coefficients and sides are the outputs linearized
    # along each sample's plan (written in SLMPC._qp_data)
    yrows = []
    for k, a, lo, hi in problem.output_rows():
        yrows.append((len(gen), k, a))
        gen.append((k, np.zeros(n), np.zeros(m), lo, hi, 1.0))
    nz = idx.nx + T * m + T * idx.nb + len(gen)
    Prows, Pcols = _hessian_entries(idx, problem.couples_stage, len(gen))
    Pperm, Pshape_csc = csc_permutation(Prows, Pcols, (nz, nz))
    Arows, Acols, gen_vals, rows = _constraint_entries(idx, gen, du is not None, bounded)
    n_con = rows["gen"] + 3 * len(gen)
    Aperm, _ = csc_permutation(Arows, Acols, (n_con, nz))
    # scale factors per entry: P̃ = S P S, Ã = D A S (rows scaled like their variable)
    sx, su, sb = problem.x_scale, problem.u_scale, problem.x_scale[bounded]
    sg = np.array([g[5] for g in gen], float)      # a general row's unit
    scale = np.concatenate([np.tile(sx, T + 1), np.tile(su, T), np.tile(sb, T), sg])
    row_scale = np.concatenate([1.0 / sx, np.tile(1.0 / sx, T), 1.0 / np.tile(su, T),
                                1.0 / np.tile(su, T) if du is not None else np.zeros(0),
                                np.tile(np.concatenate([1 / sb, 1 / sb, 1 / sb]), T), np.repeat(1.0 / sg, 3)])
    Pfac = scale[Prows] * scale[Pcols]
    Afac = row_scale[Arows] * scale[Acols]
    Av0, ia, ib, y_entries = _value_template(idx, du is not None, gen, gen_vals, yrows,
                                             problem.output_reads_input)
    costs = _slack_costs(settings, sb, sg, T)
    sides = _sides(problem, settings, idx, du, gen, rows, costs[1])
    triu_n = np.triu_indices(n)
    Pu = _input_blocks(problem, T)
    Hx = np.zeros((T + 1, n, n))
    Hx[:T] = 2 * problem.Q
    Hx[T] = 2 * problem.P
    Pv_const = (np.concatenate([Hx[:, triu_n[0], triu_n[1]].ravel(), Pu, costs[0]]) * Pfac)[Pperm]
    # A in CSC order: the constant entries scaled once; where each A_k, B_k entry goes
    inv = np.empty_like(Aperm)
    inv[Aperm] = np.arange(Aperm.size)  # entry order → CSC position
    y_a = np.array([a for _, _, a in yrows], int)
    return QPPattern(
        nz=nz, n_con=n_con, row_u=rows["u"], row_du=rows["du"], row_xb=rows["xb"], row_gen=rows["gen"],
        yrows=yrows, cross=problem.couples_stage, hard=sides["hard"], Prows=Prows, Pcols=Pcols, Arows=Arows,
        Acols=Acols, Pperm=Pperm, Pshape_csc=Pshape_csc, Pfac=Pfac, scale=scale, row_scale=row_scale, Pu=Pu,
        Ps=costs[0], Pv_const=Pv_const, Av_csc=(Av0 * Afac)[Aperm], ia_csc=inv[ia], ib_csc=inv[ib],
        Afac_a=-Afac[ia], Afac_b=-Afac[ib], triu_n=triu_n, y_csc=inv[y_entries], y_fac=Afac[y_entries],
        y_k=np.array([k for _, k, _ in yrows], int), y_a=y_a,
        y_hi_rows=rows["gen"] + 3 * np.array([j for j, _, _ in yrows], int),
        y_lo=problem.output_lower[y_a] if yrows else None, y_hi=problem.output_upper[y_a] if yrows else None,
        dlo_T=None if du is None else np.tile(du[0], T), dhi_T=None if du is None else np.tile(du[1], T),
        slack_rows=sides["slack_rows"], q_buf=sides["q"], lo_buf=sides["lo"], hi_buf=sides["hi"],
        **_input_block_positions(problem, n, m, T))


def _hessian_entries(idx: _Index, cross: bool, ng: int):
    """P's entries (upper triangle): a dense n × n block per stage's state; the input blocks
    with their Δu coupling; x_k × u_k blocks with a cross weight; the slacks' diagonal."""
    n, m, T = idx.n, idx.m, idx.T
    rows, cols = [], []
    for k in range(T + 1):
        r, c = np.triu_indices(n)
        rows.append(idx.x(k)[r])
        cols.append(idx.x(k)[c])
    for k in range(T):
        r, c = np.triu_indices(m)
        rows.append(idx.u(k)[r])
        cols.append(idx.u(k)[c])
        if k + 1 < T:
            rr, cc = np.meshgrid(idx.u(k), idx.u(k + 1), indexing="ij")
            rows.append(rr.ravel())
            cols.append(cc.ravel())
    if cross:      # the cross weight: x_k × u_k blocks (x before u: upper triangle)
        for k in range(T):
            rr, cc = np.meshgrid(idx.x(k), idx.u(k), indexing="ij")
            rows.append(rr.ravel())
            cols.append(cc.ravel())
    for k in range(1, T + 1):
        rows.append(idx.slack(k))
        cols.append(idx.slack(k))
    s0 = idx.nx + T * m + T * idx.nb
    rows.append(s0 + np.arange(ng))
    cols.append(s0 + np.arange(ng))
    return np.concatenate(rows), np.concatenate(cols)


def _constraint_entries(idx: _Index, gen, rate: bool, bounded):
    """A's entries, the general rows' constant values and the first row of each block:
    x₀ = x_meas (n); dynamics (T n); input bounds (T m); rate bounds (T m); soft state
    bounds (3 nb per stage); general rows (3 each)."""
    n, m, T, nb = idx.n, idx.m, idx.T, idx.nb
    rows, cols = [np.arange(n)], [idx.x(0)]
    for k in range(T):
        base = n + k * n
        rr, cc = np.meshgrid(base + np.arange(n), idx.x(k), indexing="ij")   # −A_k
        rows += [base + np.arange(n), rr.ravel()]
        cols += [idx.x(k + 1), cc.ravel()]
        rr, cc = np.meshgrid(base + np.arange(n), idx.u(k), indexing="ij")   # −B_k
        rows.append(rr.ravel())
        cols.append(cc.ravel())
    first = {"u": n + T * n}
    rows.append(first["u"] + np.arange(T * m))
    cols.append(idx.nx + np.arange(T * m))
    first["du"] = first["u"] + T * m
    if rate:
        rows.append(first["du"] + np.arange(T * m))
        cols.append(idx.nx + np.arange(T * m))
        rows.append(first["du"] + m + np.arange((T - 1) * m))
        cols.append(idx.nx + np.arange((T - 1) * m))
    first["xb"] = first["du"] + (T * m if rate else 0)
    # soft state bounds: x_k,i − s ≤ hi, x_k,i + s ≥ lo, s ≥ 0   (k = 1 … T)
    for k in range(1, T + 1):
        base = first["xb"] + (k - 1) * 3 * nb
        rows += [base + np.arange(nb), base + np.arange(nb), base + nb + np.arange(nb),
                 base + nb + np.arange(nb), base + 2 * nb + np.arange(nb)]
        xb = idx.x(k)[bounded]
        cols += [xb, idx.slack(k), xb, idx.slack(k), idx.slack(k)]
    # general rows g = c x_k + d u_k: g − s ≤ hi, g + s ≥ lo, s ≥ 0 (s fixed at 0 when hard)
    first["gen"] = first["xb"] + 3 * T * nb
    s0 = idx.nx + T * m + T * nb
    gen_vals = []
    for j, (k, cx, dg, _, _, _) in enumerate(gen):
        base = first["gen"] + 3 * j
        sj = np.array([s0 + j])
        xu_cols = np.concatenate([idx.x(k), idx.u(k) if k < T else np.zeros(0, int)])
        xu_vals = np.concatenate([cx, dg if k < T else np.zeros(0)])
        rows += [np.full(xu_cols.size, base), [base], np.full(xu_cols.size, base + 1), [base + 1], [base + 2]]
        cols += [xu_cols, sj, xu_cols, sj, sj]
        gen_vals += [xu_vals, [-1.0], xu_vals, [1.0], [1.0]]
    return np.concatenate(rows), np.concatenate(cols), gen_vals, first


def _value_template(idx: _Index, rate: bool, gen, gen_vals, yrows, reads_input: bool):
    """A's values in entry order (constant parts filled once), where A_k and B_k go (ia, ib),
    and where each output row's coefficients sit (two copies: g − s ≤ hi and g + s ≥ lo)."""
    n, m, T, nb = idx.n, idx.m, idx.T, idx.nb
    Av, ia, ib = [np.ones(n)], [], []
    pos = n
    for _ in range(T):
        Av.append(np.ones(n))
        pos += n
        ia.append(np.arange(pos, pos + n * n))
        Av.append(np.zeros(n * n))
        pos += n * n
        ib.append(np.arange(pos, pos + n * m))
        Av.append(np.zeros(n * m))
        pos += n * m
    Av.append(np.ones(T * m))
    if rate:
        Av += [np.ones(T * m), -np.ones((T - 1) * m)]
    for _ in range(T):
        Av += [np.ones(nb), -np.ones(nb), np.ones(nb), np.ones(nb), np.ones(nb)]
    Av += [np.asarray(v, float) for v in gen_vals]
    Av0 = np.concatenate(Av)
    pos = Av0.size - sum(np.asarray(v).size for v in gen_vals)
    # an output row's coefficients: on x_k, and on u_k too where the outputs read the input
    # (their rows are then on stages 0…T−1, which all have a u_k)
    w = n + (m if reads_input else 0)
    y_pos = {}
    for j, (k, _, _, _, _, _) in enumerate(gen):
        L = n + (m if k < T else 0)
        y_pos[j] = np.concatenate([pos + np.arange(w), pos + L + 1 + np.arange(w)])
        pos += 2 * L + 3
    y_entries = (np.array([y_pos[j] for j, _, _ in yrows], int).reshape(-1, 2 * w)
                 if yrows else np.zeros((0, 2 * w), int))
    return Av0, np.concatenate(ia), np.concatenate(ib), y_entries


def _slack_costs(settings, sb, sg, T: int):
    """(P and q of every slack): ρ(s̃² + s̃) ("exact") or ρ s̃² ("quadratic") in the scaled
    slack s̃ = s / scale."""
    rho = settings.state_bound_weight
    ssl = np.concatenate([np.tile(sb, T), sg])            # every slack's unit
    Ps = np.full(ssl.size, 2 * rho) / ssl**2
    qs = np.full(ssl.size, rho) / ssl
    if settings.state_bound_penalty == "quadratic":
        qs[:] = 0.0
    return Ps, qs


def _sides(problem, settings, idx: _Index, du, gen, first, qs) -> dict:
    """The per-sample q and the rows' sides with their constant parts, whether the state rows
    are hard, and the rows s ≤ 0 that make them hard."""
    n, m, T, nb = idx.n, idx.m, idx.T, idx.nb
    bounded = problem.bounded_states
    xlo, xhi = ((np.full(n, -np.inf), np.full(n, np.inf)) if problem.x_lower is None
                else (problem.x_lower, problem.x_upper))
    inf = np.full(nb, np.inf)
    # hard bounds: the slacks fixed at 0 (s ≤ 0 beside s ≥ 0); a step whose QP is then
    # infeasible opens them again (the exact penalty) and says so
    hard = settings.state_bound_penalty == "hard" and nb + len(gen) > 0
    s_hi = np.zeros(nb) if hard else inf
    xb_lo = np.tile(np.concatenate([-inf, xlo[bounded], np.zeros(nb)]), T)
    xb_hi = np.tile(np.concatenate([xhi[bounded], inf, s_hi]), T)
    g_lo = np.array([[-np.inf, g[3], 0.0] for g in gen]).ravel()
    g_hi = np.array([[g[4], np.inf, 0.0 if hard else np.inf] for g in gen]).ravel()
    slack_rows = np.concatenate([
        (first["xb"] + np.arange(T)[:, None] * 3 * nb + 2 * nb + np.arange(nb)[None, :]).ravel(),
        first["gen"] + 3 * np.arange(len(gen)) + 2])
    q = np.zeros(idx.nx + T * m + qs.size)
    q[idx.nx + T * m:] = qs  # slack penalty: constant
    lo0 = [np.zeros(n), np.zeros(T * n), np.tile(problem.u_lower, T)]
    hi0 = [np.zeros(n), np.zeros(T * n), np.tile(problem.u_upper, T)]
    if du is not None:
        lo0.append(np.tile(du[0], T))
        hi0.append(np.tile(du[1], T))
    return {"hard": hard, "slack_rows": slack_rows, "q": q, "lo": np.concatenate([*lo0, xb_lo, g_lo]),
            "hi": np.concatenate([*hi0, xb_hi, g_hi])}


def _input_block_positions(problem, n: int, m: int, T: int) -> dict:
    """Where :func:`_input_blocks` puts each stage's input block and x_k × u_k block."""
    mt = m * (m + 1) // 2
    starts = np.arange(T) * (mt + m * m)          # each block but the last has its Δu coupling
    uu = starts[:, None] + np.arange(mt)
    xu = None
    if problem.couples_stage:
        xu = T * mt + (T - 1) * m * m + np.arange(T)[:, None] * (n * m) + np.arange(n * m)
    return {"Pu_uu": uu, "Pu_xu": xu}


def _input_blocks(problem, T: int) -> np.ndarray:
    """P's constant input values (pattern order): 2(R + 2 W_Δ) per stage (the last 2(R + W_Δ)),
    the Δu coupling −2 W_Δ, and with a cross weight its blocks."""
    wd2 = np.diag(problem.R_rate)
    ju = np.triu_indices(problem.R.shape[0])
    Hu = 2 * (problem.R + np.diag(2 * wd2))
    Hu_last = 2 * (problem.R + np.diag(wd2))
    off = -2 * np.diag(wd2).ravel()
    u_vals = []
    for kk in range(T):
        u_vals.append((Hu_last if kk == T - 1 else Hu)[ju])
        if kk + 1 < T:
            u_vals.append(off)
    if problem.couples_stage:
        u_vals.append(np.tile(2 * problem.S.ravel(), T))
    return np.concatenate(u_vals)
