"""The sampled-data closed loop: the paper's Section 5 numbers, and the compiled kernel against NumPy."""

import numpy as np
import pytest

import omnilpv
from omnilpv import Circle, ConfigError


def test_section_5_experiment(paper_run, paper_design):
    m = paper_run.metrics
    assert m["final_position_error_m"] <= 5e-3
    assert m["final_heading_error_rad"] <= 1e-3
    assert m["max_reference_deviation_m"] <= 1e-3
    assert m["last_saturation_time_s"] is not None and m["last_saturation_time_s"] <= 1.0
    assert paper_run.t[-1] == pytest.approx(20.0) and len(paper_run.t) == 20001
    # the robot started at rest at the origin, the reference on the circle
    np.testing.assert_array_equal(paper_run.q[0], np.zeros(6))
    np.testing.assert_allclose(paper_run.qr[0], [2, 0, 0, 2 * np.pi * 2 / 20, 0, 2 * np.pi / 20])
    # every applied voltage within the limits
    assert np.abs(paper_run.u).max() <= paper_design.params.u_max


def test_reference_on_the_circle_at_every_sample(paper_run):
    radius = np.hypot(paper_run.qr[:, 0], paper_run.qr[:, 2])
    assert np.abs(radius - 2.0).max() < 1e-6


@pytest.mark.slow  # 7 s; tests/test_stepwise.py compares the engines sample by sample through all this run does
def test_compiled_and_numpy_agree_on_section_5(paper_design, paper_run):
    """Every sample, and every metric to the bound that agreement implies (tests/run_tolerances.py)."""
    from run_tolerances import metric_tolerance, state_bound, voltage_bound

    duration, rate = 20.0, 1000.0
    slow = omnilpv.simulate(paper_design, Circle(), duration=duration, rate=rate, engine="numpy")
    dq = state_bound(slow.q, int(duration * rate))
    du = voltage_bound(paper_design, dq)
    np.testing.assert_array_equal(slow.saturated, paper_run.saturated)
    for name, tol in (("q", dq), ("qr", dq), ("u", du)):
        np.testing.assert_allclose(getattr(paper_run, name), getattr(slow, name), rtol=0, atol=tol, err_msg=name)
    for key, expected in slow.metrics.items():
        got = paper_run.metrics[key]
        if expected is None:
            assert got is None, key
            continue
        expected, got = np.asarray(expected, dtype=float), np.asarray(got, dtype=float)  # peak_voltage_V: 4
        tol = metric_tolerance(
            key,
            float(np.max(np.abs(expected))),
            dq=dq,
            du=du,
            duration=duration,
            rate=rate,
            u_max=paper_design.params.u_max,
        )
        assert got.shape == expected.shape and np.all(np.abs(got - expected) <= tol), (key, got, expected, tol)


def test_compiled_and_numpy_agree_state_by_state_without_zero_crossings(paper_design):
    # Heading offset: front and normal velocities keep their signs; omega stays at 2 pi / T.
    traj = Circle(radius=2.0, period=20.0, heading_offset=0.6)
    start = traj.initial_reference_state() + np.array([0.01, 0.0, -0.01, 0.02, 0.005, 0.0])
    runs = [
        omnilpv.simulate(paper_design, traj, duration=3.0, rate=1000.0, initial_state=start, engine=e)
        for e in ("compiled", "numpy")
    ]
    q = runs[0].q
    s, c = np.sin(q[:, 4]), np.cos(q[:, 4])
    for v in (q[:, 1] * c + q[:, 3] * s, -q[:, 1] * s + q[:, 3] * c, q[:, 5]):
        assert np.all(np.abs(v) > 1e-3) and len(np.unique(np.sign(v))) == 1
    np.testing.assert_allclose(runs[0].q, runs[1].q, atol=1e-9, rtol=0)
    np.testing.assert_allclose(runs[0].qr, runs[1].qr, atol=1e-9, rtol=0)
    np.testing.assert_allclose(runs[0].u, runs[1].u, atol=1e-9, rtol=0)


def test_another_plant_runs_and_still_converges(paper_design, paper_params):
    import dataclasses

    heavier = dataclasses.replace(paper_params, M=paper_params.M * 1.1, Cv=paper_params.Cv * 0.9)
    r = omnilpv.simulate(paper_design, Circle(), plant=heavier)
    assert r.metrics["final_position_error_m"] < 0.05


def test_csv_has_the_documented_columns(paper_run, tmp_path):
    path = paper_run.to_csv(tmp_path / "trajectory.csv")
    header = path.read_text().splitlines()[0]
    assert header == ("t,x,vx,y,vy,theta,omega,xr,vxr,yr,vyr,thetar,omegar,xd,yd,thetad,u0,u1,u2,u3,ur0,ur1,ur2,ur3")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (20001, 24)
    np.testing.assert_allclose(data[:, 16:20], paper_run.u, atol=1e-9)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"duration": 0}, "duration"),
        ({"duration": -1}, "duration"),
        ({"rate": float("inf")}, "rate"),
        ({"rate": 0}, "rate"),
        ({"substeps": 0}, "substeps"),
        ({"engine": "gpu"}, "engine"),
        ({"initial_state": [0, 0]}, "initial_state"),
        ({"initial_state": [np.nan] * 6}, "initial_state"),
    ],
)
def test_bad_simulation_options(paper_design, kw, match):
    with pytest.raises(ConfigError, match=match):
        omnilpv.simulate(paper_design, Circle(), **kw)


def test_rate_below_the_designs_bound_is_refused(paper_design):
    assert 50 < paper_design.min_rate_hz < 200  # the paper's 1 kHz and a 200 Hz campaign both pass
    with pytest.raises(ConfigError, match=r"rate 50 Hz is too low.*rate >= \d+ Hz"):
        omnilpv.simulate(paper_design, Circle(), rate=50.0)
    omnilpv.simulate(paper_design, Circle(), rate=200.0, duration=1.0)


def test_compiled_metrics_equal_the_numpy_metrics(paper_run):
    from omnilpv.sim.metrics import tracking_metrics

    r = paper_run
    reference = tracking_metrics(r.t, r.q, r.qr, r.desired, r.u, r.saturated)
    assert list(r.metrics) == list(reference)
    for key, value in reference.items():
        assert r.metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key


def test_compiled_metrics_say_none_where_numpy_does(paper_design):
    """Not settled within a short run, never saturated from the reference's own state."""
    from omnilpv.sim.metrics import tracking_metrics

    traj = Circle()
    short = omnilpv.simulate(paper_design, traj, duration=0.3)
    calm = omnilpv.simulate(paper_design, traj, duration=1.0, initial_state=traj.initial_reference_state())
    for r in (short, calm):
        reference = tracking_metrics(r.t, r.q, r.qr, r.desired, r.u, r.saturated)
        for key, value in reference.items():
            assert (
                r.metrics[key] is None
                if value is None
                else r.metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-15)
            ), key
    assert short.metrics["settling_time_s"] is None and calm.metrics["last_saturation_time_s"] is None
    assert calm.metrics["time_in_saturation_s"] == 0.0


def test_numpy_scalars_are_numbers(paper_design):
    r = omnilpv.simulate(paper_design, Circle(), rate=np.int64(1000), duration=np.float32(1.0), substeps=np.int64(1))
    plain = omnilpv.simulate(paper_design, Circle(), rate=1000.0, duration=1.0)
    np.testing.assert_array_equal(r.q, plain.q)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"rate": 1e308}, r"duration \* rate"),
        ({"duration": float("nan")}, "duration"),
        ({"substeps": 2.5}, "substeps"),
        ({"substeps": True}, "substeps"),
        ({"rate": "1000"}, "rate"),
        ({"trajectory": "nan_path"}, "not finite"),
        ({"trajectory": "circle"}, r"trajectory must be an omnilpv Trajectory object \(Circle, .*Lemniscate"),
    ],
)
def test_bad_inputs_are_config_errors_naming_the_argument(paper_design, nan_path, kw, match):
    kw = dict(kw)
    traj = kw.pop("trajectory", Circle())
    traj = nan_path if traj == "nan_path" else traj
    with pytest.raises(ConfigError, match=match):
        omnilpv.simulate(paper_design, traj, **kw)
    with pytest.raises(ConfigError, match="design must be an omnilpv Design"):
        omnilpv.simulate("gains.json")


@pytest.mark.parametrize("scales", [("a", 1, 1, 1), (1, 1, 1), "abcd", (1, float("nan"), 1, 1), (True, 1, 1, 1)])
def test_design_refuses_error_scales_that_are_not_four_numbers(scales):
    with pytest.raises(ConfigError, match="error_scales must be 4 numbers > 0"):
        omnilpv.design(error_scales=scales)


def test_numpy_integers_are_partitions():
    from omnilpv.control.design import make_partition

    assert make_partition(np.int64(8)).n_regions == make_partition(8).n_regions == 8


@pytest.mark.parametrize(
    "circle",
    [
        Circle(),
        Circle(radius=1.3, period=17.0, clockwise=True, heading_offset=0.7),
        Circle(radius=0.8, period=12.0, heading=0.4),
    ],
    ids=["paper", "clockwise-offset", "constant-heading"],
)
@pytest.mark.parametrize("faulty", [False, True], ids=["healthy", "stuck-wheel"])
def test_the_loop_samples_the_circle_as_circle_evaluate_does(paper_design, circle, faulty):
    """``simulate`` lets the compiled loop sample the circle itself (``kernels.circle_sample``): ``x_d, y_d`` are
    libm's cosine and sine times the radius, and the run is the loop on the rates NumPy samples from
    ``Circle.evaluate``, bit for bit wherever NumPy's sine is libm's (else to rounding)."""
    import math

    from run_tolerances import state_bound

    from omnilpv.robot.wheel_faults import WheelFault
    from omnilpv.sim.runs import circle_path, desired_positions, desired_rates
    from omnilpv.sim.simulate import _run_compiled

    faults = [WheelFault(2, "stuck", time=0.4, voltage=-3.0)] if faulty else None
    run = omnilpv.simulate(paper_design, circle, duration=1.0, rate=800.0, faults=faults)
    t, dt = run.t, 1.0 / 800.0
    assert circle_path(circle, t, dt) is not None  # this run took the sampling loop
    w = circle.angular_rate
    libm_xy = np.array([[circle.radius * math.cos(w * tk), circle.radius * math.sin(w * tk)] for tk in t])
    assert np.array_equal(run.desired[:, :2], libm_xy)
    assert np.array_equal(run.desired[:, 2], desired_positions(circle, t)[:, 2])
    rates = desired_rates(circle, t, dt)
    q, qr, u, ur, sat = _run_compiled(
        paper_design, paper_design.params, dt, 1, rates, run.q[0], run.qr[0], faults or ()
    )
    mid = t + 0.5 * dt
    numpy_is_libm = np.array_equal(np.sin(w * mid), [math.sin(x) for x in w * mid]) and np.array_equal(
        np.cos(w * mid), [math.cos(x) for x in w * mid]
    )
    if numpy_is_libm:
        assert np.array_equal(run.q, q) and np.array_equal(run.u, u) and np.array_equal(run.qr, qr)
    else:  # NumPy's own vectorised sine: the same loop on rates an ulp apart
        assert np.max(np.abs(run.q - q)) <= state_bound(q, q.shape[0])


def test_a_path_the_loop_cannot_sample_is_sampled_by_numpy(paper_design):
    from omnilpv.robot.trajectory import Lemniscate
    from omnilpv.sim.runs import circle_path

    t = np.arange(11) * 1e-3
    assert circle_path(Circle(heading="tangent"), t, 1e-3) is None
    assert circle_path(Lemniscate(), t, 1e-3) is None

    class Shifted(Circle):  # a subclass may change the path: never sampled as the circle
        def planar(self, t):
            xy, d1, d2, d3 = super().planar(t)
            return xy + 1.0, d1, d2, d3

    assert circle_path(Shifted(), t, 1e-3) is None
    run = omnilpv.simulate(paper_design, Shifted(), duration=0.2)
    assert np.allclose(run.desired[:, 0], 1.0 + 2.0 * np.cos(2 * np.pi * run.t / 20.0), atol=1e-12)


def test_a_heading_of_its_own_is_never_sampled_as_the_circle_s(paper_design):
    """A subclass of a heading may evaluate otherwise: its circle is sampled by NumPy, through its own
    ``evaluate``, never by the loop's closed form."""
    from omnilpv.robot.trajectory import RateHeading
    from omnilpv.sim.runs import circle_path

    class Wobbling(RateHeading):
        def evaluate(self, t, d1, d2, d3):
            th, dth, ddth = super().evaluate(t, d1, d2, d3)
            return th + 0.3 * np.sin(t), dth + 0.3 * np.cos(t), ddth - 0.3 * np.sin(t)

    circle = Circle(heading=Wobbling(0.0, 2 * np.pi / 20.0))
    assert circle_path(circle, np.arange(5) * 1e-3, 1e-3) is None
    run = omnilpv.simulate(paper_design, circle, duration=5.0)
    assert np.max(np.abs(run.q[:, 4] - run.desired[:, 2])) < 0.2  # it tracks the wobbling heading
