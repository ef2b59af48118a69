"""The compiled kernels against plain NumPy loops, sample by sample, where the loop does everything at once.

``simulate``: one run that crosses every sector boundary, saturates, leaves the gain
schedule's box (coordinates clipped), with ``substeps > 1``, a plant other than the
design's and an ``initial_reference``; the compiled engine against the ``numpy`` one.

``simulate_batch``: measurement noise, input delay and wheel faults against a NumPy
loop written here from their definitions, sharing nothing with the kernel but the
model equations: splitmix64 (Vigna's reference constants) with Box-Muller pairs for
the noise, a FIFO of commands for the delay, and the faulty wheel as a plant whose
input-matrix column is scaled (not as a scaled voltage).
"""

import dataclasses

import numpy as np
import pytest

import omnilpv
from omnilpv import Circle
from omnilpv.control.schedule import saturate
from omnilpv.robot.errormodel import scheduling_parameters
from omnilpv.robot.model import input_matrix, velocity_accelerations
from omnilpv.robot.reference import feedforward, reference_derivative

TRAJ = Circle(radius=1.0, period=4.0)  # the paper's heading theta_d = 2 pi t / T: 1.57 rad/s, all four quadrants


@pytest.fixture(scope="module")
def narrow_design():
    """A design whose box holds |omega| <= 1 rad/s only: the circle's 1.57 rad/s is outside it (clipped)."""
    return omnilpv.design(omega_max=1.0)


@pytest.fixture(scope="module")
def other_plant(paper_params):
    return dataclasses.replace(paper_params, M=paper_params.M * 1.15, Cv=paper_params.Cv * 0.7, J=paper_params.J * 0.9)


def test_compiled_equals_numpy_sample_by_sample_through_switching_saturation_and_clipping(narrow_design, other_plant):
    qr0 = TRAJ.initial_reference_state() + np.array([0.02, 0.0, -0.01, 0.03, 0.01, 0.05])
    q0 = np.array([1.2, 0.1, -0.25, 0.3, 0.3, 0.4])
    kw = dict(duration=4.0, rate=250.0, initial_state=q0, initial_reference=qr0, plant=other_plant, substeps=2)
    fast, slow = (omnilpv.simulate(narrow_design, TRAJ, engine=e, **kw) for e in ("compiled", "numpy"))
    # the run does what it is meant to exercise
    co = narrow_design.coefficients
    region = np.floor(np.mod(fast.q[:, 4], 2 * np.pi) / (np.pi / 2)).astype(int)
    assert set(region) == {0, 1, 2, 3} and np.count_nonzero(np.diff(region)) >= 4  # every boundary crossed
    assert 50 < np.count_nonzero(fast.saturated) < len(fast.t) - 50
    th = np.array([scheduling_parameters(q, co) for q in fast.q])
    outside = (th[:, 1:3] > narrow_design.box.upper[1:]) | (th[:, 1:3] < narrow_design.box.lower[1:])
    assert np.count_nonzero(outside.any(axis=1)) > len(fast.t) // 2
    np.testing.assert_array_equal(fast.saturated, slow.saturated)
    for name in ("q", "qr", "u", "ur"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), atol=1e-9, rtol=0, err_msg=name)


# --- an independent NumPy loop for the batch kernel -----------------------------------------------------

MASK = (1 << 64) - 1


class SplitMix64:
    """splitmix64 (S. Vigna), Python integers: the stream of one run."""

    def __init__(self, seed: int):
        self.state = seed & MASK

    def uniform(self) -> float:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        z ^= z >> 31
        return (z >> 11) * 2.0**-53  # the top 53 bits: uniform in [0, 1)

    def normals(self, n: int) -> np.ndarray:
        """Box-Muller: pairs (rad cos, rad sin) from two uniforms, for (x, vx), (y, vy), (theta, omega)."""
        out = np.empty(n)
        for i in range(0, n, 2):
            u1, u2 = self.uniform(), self.uniform()
            rad = np.sqrt(-2.0 * np.log(1.0 - u1))
            out[i], out[i + 1] = rad * np.cos(2 * np.pi * u2), rad * np.sin(2 * np.pi * u2)
        return out


def rk4(f, x, h):
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def faulty_plant(co, column_gain):
    """The robot (1)-(6) with its input matrix ``B(theta) diag(column_gain)``: a wheel delivering a share."""

    def derivative(q, u):
        acc = velocity_accelerations(q, q[[1, 3, 5]], np.zeros(4), co) + input_matrix(q[4], co) @ (column_gain * u)
        return np.array([q[1], acc[0], q[3], acc[1], q[5], acc[2]])

    return derivative


def runs_faults(runs):
    """``(wheel, onset, gain)`` of each run's fault (wheel -1: none)."""
    return [(int(r[5]), float(r[6]), float(r[7])) for r in runs]


def numpy_batch_run(
    design,
    trajectory,
    *,
    q0,
    plant,
    duration,
    rate,
    substeps,
    noise_std,
    seed,
    delay,
    fault_wheel,
    fault_time,
    fault_gain,
):
    """One run of the batch loop, from the definitions: returns (q, qr, u applied by the driver) per sample."""
    co, schedule = design.coefficients, design.schedule
    dt = 1.0 / rate
    n = int(round(duration * rate)) + 1
    t = np.arange(n) * dt
    _, dp, ddp = trajectory.evaluate(t + 0.5 * dt)
    rng = SplitMix64(seed)
    noisy = np.any(np.asarray(noise_std) > 0)
    commands = [np.zeros(4)] * delay  # what the wheels receive before the first command arrives
    healthy, broken = np.ones(4), np.ones(4)
    if fault_wheel >= 0:
        broken[fault_wheel] = fault_gain
    q, qr = np.array(q0, dtype=float), trajectory.initial_reference_state()
    Q, QR, U = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 4))
    for k in range(n):
        Q[k], QR[k] = q, qr
        measured = q + (noise_std * rng.normals(6) if noisy else 0.0)
        ur = feedforward(measured, dp[:, k], ddp[:, k], co)
        commands.append(saturate(ur - schedule.gain(measured, co) @ (qr - measured), co.u_max))
        u = commands.pop(0)  # the command of sample k - delay
        column_gain = broken if k * dt >= fault_time else healthy
        U[k] = u  # what the driver applies; the faulty wheel delivers column_gain of it
        if k == n - 1:
            break
        qr = rk4(lambda x, measured=measured, ur=ur: reference_derivative(x, measured, ur, co), qr, dt)
        f = faulty_plant(plant.coefficients(), column_gain)
        for _ in range(substeps):
            q = rk4(lambda x, f=f, u=u: f(x, u), q, dt / substeps)
    return Q, QR, U


def test_batch_kernel_equals_an_independent_numpy_loop_with_noise_delay_and_faults(
    narrow_design, other_plant, paper_params
):
    runs = [  # (initial state, plant, noise std, seed, delay, fault wheel, fault time, fault gain)
        (
            np.array([1.1, 0.0, 0.1, 1.0, 0.1, 1.2]),
            other_plant,
            np.array([2e-3, 1e-2, 2e-3, 1e-2, 5e-3, 2e-2]),
            2**40 + 17,
            2,
            1,
            0.3,
            0.4,
        ),  # noise, a delay of two samples, wheel 1 at 40 % from 0.3 s
        (np.array([0.8, 0.2, -0.2, 1.6, -0.2, 1.8]), paper_params, np.zeros(6), 5, 0, 3, 0.0, 0.0),  # stuck wheel
        (
            np.array([1.0, 0.0, 0.0, 1.5, 0.0, 1.5]),
            other_plant,
            np.array([0.0, 0.0, 0.0, 0.0, 1e-2, 0.0]),
            123456789,
            1,
            -1,
            np.inf,
            1.0,
        ),  # noise on the heading only, one sample of delay
    ]
    cols = list(zip(*runs, strict=False))
    kw = dict(duration=1.0, rate=250.0, substeps=2)
    # the wheel driven at a fraction of its voltage, its back-EMF braking whole
    faults = [
        None if w < 0 else [omnilpv.WheelFault(w, "attenuated", gamma=g, time=t)] for w, t, g in runs_faults(runs)
    ]
    batch = omnilpv.simulate_batch(
        narrow_design,
        TRAJ,
        initial_state=np.array(cols[0]),
        plant=list(cols[1]),
        noise_std=np.array(cols[2]),
        seed=np.array(cols[3], dtype=np.uint64),
        delay=np.array(cols[4]),
        faults=faults,
        record_rate=250.0,
        **kw,
    )
    assert np.all(batch.status == 0)
    for r, (q0, plant, noise, seed, delay, wheel, f_time, f_gain) in enumerate(runs):
        Q, QR, U = numpy_batch_run(
            narrow_design,
            TRAJ,
            q0=q0,
            plant=plant,
            noise_std=noise,
            seed=seed,
            delay=delay,
            fault_wheel=wheel,
            fault_time=f_time,
            fault_gain=f_gain,
            **kw,
        )
        np.testing.assert_allclose(batch.q[r], Q, atol=1e-9, rtol=0, err_msg=f"run {r}: q")
        np.testing.assert_allclose(batch.qr[r], QR, atol=1e-9, rtol=0, err_msg=f"run {r}: qr")
        np.testing.assert_allclose(batch.u[r], U, atol=1e-9, rtol=0, err_msg=f"run {r}: u")
        assert np.all(U[:delay] == 0.0)
    assert np.any(np.abs(batch.u) == narrow_design.params.u_max)  # saturated on the way
