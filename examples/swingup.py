"""Swing up the reaction wheel pendulum with the successive-linearization MPC.

Run: python examples/swingup.py
"""

import numpy as np

from idmpc.nmpc import SLMPC, NMPCSettings
from idmpc.plants import reaction_wheel_pendulum
from idmpc.sim.nonlinear import simulate_mpc

plant = reaction_wheel_pendulum()
settings = NMPCSettings(Ts=0.02, horizon=40, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                        target=[np.pi, 0.0, 0.0, 0.0], wrap=(0,))
run = simulate_mpc(plant, SLMPC(plant, settings), np.zeros(4), steps=150)
err = abs((run.x[-1, 0] - np.pi + np.pi) % (2 * np.pi) - np.pi)
print(f"after {run.t[-1]:.1f} s: |θp − π| = {err:.2e} rad; step {run.step_ms()['median']:.3f} ms median; "
      f"max |u| = {np.max(np.abs(run.u)):.2f} A")
