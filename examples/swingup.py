"""Swing up the reaction wheel pendulum with the successive-linearization MPC.

Run: python examples/swingup.py
"""

import numpy as np

import idmpc

plant = idmpc.get_plant("reaction_wheel_pendulum")
settings = idmpc.NMPCSettings(Ts=0.02, horizon=40, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                        target=[np.pi, 0.0, 0.0, 0.0], wrap=(0,))
mpc = idmpc.make_controller(plant, settings)   # the compiled engine where it applies
run = idmpc.simulate_mpc(plant, mpc, np.zeros(4), steps=150)
err = abs((run.x[-1, 0] - np.pi + np.pi) % (2 * np.pi) - np.pi)
print(f"[{mpc.engine}] after {run.t[-1]:.1f} s: |θp − π| = {err:.2e} rad; "
      f"step {run.step_ms()['median']:.3f} ms median; max |u| = {np.max(np.abs(run.u)):.2f} A")
