"""Sensors on the MuJoCo robot, from its own physics: the wheel joints' angles and the chassis's rate, not the
model's; the filter on them closes the Section 5 loop.

The oracle for the encoders is rolling without slip, the kinematics every wheel obeys on the ground: the
joint angle advances at the rim speed ``g_j . nu / r`` of the robot's own twist.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import omnilpv  # noqa: E402
from omnilpv.errors import ConfigError  # noqa: E402
from omnilpv.estimation import ExtendedKalmanFilter, ProcessNoise, SensorSuite  # noqa: E402
from omnilpv.plants import MujocoPlant  # noqa: E402

CIRCLE = omnilpv.Circle(radius=2.0, period=20.0)


def test_the_wheel_angles_are_the_rolling_of_the_robot(paper_params):
    plant = MujocoPlant(paper_params)
    plant.reset(np.array([0.0, 0.3, 0.0, -0.2, 0.4, 0.5]))
    assert np.array_equal(plant.wheel_angles(), np.zeros(4))
    G, r = paper_params.wheels.G, paper_params.r
    expected = np.zeros(4)
    for _ in range(200):  # 0.2 s coasting, integrating the rim speeds of the chassis's own twist
        q = plant.state()
        c, s = np.cos(q[4]), np.sin(q[4])
        nu = np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])
        before = nu @ G / r
        plant.hold(np.zeros(4), 1e-3)
        q = plant.state()
        c, s = np.cos(q[4]), np.sin(q[4])
        nu = np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])
        expected += 0.5e-3 * (before + nu @ G / r)
    angles = plant.wheel_angles()
    assert np.all(np.abs(expected) > 0.01)
    # rollers slip a little on contact: the angles follow the rolling to a few percent
    assert np.allclose(angles, expected, rtol=0.05, atol=2e-3), (angles, expected)


def test_the_filter_on_mujoco_s_sensors_closes_the_section5_loop(paper_params):
    """Encoders, the MEMS gyro and a 50 Hz pose, measured on the MuJoCo robot. Its wheels slip under the
    saturated start (at 12 V a wheel turns up to 2.6 times its rolling), which the model does not know: the
    filter is told so (wheel slip 0.3 rad/sqrt(s)) and leans on the pose. After the saturated start the
    estimate stays within a centimetre of MuJoCo's own state; the loop ends within 2 cm of the full-state
    MuJoCo loop."""
    sensors = SensorSuite.realistic()
    plant = MujocoPlant(paper_params)
    design = omnilpv.design(paper_params)
    run = omnilpv.simulate(
        design,
        CIRCLE,
        plant=plant,
        duration=2.0,
        rate=500.0,
        sensors=sensors,
        estimator=ExtendedKalmanFilter(
            paper_params, sensors, structure="rigid", process_noise=ProcessNoise(wheel_slip=0.3)
        ),
    )
    assert run.engine == "mujoco" and run.q_hat is not None and run.q_hat.shape == run.q.shape
    gap = np.hypot(run.q_hat[:, 0] - run.q[:, 0], run.q_hat[:, 2] - run.q[:, 2])
    assert np.max(gap) < 5e-2 and np.max(gap[run.t > 1.0]) < 1e-2, (np.max(gap), np.max(gap[run.t > 1.0]))
    assert run.metrics["final_position_error_m"] < 1.0  # closing on the circle from its 2 m start


@pytest.mark.slow
def test_section5_on_mujoco_with_sensors_ends_within_2_cm(paper_params):
    """The whole Section 5 run (20 s) on the MuJoCo robot with realistic sensors and the filter: the final
    position error is at most 2 cm, as the full-state MuJoCo loop's."""
    sensors = SensorSuite.realistic()
    design = omnilpv.design(paper_params)
    ekf = ExtendedKalmanFilter(paper_params, sensors, structure="rigid", process_noise=ProcessNoise(wheel_slip=0.3))
    run = omnilpv.simulate(
        design, CIRCLE, plant=MujocoPlant(paper_params), duration=20.0, rate=500.0, sensors=sensors, estimator=ekf
    )
    assert run.metrics["final_position_error_m"] <= 2e-2, run.metrics["final_position_error_m"]


def test_sensors_on_a_plant_that_cannot_read_them_are_refused(paper_design):
    class Bare:
        def closed_loop(self, *a, **k):
            raise AssertionError("not reached")

    with pytest.raises(ConfigError, match="takes_sensors"):
        omnilpv.simulate(paper_design, plant=Bare(), sensors=SensorSuite.realistic())
