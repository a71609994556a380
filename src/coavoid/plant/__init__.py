"""Plants other than coavoid's own integrator: MuJoCo (the independent physics check).

:func:`~coavoid.plant.mujoco_model.compose` builds one MuJoCo model of a cell and
:func:`~coavoid.plant.mujoco_sim.simulate_mujoco` runs a controller on it.
"""
