"""Plants on other physics engines (optional extras): :mod:`swingup.plants.mujoco_plant`."""
