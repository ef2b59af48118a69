"""Trajectories of every kind: consistent derivatives, and a reference model that stays on them."""

import math

import numpy as np
import pytest

import omnilpv
from omnilpv import ConfigError
from omnilpv.robot.trajectory import (
    Circle,
    CsvTrajectory,
    Lemniscate,
    RoundedRectangle,
    SineHeading,
    TangentHeading,
    WaypointSpline,
    parse_heading,
)


def _csv(tmp_path, rows, header="t,x,y"):
    path = tmp_path / "path.csv"
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def smooth_samples(n=200, dt=0.1):
    t = np.arange(n) * dt
    return np.column_stack([t, np.sin(0.2 * t), 0.5 * np.cos(0.15 * t) - 0.5, 0.2 * np.sin(0.1 * t)])


def all_kinds(tmp_path):
    samples = smooth_samples()
    return {
        "circle": Circle(radius=1.5, period=15.0),
        "circle-tangent": Circle(radius=1.5, period=15.0, heading="tangent"),
        "lemniscate-tangent": Lemniscate(a=2.0, b=1.5, period=40.0, heading="tangent"),
        "lemniscate-sine": Lemniscate(heading=SineHeading(amplitude=0.4, period=9.0)),
        "rectangle": RoundedRectangle(width=3.0, height=2.0, corner_radius=0.5, speed=0.4),
        "rectangle-tangent": RoundedRectangle(width=3.0, height=2.0, corner_radius=0.5, speed=0.3, heading="tangent"),
        "waypoints": WaypointSpline([[0, 0], [1, 0.5], [2, 2], [0.5, 3]], speed=0.4, heading=0.2),
        "waypoints-closed-tangent": WaypointSpline(
            [[0, 0], [2, 0], [2, 2], [0, 2]], speed=0.3, closed=True, heading="tangent"
        ),
        "csv-theta": CsvTrajectory(_csv(tmp_path, samples, "t,x,y,theta"), smoothing=1e-3),
        "csv-tangent": CsvTrajectory(
            _csv(tmp_path, np.column_stack([samples[:, 0], samples[:, 0] * 0.3, np.sin(samples[:, 0] * 0.3)]).tolist()),
            heading="tangent",
        ),
    }


def central(f, t, h):
    return (f(t + h) - f(t - h)) / (2 * h)


def test_derivatives_are_consistent_for_every_kind(tmp_path):
    """Central differences against the analytic rates, to their own truncation error.

    D(h) - f' = c h^2 + O(h^4) where f is C^3 (and c h / 4 where f'' jumps, at a spline knot),
    so |D(h) - f'| <= |D(2h) - D(h)| (Richardson: exactly c h^2 / 3 of it when smooth, all of
    it when the error is first order), plus the rounding of the differences, 8 eps |f| / h.
    """
    # The CSV splines have knots every 0.1 s, where a tangent heading's angular acceleration jumps:
    # t midway between them, 0.05 s from any, with h = 1e-3 (truncation well above rounding).
    h, eps = 1e-3, np.finfo(float).eps
    for name, traj in all_kinds(tmp_path).items():
        t = np.arange(0.35, 17.7, 0.1)
        p, dp, ddp = traj.evaluate(t)
        for k, (value, rate) in enumerate(
            ((lambda x, traj=traj: traj.evaluate(x)[0], dp), (lambda x, traj=traj: traj.evaluate(x)[1], ddp))
        ):
            d1, d2 = central(value, t, h), central(value, t, 2 * h)
            tol = 1.5 * np.abs(d2 - d1) + 8 * eps * (np.abs(value(t)) + 1) / h
            assert np.all(np.abs(d1 - rate) <= tol), (name, k, np.max(np.abs(d1 - rate) / tol))
            # and the check has teeth: a rate off by 1e-6 of its scale would be seen
            assert np.mean(np.abs(d1 - rate - 1e-6 * (np.abs(rate) + 1)) > tol) > 0.75, (name, k)


@pytest.fixture(scope="module")
def quick_design():
    return omnilpv.design(objective="feasibility")


def test_reference_model_stays_on_every_kind_of_path(quick_design, tmp_path):
    for name, traj in all_kinds(tmp_path).items():
        start = traj.initial_reference_state()
        r = omnilpv.simulate(quick_design, traj, duration=15.0, rate=1000.0, initial_state=start)
        m = r.metrics
        assert m["max_reference_deviation_m"] < 1e-3, name
        assert m["max_reference_heading_deviation_rad"] < 1e-3, name


def test_tangent_heading_points_along_the_velocity():
    traj = Lemniscate(heading="tangent")
    t = np.linspace(0, 30, 50)
    p, dp, _ = traj.evaluate(t)
    direction = np.column_stack([np.cos(p[2]), np.sin(p[2])])
    v = np.column_stack([dp[0], dp[1]]) / np.hypot(dp[0], dp[1])[:, None]
    np.testing.assert_allclose(direction, v, atol=1e-12)


def test_tangent_heading_refuses_a_path_that_stops():
    with pytest.raises(ConfigError, match="speed is zero"):
        WaypointSpline([[0, 0], [1, 1], [2, 0]], heading="tangent").evaluate(np.linspace(0, 5, 10))


def test_rounded_rectangle_is_closed_and_holds_its_shape():
    traj = RoundedRectangle(width=3.0, height=2.0, corner_radius=0.5, speed=0.5)
    t = np.linspace(0, traj.duration, 2000)
    p, dp, _ = traj.evaluate(t)
    assert np.abs(p[0]).max() == pytest.approx(1.5, abs=0.01)
    assert np.abs(p[1]).max() == pytest.approx(1.0, abs=0.01)
    assert np.hypot(dp[0], dp[1]).mean() == pytest.approx(0.5, rel=0.02)
    np.testing.assert_allclose(
        traj.evaluate(np.array([0.0]))[0], traj.evaluate(np.array([traj.duration]))[0], atol=1e-9
    )


def test_open_spline_rests_at_its_ends():
    traj = WaypointSpline([[0, 0], [1, 0], [1, 1]], speed=0.5)
    p, dp, ddp = traj.evaluate(np.array([traj.duration + 3.0]))
    assert p[:2, 0] == pytest.approx([1, 1]) and np.all(dp == 0) and np.all(ddp == 0)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"waypoints": [[0, 0]]}, "at least 2"),
        ({"waypoints": [[0, 0], [0, 0], [1, 1]]}, "coincide"),
        ({"waypoints": [[0, 0], [1, 1]], "times": [0, 0]}, "strictly increasing"),
        ({"waypoints": [[0, 0], [1, math.nan]]}, "finite"),
        ({"waypoints": [[0, 0], [1, 1]], "boundary": "free"}, "boundary"),
        ({"waypoints": [[0, 0], [1, 1]], "speed": 0}, "speed"),
    ],
)
def test_bad_waypoints(kw, match):
    with pytest.raises(ConfigError, match=match):
        WaypointSpline(**kw)


@pytest.mark.parametrize(
    "content,match",
    [
        ("t,x\n0,1\n", "missing column"),
        ("t,x,y\n" + "".join(f"{k},{k},nan\n" for k in range(6)), "NaN"),
        ("t,x,y\n" + "".join(f"{k % 3},{k},{k}\n" for k in range(6)), "strictly increasing"),
        ("t,x,y\n0,a,1\n", "not a number"),
        ("", "empty"),
        ("t,x,y\n0,0,0\n1,1,1\n", "at least 5"),
        ("t,x,y,x\n" + "".join(f"{k},{k},{k},{-k}\n" for k in range(6)), "column 'x' is named twice"),
        ("t,x,y,note,note\n" + "".join(f"{k},{k},{k},a,b\n" for k in range(6)), "column 'note' is named twice"),
    ],
)
def test_bad_csv_files(tmp_path, content, match):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ConfigError, match=match):
        CsvTrajectory(path)


def test_parse_heading():
    assert isinstance(parse_heading("tangent"), TangentHeading)
    assert parse_heading(0.5).value == 0.5  # type: ignore[attr-defined]
    assert parse_heading({"kind": "rate", "rate": 0.1}).rate == 0.1  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="kind"):
        parse_heading({"kind": "spin"})
    with pytest.raises(ConfigError, match="unknown heading key"):
        parse_heading({"kind": "sine", "freq": 1.0})
    with pytest.raises(ConfigError):
        parse_heading("sideways")


def test_a_header_of_a_million_columns_is_read_in_linear_time(tmp_path):
    import time

    names = ["t", "x", "y"] + [f"c{k}" for k in range(1_000_000)] + ["c5"]
    path = tmp_path / "wide.csv"
    path.write_text(",".join(names) + "\n")
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="column 'c5' is named twice"):
        CsvTrajectory(path)
    assert time.perf_counter() - start < 5.0
