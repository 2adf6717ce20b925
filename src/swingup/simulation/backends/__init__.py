"""Plants on other physics engines (optional extras): :mod:`swingup.simulation.backends.mujoco`."""
