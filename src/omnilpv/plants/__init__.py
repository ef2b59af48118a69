"""Plants other than the design model: the robot in the MuJoCo physics engine.
:class:`Mechanics` says what Table 1 does not (wheels, rollers, ground, timestep);
:func:`robot_mjcf` writes the MJCF; :class:`MujocoPlant` steps it under held voltages;
:func:`simulate_mujoco` runs the sampled-data loop on it; :mod:`omnilpv.plants.excite`
logs it (or the model) under a multisine for identification.
"""

import os
import sys

from ..extras import require

require("mujoco", extra="mujoco", feature="the MuJoCo plant")

# MuJoCo chooses its OpenGL backend on first import: offscreen EGL on a headless Linux machine,
# unless the user chose (MUJOCO_GL) or MuJoCo is already loaded.
if (
    sys.platform.startswith("linux")
    and "MUJOCO_GL" not in os.environ
    and "mujoco" not in sys.modules
    and not os.environ.get("DISPLAY")
    and not os.environ.get("WAYLAND_DISPLAY")
):
    os.environ["MUJOCO_GL"] = "egl"

from .mjcf import Mechanics, robot_mjcf  # noqa: E402
from .mujoco_plant import MujocoPlant, simulate_mujoco  # noqa: E402

__all__ = ["Mechanics", "robot_mjcf", "MujocoPlant", "simulate_mujoco"]
