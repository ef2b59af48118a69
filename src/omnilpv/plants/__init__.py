"""Plants other than the design model: the robot in the MuJoCo physics engine.

:class:`Mechanics` says what Table 1 does not (wheels, rollers, ground, timestep);
:func:`robot_mjcf` writes the MJCF; :class:`MujocoPlant` steps it under held voltages;
:func:`simulate_mujoco` runs the sampled-data loop on it; :mod:`omnilpv.plants.excite`
logs it (or the model) under a multisine for identification.
"""

from .mjcf import Mechanics, robot_mjcf
from .mujoco_plant import MujocoPlant, simulate_mujoco

__all__ = ["Mechanics", "robot_mjcf", "MujocoPlant", "simulate_mujoco"]
