"""Figures and animations of nonlinear MPC runs (drawing only)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from idmpc.io import atomic_write_bytes
from idmpc.nmpc.settings import wrap_angle
from idmpc.plotting import pyplot, save_figure

__all__ = ["animation", "replay_figure", "trajectory_figure"]


def trajectory_figure(path, plant, run, settings, *, title: str = ""):
    """States and inputs against time, with the input bounds."""
    plt = pyplot()
    n, m = plant.n, plant.m
    fig, axes = plt.subplots(n + m, 1, figsize=(6.5, 1.6 * (n + m)), sharex=True)
    xb = getattr(settings, "x_bounds", None)
    for i in range(n):
        axes[i].plot(run.t, run.x[:, i], "C0", label="state")
        if getattr(run, "x_hat", None) is not None and run.x_hat.shape[0]:
            axes[i].plot(run.t[: run.x_hat.shape[0]], run.x_hat[:, i], "C2", lw=0.8, ls="--",
                         label="estimate")
        if settings.target is not None:
            axes[i].axhline(settings.target[i], color="k", lw=0.6, ls=":", label="target")
        if xb is not None:
            for b, lab in ((np.asarray(xb[0], float).reshape(-1)[i], "bound"),
                           (np.asarray(xb[1], float).reshape(-1)[i], None)):
                if np.isfinite(b):
                    axes[i].axhline(b, color="r", lw=0.8, ls="--", label=lab)
        axes[i].set_ylabel(plant.state_label(i), fontsize=8)
    lo, hi = plant.u_bounds
    for j in range(m):
        ax = axes[n + j]
        ax.step(run.t[:-1], run.u[:, j], "C1", where="post", label="input")
        for b, lab in ((lo[j], "bound"), (hi[j], None)):
            if np.isfinite(b):
                ax.axhline(b, color="r", lw=0.8, ls="--", label=lab)
        ax.set_ylabel(plant.input_label(j), fontsize=8)
    for ax in axes:   # one legend per axis, for what it shows
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            ax.legend(handles, labels, fontsize=6, loc="upper right", ncol=len(handles))
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def replay_figure(path, plant, replay, *, title: str = ""):
    """A replay: each input as recorded and as the MPC would have sent it, then the states
    the MPC planned from (estimates, or the record's states)."""
    plt = pyplot()
    n, m = plant.n, plant.m
    fig, axes = plt.subplots(m + n, 1, figsize=(6.5, 1.6 * (m + n)), sharex=True)
    k = replay.steps_done
    for j in range(m):
        axes[j].step(replay.t, replay.u_recorded[:, j], "C0", where="post", label="recorded")
        axes[j].step(replay.t[:k], replay.u[:k, j], "C1", where="post", lw=0.9, label="MPC")
        axes[j].set_ylabel(plant.input_label(j), fontsize=8)
        axes[j].legend(fontsize=6, loc="upper right", ncol=2)
    for i in range(n):
        axes[m + i].plot(replay.t[:k], replay.x_hat[:k, i], "C2", lw=0.9)
        axes[m + i].set_ylabel(plant.state_label(i), fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _geometry(plant, x):
    """Link polylines for the pendulum and the arm."""
    if plant.name == "reaction_wheel_pendulum":
        l = plant.parameters["l"]
        # θp = 0 hangs down
        tip = np.array([l * np.sin(x[0]), -l * np.cos(x[0])])
        return [np.array([[0.0, 0.0], tip])], tip, x[2]
    if plant.name == "two_link_arm":
        l1, l2 = plant.parameters["l1"], plant.parameters["l2"]
        p1 = np.array([l1 * np.cos(x[0]), l1 * np.sin(x[0])])
        p2 = p1 + np.array([l2 * np.cos(x[0] + x[2]), l2 * np.sin(x[0] + x[2])])
        return [np.array([[0.0, 0.0], p1, p2])], p2, None
    if plant.name == "cart_pole":
        # the cart at (p, 0), the pole hanging at θ = 0; the cart is drawn as its outline
        l = plant.parameters["l"]
        cart = np.array([x[0], 0.0])
        tip = cart + np.array([l * np.sin(x[2]), -l * np.cos(x[2])])
        w, h = 0.4 * l, 0.2 * l
        box = cart + np.array([[-w, -h], [w, -h], [w, h], [-w, h], [-w, -h]])
        return [np.array([cart, tip]), box], tip, None
    return None, None, None


def animation(path, plant, run, *, fps: int = 10, max_frames: int = 150, target=None):
    """A GIF of the pendulum (with its reaction wheel turning), the arm or the cart-pole (its
    cart riding the track), with the tip's trace and, given the target state, where the tip
    should end (other plants: skipped, returns None). Axes in metres."""
    if _geometry(plant, run.x[0])[0] is None:
        return None
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    dt = run.t[1] - run.t[0]
    stride = max(1, round(1.0 / (fps * dt)), int(np.ceil(run.x.shape[0] / max_frames)))
    frames = range(0, run.x.shape[0], stride)
    reach = 2.2 if plant.name == "two_link_arm" else 1.6 * plant.parameters.get("l", 1.0)
    fig, ax = plt.subplots(figsize=(3.8, 3.8))
    if plant.name == "cart_pole":   # the track's extent: where the cart went, with the pole's room
        lo, hi = float(np.min(run.x[:, 0])), float(np.max(run.x[:, 0]))
        half = max(0.5 * (hi - lo) + reach, reach)
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid - half, mid + half)
        ax.set_ylim(-half, half)
        ax.axhline(-0.2 * plant.parameters["l"], color="0.6", lw=1, label="track")
    else:
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    if target is not None:
        _, goal, _ = _geometry(plant, np.asarray(target, dtype=float))
        ax.plot(*goal, "x", color="C3", ms=9, mew=2, label="target")
    (line,) = ax.plot([], [], "o-", lw=3, color="C0", label="pole" if plant.name == "cart_pole" else "links")
    (body,) = ax.plot([], [], "-", lw=2, color="0.2", label="cart" if plant.name == "cart_pole" else None)
    (trace,) = ax.plot([], [], "-", lw=0.8, color="C1", label="tip's path")
    wheel_r = 0.25 * reach / 1.6 if plant.name == "reaction_wheel_pendulum" else 0.0
    circle = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 40)), np.sin(np.linspace(0, 2 * np.pi, 40))])
    (wheel,) = ax.plot([], [], "-", lw=1.2, color="0.3")
    (spoke,) = ax.plot([], [], "-", lw=1.5, color="C3")
    ax.legend(fontsize=6, loc="lower right")
    txt = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=8, va="top")
    fig.tight_layout()
    tips = []

    def draw(k):
        links, tip, wheel_angle = _geometry(plant, run.x[k])
        line.set_data(links[0][:, 0], links[0][:, 1])
        if len(links) > 1:
            body.set_data(links[1][:, 0], links[1][:, 1])
        tips.append(tip)
        tr = np.array(tips)
        trace.set_data(tr[:, 0], tr[:, 1])
        if wheel_r and wheel_angle is not None:   # the reaction wheel, a spoke turning with θr
            rim = tip + wheel_r * circle
            wheel.set_data(rim[:, 0], rim[:, 1])
            end = tip + wheel_r * np.array([np.cos(wheel_angle), np.sin(wheel_angle)])
            spoke.set_data([tip[0], end[0]], [tip[1], end[1]])
        txt.set_text(f"t = {run.t[k]:.2f} s")
        return line, body, trace, wheel, spoke, txt

    anim = FuncAnimation(fig, draw, frames=frames, blit=True)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "a.gif"
        anim.save(f, writer=PillowWriter(fps=fps))
        data = f.read_bytes()
    plt.close(fig)
    return atomic_write_bytes(path, data)


def excitation_figure(path, scenario, result, on, off):
    """An MPC-with-excitation run: output and set point, input with its bounds (with and
    without excitation, the same noise), and the true V_app of each re-identified model
    against 1/γ."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.2), sharex=True)
    warm = scenario.operation.warmup
    t = np.arange(on.y.size) - warm
    ax = axes[0]
    ax.plot(t, off.y, lw=0.7, color="C7", label="output, no excitation")
    ax.plot(t, on.y, lw=0.8, color="C0", label="output, with excitation")
    ax.plot(t, on.r, "k--", lw=0.8, label="set point")
    ax.set_ylabel("y")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1]
    ax.plot(t, off.u, lw=0.7, color="C7", label="input, no excitation")
    ax.plot(t, on.u, lw=0.8, color="C1", label="input, with excitation")
    for b in scenario.mpc.u_bounds:
        if np.isfinite(b):
            ax.axhline(b, color="k", ls=":", lw=0.8)
    ax.plot([], [], "k:", lw=0.8, label="input bounds")
    ax.set_ylabel("u")
    ax.legend(fontsize=7, loc="upper right")
    return _finish_excitation(fig, axes, path, scenario, result, on, off)


def _finish_excitation(fig, axes, path, scenario, result, on, off):
    """The last panel of an excitation figure (the true V_app of each re-identified model
    against 1/γ), the warm-up's end marked, the title with the tracking costs; saved."""
    ax = axes[-1]
    for run, color, label in ((off, "C7", "no excitation"), (on, "C0", "with excitation")):
        pts = [(e["k"], e["v_app"]) for e in run.estimates if "v_app" in e]
        if pts:
            ax.semilogy(*zip(*pts, strict=True), "o-", color=color, label=f"V_app(θ̂), {label}")
    ax.axhline(1.0 / scenario.application.gamma, color="C3", lw=1, label="1/γ (good enough below)")
    ax.set_ylabel("true V_app of the re-identified model", fontsize=7)
    ax.set_xlabel("samples since the operation started (the warm-up before 0)")
    ax.legend(fontsize=7, loc="upper right")
    for a in axes:
        a.axvline(0, color="0.6", lw=0.8)
    ex = result["excitation"]
    fig.suptitle(f"{scenario.name}: tracking cost {ex['tracking_cost']:.3g} with excitation, "
                 f"{ex['tracking_cost_without']:.3g} without", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plant_excitation_figure(path, scenario, result, on, off):
    """A nonlinear plant's MPC with excitation: each state's deviation from the target and the
    input (with and without excitation, the same noise), and the true V_app of each
    re-identified model against 1/γ."""
    plt = pyplot()
    plant = scenario.build_plant()
    n, m = plant.n, plant.m
    target = np.asarray(scenario.task.target or scenario.task.x0, float)
    warm = scenario.operation.warmup
    fig, axes = plt.subplots(n + m + 1, 1, figsize=(7.5, 1.6 * (n + m + 1) + 0.6), sharex=True)
    t = np.arange(on.u.shape[0]) - warm
    for i in range(n):
        ax = axes[i]
        for run, color, label in ((off, "C7", "no excitation"), (on, "C0", "with excitation")):
            e = run.x[:-1, i] - target[i]
            if i in tuple(scenario.mpc.settings.wrap):
                e = wrap_angle(e)
            ax.plot(t, e, lw=0.7, color=color, label=label)
        ax.set_ylabel(f"{plant.states[i]} − target", fontsize=7)
    axes[0].legend(fontsize=7, loc="upper right")
    for j in range(m):
        ax = axes[n + j]
        ax.plot(t, off.u[:, j], lw=0.7, color="C7")
        ax.plot(t, on.u[:, j], lw=0.7, color="C1")
        ax.set_ylabel(plant.inputs[j], fontsize=7)
    return _finish_excitation(fig, axes, path, scenario, result, on, off)
