"""Plants other than the design model: the robot in the MuJoCo physics engine."""
