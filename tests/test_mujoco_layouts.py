"""The MuJoCo robot for any wheel list: omni wheels along their drive directions, mecanum wheels with tilted
rollers, built from the robot's own wheels.

Oracles are physics and the general model (:func:`omnilpv.robot.dynamics`, docs/theory/wheel-layouts.md):
the body's mass and vertical inertia against ``M`` and ``J``; the first push of one wheel against its column
``g_j`` of the rim matrix; the wheels' turning against the non-slip rim speeds ``G^T nu``; a mecanum base
driven sideways against the model's steady speed. MuJoCo's robot has no bearing friction here, so the model's
friction terms are zero; the remainder is the rim's rolling resistance, as on the paper's ring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo robot needs the mujoco extra")

from test_base_model import BASES, BODY  # noqa: E402
from test_mujoco import composed_mass_and_vertical_inertia  # noqa: E402

from omnilpv.errors import ConfigError  # noqa: E402
from omnilpv.plants.mjcf import Mechanics, robot_mjcf  # noqa: E402
from omnilpv.plants.mujoco_plant import MujocoPlant  # noqa: E402
from omnilpv.robot import RobotParams  # noqa: E402
from omnilpv.robot.dynamics import dynamics, wheel_coefficients  # noqa: E402

FRICTIONLESS = {**BODY, **{k: 0.0 for k in ("Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")}}
#: Mecanum rollers: 32 of 0.2 r in one row (tilted ellipsoids are more curved along the rim than the rim itself,
#: so more and larger rollers keep the rim round: 0.19 % ripple, against 0.9 % with 16 of the omni sizing).
MECANUM_MECHANICS = Mechanics(bearing_friction=False, roller_count=32, roller_radius=0.2 * BODY["r"])


def base(name: str) -> RobotParams:
    return RobotParams.from_mapping({**FRICTIONLESS, **BASES[name], "structure": "rigid"})


def mechanics(name: str) -> Mechanics:
    return MECANUM_MECHANICS if name == "mecanum" else Mechanics(bearing_friction=False)


def body_twist(q: np.ndarray) -> np.ndarray:
    c, s = math.cos(q[4]), math.sin(q[4])
    return np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])


@pytest.mark.parametrize("name", ["three", "robocup", "mecanum"])
def test_mass_and_vertical_inertia_are_the_robots(name):
    params = base(name)
    model = mujoco.MjModel.from_xml_string(robot_mjcf(params, mechanics(name)))
    data = mujoco.MjData(model)
    mass, inertia = composed_mass_and_vertical_inertia(model, data)
    assert mass == pytest.approx(params.M, rel=1e-9)
    assert inertia == pytest.approx(params.J, rel=1e-3)
    assert model.nu == params.n_wheels


@pytest.mark.parametrize(("name", "wheel"), [("three", 0), ("three", 2), ("robocup", 1), ("mecanum", 0)])
def test_one_volt_on_one_wheel_pushes_along_its_column_of_the_rim_matrix(name, wheel):
    """From rest, 1 V on one wheel: the body's first velocity points where the wheel's generalized force
    ``k_u g_j`` drives it through the inertia the wheels add when they turn as the body moves, ``diag(M, M, J) +
    sum_k (I_k / r^2) g_k g_k^T`` (``I_k`` the wheel's inertia about its axle, from MuJoCo's joint-space inertia;
    the model leaves it out). Back-EMF and friction are zero at rest."""
    params = base(name)
    plant = MujocoPlant(params, mechanics=mechanics(name))
    plant.reset()
    mass_matrix = np.zeros((plant.model.nv, plant.model.nv))
    try:
        mujoco.mj_fullM(plant.model, plant.data, mass_matrix)  # MuJoCo 4
    except TypeError:
        mujoco.mj_fullM(plant.model, mass_matrix, plant.data.qM)  # MuJoCo 3
    spin = mass_matrix[plant.wheel_dofs, plant.wheel_dofs]
    G = params.wheels.G
    inertia = np.diag([params.M, params.M, params.J]) + (G * spin) @ G.T / params.r**2
    u = np.zeros(params.n_wheels)
    u[wheel] = 1.0
    plant.hold(u, 0.01)
    measured = body_twist(plant.state())
    k_u, _ = wheel_coefficients(params, params.wheels)
    expected = np.linalg.solve(inertia, k_u[wheel] * G[:, wheel])
    # without the wheels' inertia, the model's own push: the same direction to within what they add
    model = dynamics(params, np.zeros(6), u)[[1, 3, 5]]  # at theta = 0 the body and world frames agree
    scale = np.array([1.0, 1.0, math.sqrt(params.J / params.M)])  # metres and radians on one footing

    def cosine(a, b):
        return float((a * scale) @ (b * scale)) / (np.linalg.norm(a * scale) * np.linalg.norm(b * scale))

    assert cosine(measured, expected) > 0.995  # measured: 0.9985 to 0.9998
    assert cosine(measured, model) > 0.98  # measured: 0.986 (mecanum) to 0.9994


@pytest.fixture(scope="module")
def sideways():
    """The mecanum base under the voltages whose steady state in the model is 1.5 m/s sideways (6 V a wheel)."""
    params = base("mecanum")
    k_u, k_e = wheel_coefficients(params, params.wheels)
    target = np.array([0.0, 1.5, 0.0])
    u = (k_e / k_u) * (target @ params.wheels.G)  # zero current at the target: the model's steady state
    assert np.allclose(dynamics(params, np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]), u)[[1, 3, 5]], 0.0, atol=1e-12)
    plant = MujocoPlant(params, mechanics=MECANUM_MECHANICS)
    plant.reset()
    plant.hold(u, 3.0)
    samples, angles = [], []
    for _ in range(10):
        plant.hold(u, 0.05)
        samples.append(body_twist(plant.state()))
        angles.append(plant.wheel_angles())
    return params, target, u, np.array(samples), np.array(angles)


def test_a_mecanum_base_driven_sideways_moves_sideways_at_the_models_speed(sideways):
    params, target, u, samples, _ = sideways
    assert np.max(np.abs(u)) == pytest.approx(5.98, abs=0.01)
    v = samples.mean(axis=0)
    assert v[1] == pytest.approx(target[1], rel=0.05)  # measured 1.8 % short: the rim's rolling resistance
    assert abs(v[0]) < 0.01 * target[1] and abs(v[2]) < 0.02  # no forward drift, no turn [rad/s]


def test_the_wheels_turn_at_the_non_slip_rim_speeds(sideways):
    """Encoders of a mecanum base: each wheel turns at ``g_j . nu / r`` (rollers free along their direction)."""
    params, _, _, samples, angles = sideways
    rates = np.diff(angles, axis=0) / 0.05
    expected = samples[1:] @ params.wheels.G / params.r
    assert np.allclose(rates.mean(axis=0), expected.mean(axis=0), rtol=0.03)


def test_a_base_of_its_own_cannot_have_bearing_friction_or_mixed_wheel_radii():
    with pytest.raises(ConfigError, match="robot.mechanics.bearing_friction"):
        robot_mjcf(base("three"), Mechanics())
    wheels = [dict(w) for w in BASES["mecanum"]["wheels"]]
    wheels[2]["r"] = 0.05
    mixed = RobotParams.from_mapping({**FRICTIONLESS, "wheels": wheels, "structure": "rigid"})
    with pytest.raises(ConfigError, match=r"robot.wheels\[2\].r"):
        robot_mjcf(mixed, Mechanics(bearing_friction=False))


@pytest.mark.slow  # three 20 s runs on MuJoCo, about 17 s each
@pytest.mark.parametrize("name", ["three_wheel", "robocup", "mecanum"])
def test_each_example_base_tracks_its_circle_on_mujoco_within_2_cm(name):
    """The example robots with their own designs on MuJoCo (no bearing friction: the model's friction along
    the body axes has no wheel-bearing equivalent; measured 17.2, 18.9 and 11.0 mm final)."""
    from pathlib import Path

    import omnilpv
    from omnilpv.studies.experiment import Experiment

    exp = Experiment.from_toml(Path(__file__).resolve().parents[1] / "examples" / f"{name}.toml")
    mech = MECANUM_MECHANICS if name == "mecanum" else Mechanics(bearing_friction=False)
    run = omnilpv.simulate(
        exp.make_design(), exp.trajectory, duration=20.0, rate=exp.rate, plant=MujocoPlant(exp.params, mechanics=mech)
    )
    assert run.engine == "mujoco" and run.metrics["final_position_error_m"] <= 0.02


def test_a_base_design_runs_on_its_mujoco_robot():
    """The loop of a three-wheel design closes on MuJoCo: 1 m from the circle at the start, much closer after 1.5 s."""
    from pathlib import Path

    import omnilpv
    from omnilpv.studies.experiment import Experiment

    exp = Experiment.from_toml(Path(__file__).resolve().parents[1] / "examples" / "three_wheel.toml")
    plant = MujocoPlant(exp.params, mechanics=Mechanics(bearing_friction=False))
    run = omnilpv.simulate(exp.make_design(), exp.trajectory, duration=1.5, rate=exp.rate, plant=plant)
    assert run.u.shape[1] == 3 and run.metrics["final_position_error_m"] < 0.1
