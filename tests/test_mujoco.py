"""The robot in MuJoCo: built right (mass, inertia, wheel signs, rolling) and a plant the loop can drive.

Oracles are physics: Table 1's M and J against MuJoCo's own composition of the bodies; the
direction in which one wheel pushes against the column of B (docs/theory/identification.md, "The MJCF");
steady speeds against the force balance of motors with back-EMF and bearing friction.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.plants.mjcf import Mechanics, joint_friction, robot_mjcf, roller_geometry
from omnilpv.plants.mujoco_plant import MujocoPlant
from omnilpv.robot.model import input_matrix


def composed_mass_and_vertical_inertia(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float]:
    """Total mass and inertia about the vertical through the chassis origin, from MuJoCo's body frames."""
    mujoco.mj_forward(model, data)
    centre = data.xpos[1]
    total_j = 0.0
    for b in range(1, model.nbody):
        rot = data.ximat[b].reshape(3, 3)
        inertia = rot @ np.diag(model.body_inertia[b]) @ rot.T
        dx, dy = data.xipos[b][:2] - centre[:2]
        total_j += inertia[2, 2] + model.body_mass[b] * (dx * dx + dy * dy)
    return float(model.body_subtreemass[1]), total_j


@pytest.mark.parametrize(
    "mech",
    [Mechanics(), Mechanics(roller_count=32, wheel_mass=0.08), Mechanics(roller_shape="capsule", roller_mass=0.004)],
)
def test_total_mass_and_vertical_inertia_are_table_1(paper_params, mech):
    model = mujoco.MjModel.from_xml_string(robot_mjcf(paper_params, mech))
    data = mujoco.MjData(model)
    for angle in (0.0, 0.37):  # wheels turned: the inertia must not depend on the wheels' angles
        data.qpos[:] = model.qpos0
        data.qpos[model.jnt_qposadr[1:5]] = angle  # the four wheel hinges follow the free joint
        mass, inertia = composed_mass_and_vertical_inertia(model, data)
        assert mass == pytest.approx(paper_params.M, rel=1e-9)
        assert inertia == pytest.approx(paper_params.J, rel=1e-3)


def test_wheels_are_the_four_wheels_of_the_model_hinges_and_rollers(paper_params):
    model = mujoco.MjModel.from_xml_string(robot_mjcf(paper_params, Mechanics()))
    assert model.nu == 4 and model.nv == 6 + 4 * (1 + 16)
    assert np.allclose(model.actuator_gear[:, 0], paper_params.l)
    assert np.allclose(model.actuator_ctrlrange, [[-12.0, 12.0]] * 4)


def settled_robot(params: omnilpv.RobotParams, mech: Mechanics, theta: float = 0.0) -> MujocoPlant:
    plant = MujocoPlant(params, mechanics=mech)
    plant.reset(np.array([0.0, 0.0, 0.0, 0.0, theta, 0.0]))
    return plant


@pytest.mark.parametrize("theta", [0.0, 0.7])
@pytest.mark.parametrize("wheel", range(4))
def test_one_volt_on_one_wheel_pushes_along_that_column_of_B(paper_params, co, wheel, theta):
    plant = settled_robot(paper_params, Mechanics(bearing_friction=False), theta)
    u = np.zeros(4)
    u[wheel] = 1.0
    q0 = plant.state()
    plant.hold(u, 0.02)
    q1 = plant.state()
    dv = np.array([q1[1] - q0[1], q1[3] - q0[3]])
    column = input_matrix(theta, co)[:, wheel]
    angle = math.acos(np.dot(dv, column[:2]) / (np.linalg.norm(dv) * np.linalg.norm(column[:2])))
    assert angle < math.radians(5.0)
    assert q1[5] - q0[5] > 0.0  # every wheel spins the robot counter-clockwise (+b3)


def motor_damping(params: omnilpv.RobotParams) -> float:
    """Force per speed of one shorted motor at the rim: l^2 Kt^2 / (r^2 R) [N s/m]."""
    return params.l**2 * params.Kt**2 / (params.r**2 * params.R)


def test_rollers_roll_freely_across_a_wheel_and_motors_brake_along_it(paper_params):
    # Shorted motors (u = 0), no bearing friction, the chassis pushed along body x: wheels 1
    # and 3 see the push along their drive direction and brake it by back-EMF; wheels 0 and 2
    # see it along their axes and must roll on their rollers, resisting (almost) nothing. Stuck
    # rollers would skid there with friction mu N (about 5 N each).
    plant = settled_robot(paper_params, Mechanics(bearing_friction=False))
    force = 2.0
    plant.data.xfrc_applied[plant.chassis, 0] = force
    plant.hold(np.zeros(4), 1.5)
    samples: list[np.ndarray] = []
    plant.hold(np.zeros(4), 0.2, monitor=lambda: samples.append(plant.wheel_contact_forces()))
    along = np.mean(samples, axis=0)[:, 0]
    assert abs(along[0]) + abs(along[2]) < 0.02 * (abs(along[1]) + abs(along[3]))
    assert along[1] + along[3] == pytest.approx(-force, rel=0.02)  # steady: the ground balances the push
    # the motors' share: l^2 Kt^2 / (r^2 R) v per driving wheel; what is left is the rim's rolling
    # resistance (roller transitions), a physical effect the model does not have: under 20 %
    v = plant.state()[1]
    assert 2.0 * motor_damping(paper_params) * v == pytest.approx(force, rel=0.2)


def steady(plant: MujocoPlant, u: np.ndarray, settle: float = 2.0, average: float = 0.5) -> np.ndarray:
    plant.hold(u, settle)
    samples = []
    for _ in range(10):
        plant.hold(u, average / 10)
        samples.append(plant.state())
    return np.mean(samples, axis=0)


def test_steady_translation_matches_motor_and_bearing_force_balance(paper_params, co):
    # u1 = -u3 drives along body x: 2 b u - (2 l^2 Kt^2/(r^2 R) + Bv) v - Cv = 0 per unit mass,
    # the model's own steady state -(b (u3 - u1) + K11) / A11 since the bearings carry Bv and Cv.
    # Within the 5 %: the rim's rolling resistance (about 0.3 N, measured from the contact
    # forces) is the remainder, which the model does not have.
    plant = settled_robot(paper_params, Mechanics())
    q = steady(plant, np.array([0.0, -6.0, 0.0, 6.0]))
    assert q[1] == pytest.approx(-(co.b * 12.0 + co.K11) / co.A11, rel=0.05)
    assert abs(q[3]) < 0.02 and abs(q[5]) < 0.05


def test_steady_spin_matches_wheel_level_friction(paper_params):
    # spin: 4 d l Kt u / (r R) = (4 d^2 l^2 Kt^2 / (r^2 R) + d^2 (Bv + Bvn)) w + d (Cv + Cvn)
    p = paper_params
    plant = settled_robot(p, Mechanics())
    u = 4.0
    q = steady(plant, np.full(4, u))
    drive = 4.0 * p.d * p.l * p.Kt * u / (p.r * p.R) - p.d * (p.Cv + p.Cvn)
    expected = drive / (4.0 * p.d**2 * motor_damping(p) + p.d**2 * (p.Bv + p.Bvn))
    assert q[5] == pytest.approx(expected, rel=0.05)  # the rim's rolling resistance, as above
    damping, frictionloss = joint_friction(p)  # and those are what the hinges carry
    assert 2 * damping[1] / p.r**2 == pytest.approx(p.Bv) and 2 * frictionloss[0] / p.r == pytest.approx(p.Cvn)


def test_no_hopping_and_small_height_ripple_in_steady_motion(paper_params):
    plant = settled_robot(paper_params, Mechanics())
    u = np.array([3.0, -6.0, -3.0, 6.0])
    plant.hold(u, 1.0)
    touching, heights = [], []

    def monitor() -> None:
        touching.append(plant.wheels_in_contact())
        heights.append(plant.chassis_height())

    plant.hold(u, 0.5, monitor=monitor)
    assert np.all(touching)
    assert np.ptp(heights) < 0.5e-3


def test_capsule_rollers_make_a_polygon_rim(paper_params):
    ripple = {}
    for shape in ("ellipsoid", "capsule"):
        plant = settled_robot(paper_params, Mechanics(roller_shape=shape, bearing_friction=False))
        heights: list[float] = []
        plant.hold(np.array([0.0, -6.0, 0.0, 6.0]), 1.0)
        plant.hold(
            np.array([0.0, -6.0, 0.0, 6.0]),
            0.3,
            monitor=lambda heights=heights, plant=plant: heights.append(plant.chassis_height()),
        )
        ripple[shape] = np.ptp(heights)
    assert ripple["capsule"] > 5.0 * ripple["ellipsoid"]


def test_ellipsoid_rollers_osculate_the_rim(paper_params):
    g = roller_geometry(paper_params, Mechanics())
    # the profile's curvature radius a^2 / rho at the contact equals the rim's, r
    assert g.half_length**2 / g.radius == pytest.approx(paper_params.r)
    assert g.centre_distance + g.radius == pytest.approx(paper_params.r)


@pytest.mark.parametrize(
    "bad, field",
    [
        (dict(roller_count=12), "roller_count"),
        (dict(roller_count=17), "roller_count"),
        (dict(wheel_mass=0.6), "robot.mechanics"),
        (dict(roller_radius=0.0005), "roller_count"),
        (dict(roller_radius=0.012), "roller_radius"),
        (dict(timestep=0.002, contact_timeconst=0.003), "contact_timeconst"),
        (dict(roller_shape="cylinder"), "roller_shape"),
        (dict(ground_friction=-1), "ground_friction"),
    ],
)
def test_mechanics_that_cannot_be_built_name_the_field(paper_params, bad, field):
    with pytest.raises(ConfigError, match=field):
        robot_mjcf(paper_params, Mechanics(**bad))


def test_mechanics_table_refuses_unknown_keys():
    with pytest.raises(ConfigError, match="unknown key"):
        Mechanics.from_mapping({"roller_cnt": 16})
    assert Mechanics.from_mapping({"roller_count": 24}).roller_count == 24


def test_state_round_trips_through_the_free_joint(paper_params):
    plant = MujocoPlant(paper_params)
    q0 = np.array([0.4, 0.3, -0.2, -0.1, 3.5, 0.2])
    plant.reset(q0)
    q = plant.state()
    assert np.allclose(q, q0, atol=1e-9)  # heading beyond pi stays unwrapped


def test_short_closed_loop_on_mujoco_converges(paper_design, paper_params):
    plant = MujocoPlant(paper_params)
    result = omnilpv.simulate(paper_design, plant=plant, duration=4.0)
    errors = np.hypot(result.desired[:, 0] - result.q[:, 0], result.desired[:, 1] - result.q[:, 2])
    assert errors[0] == pytest.approx(2.0)  # starts 2 m off the circle (the paper's q(0) = 0)
    assert errors[-1] < 0.05
    assert result.engine == "mujoco" and result.metrics["mujoco_steps_per_second"] > 0


@pytest.mark.slow
def test_paper_design_tracks_the_section_5_circle_on_mujoco(paper_design, paper_params):
    result = omnilpv.simulate(paper_design, plant=MujocoPlant(paper_params), duration=20.0)
    assert result.metrics["final_position_error_m"] <= 0.02
    assert result.metrics["final_heading_error_rad"] <= 0.01


def test_noisy_measurements_still_converge_and_frames_are_recorded(paper_design, paper_params):
    plant = MujocoPlant(paper_params)
    frames: list[np.ndarray] = []
    plant.record_frames(frames, 0.5)
    result = omnilpv.simulate(
        paper_design,
        plant=plant,
        duration=3.0,
        noise_std=np.array([0.002, 0.01, 0.002, 0.01, 0.005, 0.02]),
        seed=1,
    )
    errors = np.hypot(result.desired[:, 0] - result.q[:, 0], result.desired[:, 1] - result.q[:, 2])
    assert errors[-1] < 0.25 * errors[0]
    assert len(frames) == 7 and frames[0].shape == (plant.model.nq,)
    plant.record_frames(None)
    with pytest.raises(ConfigError, match="noise_std"):
        omnilpv.simulate(paper_design, plant=plant, duration=0.01, noise_std=np.array([-1.0] * 6))


def test_render_gif_writes_frames_or_says_why(paper_params, tmp_path):
    from omnilpv.plants.render import render_gif

    plant = MujocoPlant(paper_params)
    plant.reset()
    frames = [plant.data.qpos.copy(), plant.data.qpos.copy()]
    path, reason = render_gif(plant, frames, tmp_path / "robot.gif", width=64, height=48)
    if path is None:  # a machine without EGL or OSMesa: one line, naming the backend
        assert "OpenGL" in reason and "\n" not in reason
    else:
        assert path.read_bytes()[:6] in (b"GIF89a", b"GIF87a") and reason == ""


def test_simulate_takes_the_mujoco_plant_and_runs_the_same_loop(paper_design, paper_params):
    """``omnilpv.simulate(..., plant=MujocoPlant(...))`` is the plant's own loop (MuJoCo is deterministic); the
    deprecated ``simulate_mujoco`` warns and forwards to it."""
    from omnilpv.plants import simulate_mujoco

    q0 = np.array([0.05, 0.0, -0.05, 0.0, 0.02, 0.0])
    direct = MujocoPlant(paper_params).closed_loop(
        paper_design, omnilpv.Circle(), duration=0.3, rate=1000.0, initial_state=q0
    )
    with pytest.warns(DeprecationWarning, match="simulate_mujoco is deprecated"):
        alias = simulate_mujoco(paper_design, plant=MujocoPlant(paper_params), duration=0.3, initial_state=q0)
    np.testing.assert_array_equal(alias.q, direct.q)
    through = omnilpv.simulate(paper_design, duration=0.3, initial_state=q0, plant=MujocoPlant(paper_params))
    assert through.engine == "mujoco"
    np.testing.assert_array_equal(through.q, direct.q)
    np.testing.assert_array_equal(through.u, direct.u)
    model = omnilpv.simulate(paper_design, duration=0.3, initial_state=q0)
    assert not np.array_equal(through.q, model.q)  # a different plant, not the model again
    with pytest.raises(ConfigError, match="substeps"):
        omnilpv.simulate(paper_design, duration=0.3, plant=MujocoPlant(paper_params), substeps=2)
    with pytest.raises(ConfigError, match="closed_loop"):
        omnilpv.simulate(paper_design, duration=0.3, plant="mujoco")


def test_a_run_whose_sample_count_overflows_is_refused_by_name(paper_design, paper_params):
    with pytest.raises(ConfigError, match="duration \\* rate"):
        omnilpv.simulate(paper_design, plant=MujocoPlant(paper_params), duration=1e308, rate=1e308)


# ---- wheel faults in the MuJoCo motors -------------------------------------------------------------------------


def _actuator_forces(plant: MujocoPlant, u: np.ndarray) -> np.ndarray:
    """The four motors' actuator forces [N m at the motor] now, under the voltages ``u``."""
    plant.data.ctrl[:] = u
    mujoco.mj_forward(plant.model, plant.data)
    return plant.data.actuator_force.copy()


@pytest.fixture
def rolling_plant(paper_params):
    """The settled robot moving diagonally and turning: every wheel spins (w_j != 0)."""
    plant = MujocoPlant(paper_params)
    plant.reset(np.array([0.0, 0.3, 0.0, -0.2, 0.4, 0.5]))
    return plant


def test_a_lost_motor_gives_no_torque_and_no_braking_at_any_voltage(paper_params, rolling_plant):
    from omnilpv.robot.wheel_faults import WheelFault

    plant, p = rolling_plant, paper_params
    speed = plant.data.qvel[plant.wheel_dofs]
    assert np.all(np.abs(speed) > 1.0)  # rad/s: the wheels turn
    healthy = _actuator_forces(plant, np.zeros(4))
    # 0 V applied is not a lost wheel: the shorted motor brakes, -Kt^2/R times its speed l w
    # (the MJCF's numbers carry 10 significant digits)
    np.testing.assert_allclose(healthy, -(p.Kt**2) / p.R * p.l * speed, rtol=1e-8)
    plant.set_faults([WheelFault(2, "lost")])
    for u in (np.zeros(4), np.full(4, 9.0), np.array([3.0, -12.0, 12.0, 1.0])):
        forces = _actuator_forces(plant, u)
        assert forces[2] == 0.0
        expected = p.Kt / p.R * (u - p.Kt * p.l * speed)  # the healthy motors' armature equation
        np.testing.assert_allclose(np.delete(forces, 2), np.delete(expected, 2), rtol=1e-8)
    plant.set_faults(None)  # healthy again
    np.testing.assert_allclose(_actuator_forces(plant, np.zeros(4)), healthy, rtol=1e-12)


@pytest.mark.parametrize("kind, gamma", [("effectiveness", 0.5), ("reversed", -1.0)])
def test_effectiveness_scales_the_current_and_reversal_flips_the_voltage(paper_params, rolling_plant, kind, gamma):
    """The current (u - Kt w_m)/R scales by |gamma| (partial open circuit), its direction by sign(gamma):
    gamma = 0.5 halves the torque at the same voltage and speed; reversed leads flip the voltage's
    share and keep the braking."""
    from omnilpv.robot.wheel_faults import WheelFault

    plant, p = rolling_plant, paper_params
    u = np.array([5.0, -3.0, 7.0, 2.0])
    speed = plant.data.qvel[plant.wheel_dofs]
    healthy = _actuator_forces(plant, u)
    plant.set_faults([WheelFault(1, kind, gamma=gamma)])
    faulty = _actuator_forces(plant, u)
    if kind == "effectiveness":
        assert faulty[1] == pytest.approx(0.5 * healthy[1], rel=1e-12)
    else:
        assert faulty[1] - healthy[1] == pytest.approx(-2.0 * p.Kt / p.R * u[1], rel=1e-8)
        assert faulty[1] + healthy[1] == pytest.approx(-2.0 * p.Kt**2 / p.R * p.l * speed[1], rel=1e-8)
    np.testing.assert_array_equal(np.delete(faulty, 1), np.delete(healthy, 1))


def test_a_stuck_motor_holds_its_voltage_whatever_the_command(rolling_plant):
    from omnilpv.robot.wheel_faults import WheelFault

    plant = rolling_plant
    at_4v = _actuator_forces(plant, np.array([0.0, 0.0, 0.0, 4.0]))[3]
    plant.set_faults([WheelFault(3, "stuck", voltage=4.0)])
    for command in (-12.0, 0.0, 11.0):
        assert _actuator_forces(plant, np.array([0.0, 0.0, 0.0, command]))[3] == pytest.approx(at_4v, rel=1e-12)


def test_a_ramping_fault_develops_linearly_and_holds_at_its_end(rolling_plant):
    from omnilpv.robot.wheel_faults import WheelFault

    plant = rolling_plant
    u = np.full(4, 6.0)
    healthy = _actuator_forces(plant, u)[0]
    plant.set_faults([WheelFault(0, "effectiveness", gamma=0.2, time=1.0, ramp=2.0)], duration=5.0)
    for t, share in ((0.5, 1.0), (2.0, 0.6), (3.0, 0.2), (4.5, 0.2)):  # 1 + level (gamma - 1)
        plant.apply_faults(t)
        assert _actuator_forces(plant, u)[0] == pytest.approx(share * healthy, rel=1e-12)


def test_simulate_passes_faults_to_the_mujoco_plant(paper_design, paper_params):
    """``simulate(..., plant=MujocoPlant(...), faults=...)`` is the MuJoCo loop with the faulty motor; the
    lost wheel's motor gives no torque at any sample although the controller commands it; the same
    plant runs healthy again afterwards."""
    from omnilpv.robot.wheel_faults import WheelFault

    q0 = np.array([0.05, 0.0, -0.05, 0.0, 0.02, 0.0])
    plant = MujocoPlant(paper_params)
    forces: list[float] = []
    original_hold = plant.hold
    plant.hold = lambda u, d, monitor=None: original_hold(u, d, lambda: forces.append(plant.data.actuator_force[0]))
    faults = [WheelFault(0, "lost", time=0.1)]
    through = omnilpv.simulate(paper_design, duration=0.3, initial_state=q0, plant=plant, faults=faults)
    n_before = int(round(0.1 / plant.timestep))
    assert np.all(np.array(forces[n_before + 1 :]) == 0.0) and np.any(np.array(forces[:n_before]) != 0.0)
    assert np.max(np.abs(through.u[100:, 0])) > 0.1  # commanded, not delivered
    del plant.hold
    direct = omnilpv.simulate(
        paper_design, plant=MujocoPlant(paper_params), duration=0.3, initial_state=q0, faults=faults
    )
    np.testing.assert_array_equal(through.q, direct.q)
    healthy_again = omnilpv.simulate(paper_design, duration=0.3, initial_state=q0, plant=plant)
    fresh = omnilpv.simulate(paper_design, plant=MujocoPlant(paper_params), duration=0.3, initial_state=q0)
    np.testing.assert_array_equal(healthy_again.q, fresh.q)
    assert not np.array_equal(through.q, fresh.q)
    with pytest.raises(ConfigError, match="outside the run"):
        omnilpv.simulate(paper_design, duration=0.3, plant=plant, faults=[WheelFault(0, "lost", time=0.5)])
    with pytest.raises(ConfigError, match="beyond the saturation"):
        omnilpv.simulate(paper_design, plant=plant, duration=0.3, faults=[WheelFault(1, "stuck", voltage=13.0)])
