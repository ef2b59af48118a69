"""The robot in MuJoCo as a plant of the sampled-data closed loop: :class:`MujocoPlant` compiles the MJCF of
:mod:`omnilpv.plants.mjcf`, reads ``q = (x, vx, y, vy, theta, omega)`` from the chassis' free joint (heading
unwrapped) and holds four voltages over a controller sample while MuJoCo steps, so
``omnilpv.simulate(design, plant=MujocoPlant(...))`` runs the same controller, noise stream and delay as the
model; wheel faults act inside each wheel's motor actuator (docs/theory/fault-tolerance.md, "Faults in the
MuJoCo plant").
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import mujoco
import numpy as np

from ..control.controller import STATUS_OK, Controller
from ..control.design import Design
from ..errors import ConfigError, SimulationError
from ..io import write_text
from ..robot.angles import yaw_of
from ..robot.params import RobotParams
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import WheelFault, check_faults, wheel_terms
from ..sim.kernels import NoiseStream
from ..sim.metrics import tracking_metrics
from ..sim.sensing import Estimator, Sensors, read_estimate, sensing_pair
from ..sim.simulate import Result, simulate
from ..validate import number, state_vector
from .mjcf import Mechanics, robot_mjcf, wheel_layout

__all__ = ["MujocoPlant", "simulate_mujoco", "steps_per_sample", "SETTLE_S"]

#: Time the robot is left to settle on its rollers before a run [s].
SETTLE_S = 0.3


def steps_per_sample(timestep: float, period: float) -> int:
    """MuJoCo steps in one sample period; :class:`ConfigError` unless it is a whole number of them."""
    n = int(round(period / timestep))
    if n < 1 or abs(n * timestep - period) > 1e-9 * max(period, 1.0):
        raise ConfigError(
            f"sample period {period:g} s must be a whole number of MuJoCo steps of {timestep:g} s "
            "(robot.mechanics.timestep; or change the rate)"
        )
    return n


class MujocoPlant:
    """The robot of ``params`` built in MuJoCo with ``mechanics``.

    Parameters
    ----------
    params
        Table 1 parameters (motors, geometry, mass, inertia, bearing friction).
    mechanics
        What Table 1 does not give (:class:`Mechanics`); the defaults keep ``M`` and ``J``.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    xml : str
        The MJCF (:meth:`write_xml` saves it as ``robot.xml``).
    """

    #: It measures its own sensors: the wheel joints' angles and the chassis's rate, from the physics.
    takes_sensors = True

    def __init__(self, params: RobotParams | None = None, *, mechanics: Mechanics | None = None) -> None:
        self.params = RobotParams.paper() if params is None else params
        self.mechanics = Mechanics() if mechanics is None else mechanics
        if not isinstance(self.params, RobotParams):
            raise ConfigError(f"params must be a RobotParams, got {type(self.params).__name__}")
        if not isinstance(self.mechanics, Mechanics):
            raise ConfigError(f"mechanics must be a Mechanics, got {type(self.mechanics).__name__}")
        self.xml = robot_mjcf(self.params, self.mechanics)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.timestep = float(self.model.opt.timestep)
        self.n_wheels = n_wheels = self.params.n_wheels
        self.chassis = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "chassis")
        self.wheel_dofs = np.array(
            [
                self.model.jnt_dofadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"wheel{j}")]
                for j in range(n_wheels)
            ]
        )
        self.wheel_qpos = np.array(
            [
                self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"wheel{j}")]
                for j in range(n_wheels)
            ]
        )
        self._wheel_zero = np.zeros(n_wheels)
        self.wheel_bodies = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"wheel{j}") for j in range(n_wheels)]
        )
        # settle once at rest; every reset starts from this pose moved to the requested state
        mujoco.mj_resetData(self.model, self.data)
        for _ in range(int(round(SETTLE_S / self.timestep))):
            mujoco.mj_step(self.model, self.data)
        self._settled_qpos = self.data.qpos.copy()
        self._theta = 0.0
        # the healthy motors' parameters, as compiled from the MJCF: faults scale these
        self._gain = self.model.actuator_gainprm[:, 0].copy()
        self._braking = self.model.actuator_biasprm[:, 2].copy()
        self.faults: tuple[WheelFault, ...] = ()
        self.steps = 0
        self.step_seconds = 0.0
        self.frames: list[np.ndarray] | None = None
        self.frame_period = 0.1
        self.progress: Callable[[float], None] | None = None

    def __repr__(self) -> str:
        m = self.mechanics
        return (
            f"MujocoPlant({m.roller_count} {m.roller_shape} rollers per wheel, timestep {m.timestep:g} s, "
            f"{self.model.nv} dofs)"
        )

    def closed_loop(
        self,
        design: Design,
        trajectory: Trajectory,
        *,
        duration: float,
        rate: float,
        initial_state: np.ndarray | None = None,
        initial_reference: np.ndarray | None = None,
        faults: Sequence[WheelFault] = (),
        noise_std: np.ndarray | None = None,
        seed: int = 0,
        delay: int = 0,
        sensors: Sensors | None = None,
        estimator: Estimator | None = None,
    ) -> Result:
        """The sampled controller on this robot: what ``omnilpv.simulate(..., plant=self)`` runs.

        The options come checked from :func:`omnilpv.simulate`. With ``sensors`` or ``estimator``, the sensors
        measure this robot's own state and wheel joint angles at each sample and the controller reads the
        estimate (``Result.q_hat``). Returns a :class:`~omnilpv.sim.Result`
        with ``engine = "mujoco"``; ``metrics`` also hold ``mujoco_steps_per_second`` and
        ``mujoco_real_time_factor``. :meth:`record_frames` and :attr:`progress` apply.
        """
        return _run_mujoco(
            self,
            design,
            trajectory,
            duration=duration,
            rate=rate,
            initial_state=initial_state,
            initial_reference=initial_reference,
            faults=faults,
            noise_std=noise_std,
            seed=seed,
            delay=delay,
            sensors=sensors,
            estimator=estimator,
        )

    def record_frames(self, frames: list[np.ndarray] | None, period: float = 0.1) -> None:
        """Append the whole ``qpos`` to ``frames`` every ``period`` seconds of the next runs (None: stop)."""
        self.frame_period = number("frame_period", period, minimum=0.0, exclusive=True, unit="s")
        self.frames = frames

    def set_faults(self, faults: Sequence[WheelFault] | WheelFault | None, *, duration: float | None = None) -> None:
        """Make these the robot's wheel faults (``None``: healthy) and apply their level at ``data.time``.

        Validated as everywhere (:func:`omnilpv.robot.wheel_faults.check_faults`: one per wheel, a
        stuck voltage within ``+-u_max``, the onset inside ``duration`` when given).
        """
        self.faults = check_faults(
            (faults,) if isinstance(faults, WheelFault) else faults,
            duration=duration,
            u_max=self.params.u_max,
            n_wheels=self.n_wheels,
        )
        self.apply_faults(float(self.data.time))

    def apply_faults(self, t: float) -> None:
        """Set the motors' actuator parameters to the faults' terms ``(g, m, s)`` at time ``t`` [s]."""
        g, m, s = wheel_terms(self.faults, t, n_wheels=self.n_wheels)
        self.model.actuator_gainprm[:, 0] = g * self._gain
        self.model.actuator_biasprm[:, 0] = s * self._gain
        self.model.actuator_biasprm[:, 2] = m * self._braking

    def write_xml(self, path: str | Path) -> Path:
        """Write the MJCF atomically (``python -m mujoco.viewer --mjcf robot.xml`` opens it)."""
        return write_text(path, self.xml)

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Place the settled robot at state ``q0`` (wheels spinning as for rolling without slip)."""
        q0 = np.zeros(6) if q0 is None else state_vector("initial_state", q0)
        x, vx, y, vy, theta, omega = q0
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._settled_qpos
        self.data.qpos[0], self.data.qpos[1] = x, y
        self.data.qpos[3:7] = [math.cos(theta / 2.0), 0.0, 0.0, math.sin(theta / 2.0)]
        self.data.qvel[0:3] = [vx, vy, 0.0]
        self.data.qvel[3:6] = [0.0, 0.0, omega]  # free joint: angular velocity in the body frame
        # rolling without slip: wheel j's rim speed over r (the paper's ring: its ground speed along its drive
        # direction; any base: g_j . nu, docs/theory/wheel-layouts.md)
        c, s = math.cos(theta), math.sin(theta)
        v_body = np.array([c * vx + s * vy, -s * vx + c * vy])
        if self.params.layout is None:
            _, drive = wheel_layout(self.params)
            self.data.qvel[self.wheel_dofs] = (drive @ v_body + self.params.d * omega) / self.params.r
        else:
            nu = np.array([v_body[0], v_body[1], omega])
            self.data.qvel[self.wheel_dofs] = nu @ self.params.wheels.G / self.params.r
        mujoco.mj_forward(self.model, self.data)
        self._theta = theta
        self._wheel_zero = self.data.qpos[self.wheel_qpos].copy()

    def wheel_angles(self) -> np.ndarray:
        """Each wheel joint's angle since :meth:`reset` [rad], from MuJoCo's own ``qpos`` (what encoders count;
        positive as the wheel drives the robot along its drive direction)."""
        return self.data.qpos[self.wheel_qpos] - self._wheel_zero

    def state(self) -> np.ndarray:
        """``q = (x, vx, y, vy, theta, omega)`` of the chassis (heading unwrapped)."""
        qpos, qvel = self.data.qpos, self.data.qvel
        w, x, y, z = qpos[3:7]
        yaw = yaw_of(x, y, z, w)
        self._theta += math.remainder(yaw - self._theta, 2.0 * math.pi)
        # world-z angular rate: the free joint's body-frame rate through the last row of R(quat)
        # (from qpos itself: xmat is a step old after mj_step)
        omega = (
            2.0 * (x * z - w * y) * qvel[3] + 2.0 * (y * z + w * x) * qvel[4] + (1.0 - 2.0 * (x * x + y * y)) * qvel[5]
        )
        return np.array([qpos[0], qvel[0], qpos[1], qvel[1], self._theta, omega])

    def hold(self, u: np.ndarray, duration: float, monitor: Callable[[], None] | None = None) -> None:
        """Apply the voltages ``u`` (clamped at ``+-u_max`` by the actuators) for ``duration`` seconds."""
        n = steps_per_sample(self.timestep, duration)
        self.data.ctrl[:] = u
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            if monitor is not None:
                monitor()
        self.step_seconds += time.perf_counter() - t0
        self.steps += n

    def wheels_in_contact(self) -> np.ndarray:
        """Which wheels touch the ground now (any roller with an active contact)."""
        touching = np.zeros(self.n_wheels, dtype=bool)
        parents = self.model.body_parentid
        for c in range(self.data.ncon):
            con = self.data.contact[c]
            if con.dist > 0.0:  # inside the margin but not touching
                continue
            for g in (con.geom1, con.geom2):
                wheel = np.flatnonzero(self.wheel_bodies == parents[self.model.geom_bodyid[g]])
                if wheel.size:
                    touching[wheel[0]] = True
        return touching

    def wheel_contact_forces(self) -> np.ndarray:
        """Force of the ground on each wheel's rollers now, ``(N, 3)`` in the world frame [N]."""
        forces = np.zeros((self.n_wheels, 3))
        wrench = np.zeros(6)
        parents = self.model.body_parentid
        for c in range(self.data.ncon):
            con = self.data.contact[c]
            mujoco.mj_contactForce(self.model, self.data, c, wrench)
            world = con.frame.reshape(3, 3).T @ wrench[:3]  # the force geom1 exerts on geom2
            for g, sign in ((con.geom2, 1.0), (con.geom1, -1.0)):
                wheel = np.flatnonzero(self.wheel_bodies == parents[self.model.geom_bodyid[g]])
                if wheel.size:
                    forces[wheel[0]] += sign * world
        return forces

    def chassis_height(self) -> float:
        return float(self.data.qpos[2])


def simulate_mujoco(
    design: Design,
    trajectory: Trajectory | None = None,
    *,
    plant: MujocoPlant,
    progress: Callable[[float], None] | None = None,
    frames: list[np.ndarray] | None = None,
    frame_period: float = 0.1,
    **options: object,
) -> Result:
    """Deprecated: ``omnilpv.simulate(design, trajectory, plant=plant, ...)`` (frames: :meth:`MujocoPlant.record_frames`)."""
    warnings.warn(
        "simulate_mujoco is deprecated; use omnilpv.simulate(design, trajectory, plant=MujocoPlant(...))",
        DeprecationWarning,
        stacklevel=2,
    )
    if not isinstance(plant, MujocoPlant):
        raise ConfigError(f"plant must be a MujocoPlant, got {type(plant).__name__}")
    kept = plant.frames, plant.frame_period, plant.progress
    plant.record_frames(frames, frame_period)
    plant.progress = progress
    try:
        return simulate(design, trajectory, plant=plant, **options)  # type: ignore[arg-type]
    finally:
        plant.frames, plant.frame_period, plant.progress = kept


def _run_mujoco(
    plant: MujocoPlant,
    design: Design,
    trajectory: Trajectory,
    *,
    duration: float,
    rate: float,
    initial_state: np.ndarray | None,
    initial_reference: np.ndarray | None,
    faults: Sequence[WheelFault],
    noise_std: np.ndarray | None,
    seed: int,
    delay: int,
    sensors: Sensors | None = None,
    estimator: Estimator | None = None,
) -> Result:
    """The closed loop of :func:`omnilpv.simulate` with the MuJoCo robot as the plant (checked options)."""
    n = int(round(duration * rate))
    dt = 1.0 / rate
    steps_per_sample(plant.timestep, dt)
    q0 = np.zeros(6) if initial_state is None else state_vector("initial_state", initial_state)
    qr0 = (
        trajectory.initial_reference_state()
        if initial_reference is None
        else state_vector("initial_reference", initial_reference)
    ).astype(float)
    t = np.arange(n + 1) * dt
    p_d, _, _ = trajectory.evaluate(t)
    _, dp_mid, ddp_mid = trajectory.evaluate(t + 0.5 * dt)
    desired = np.ascontiguousarray(p_d.T)
    out_q, out_qr = np.empty((n + 1, 6)), np.empty((n + 1, 6))
    n_wheels = plant.n_wheels
    out_u, out_ur = np.empty((n + 1, n_wheels)), np.empty((n + 1, n_wheels))
    out_sat = np.empty(n + 1, dtype=bool)
    noise = NoiseStream(seed, np.zeros(6) if noise_std is None else noise_std)
    sensing = sensors is not None or estimator is not None
    if sensing:
        sensors, estimator = sensing_pair(sensors, estimator, np.zeros(6) if noise_std is None else noise_std)
        out_q_hat = np.empty((n + 1, 6))
    controller = Controller(design, rate)
    controller.init(qr0)
    history = [np.zeros(n_wheels)] * (delay + 1)
    frames = plant.frames
    frame_every = max(1, int(round(plant.frame_period * rate)))
    plant.reset(q0)
    if sensing:
        assert sensors is not None and estimator is not None
        sensors.reset(plant.state(), seed=seed)
        estimator.reset(q0.copy(), rate=rate)
    u = np.zeros(n_wheels)
    plant.set_faults(faults, duration=duration)
    steps0, seconds0 = plant.steps, plant.step_seconds
    every = max(1, (n + 1) // 100)
    for k in range(n + 1):
        q = plant.state()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(controller.qr))):
            raise SimulationError(f"the MuJoCo closed loop diverged at t = {k * dt:g} s (non-finite state)")
        if frames is not None and k % frame_every == 0:
            frames.append(plant.data.qpos.copy())
        out_q[k], out_qr[k] = q, controller.qr
        if sensing:
            assert sensors is not None and estimator is not None
            measured = read_estimate(sensors, estimator, k * dt, q, plant.wheel_angles(), u)
            out_q_hat[k] = measured
        else:
            measured = noise.measure(q)
        command = controller.step(measured, desired[k], dp_mid[:, k], ddp_mid[:, k])
        if controller.status != STATUS_OK:
            raise SimulationError(f"the MuJoCo closed loop diverged at t = {k * dt:g} s (non-finite state)")
        history[k % (delay + 1)] = command
        u = history[(k - delay) % (delay + 1)] if k >= delay else np.zeros(n_wheels)
        out_u[k], out_ur[k] = u, controller.ur
        out_sat[k] = controller.saturated != 0
        if k == n:
            break
        if plant.faults:
            plant.apply_faults(k * dt)
        plant.hold(u, dt)
        if plant.progress is not None and k % every == 0:
            plant.progress(k / n)
    metrics = tracking_metrics(t, out_q, out_qr, desired, out_u, out_sat)
    steps, seconds = plant.steps - steps0, max(plant.step_seconds - seconds0, 1e-12)
    metrics["mujoco_steps_per_second"] = steps / seconds
    metrics["mujoco_real_time_factor"] = steps * plant.timestep / seconds
    return Result(
        t, out_q, out_qr, out_u, out_ur, desired, out_sat, metrics, rate, "mujoco", q_hat=out_q_hat if sensing else None
    )
