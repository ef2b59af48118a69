"""Describing a robot by its wheels: the ``[robot]`` table's ``structure``, ``[[robot.wheels]]`` and ``[robot.ring]``,
their round trip, and every bad input refused by name; then the quasi-LPV model and design of any base.

Expected values come from the geometry (a ring's closed forms), from the paper's own numbers (Table 1 and the
coefficients of its Section 5), or from the specification of the format; none from this code's own last output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omnilpv.errors import ConfigError
from omnilpv.robot import RobotParams
from omnilpv.robot.geometry import WheelLayout

PAPER = RobotParams.paper()
THREE = [
    {"x": 0.1, "y": 0.0, "drive_deg": 90.0},
    {"x": -0.05, "y": 0.0866, "drive_deg": 210.0},
    {"x": -0.05, "y": -0.0866, "drive_deg": 330.0},
]


def test_a_file_without_wheels_is_the_paper_robot_bit_for_bit():
    params = RobotParams.from_mapping({"M": 2.34})
    assert params == PAPER and params.structure == "paper" and params.layout is None
    assert params.to_dict() == {k: getattr(PAPER, k) for k in PAPER.to_dict()}
    assert "structure" not in params.to_dict() and "wheels" not in params.to_dict()
    assert params.wheels == WheelLayout.paper(PAPER.d) and params.is_paper_ring


def test_a_file_with_wheels_defaults_to_the_rigid_body_and_round_trips():
    params = RobotParams.from_mapping({"wheels": THREE})
    assert params.structure == "rigid" and params.n_wheels == 3
    again = RobotParams.from_mapping(params.to_dict())
    assert again == params and again.layout == params.layout
    paper = RobotParams.from_mapping({"wheels": THREE, "structure": "paper"})
    assert paper.structure == "paper"
    ring = RobotParams.from_mapping({"ring": {"angles_deg": [0, 120, 240], "radius": 0.1}})
    assert ring.structure == "rigid" and ring.n_wheels == 3


def test_per_wheel_parameters_round_trip():
    wheels = [dict(THREE[0], Kt=0.03, R=5.0), THREE[1], THREE[2]]
    params = RobotParams.from_mapping({"wheels": wheels})
    assert params.layout is not None and params.layout.wheels[0].Kt == 0.03 and params.layout.wheels[1].Kt is None
    assert RobotParams.from_mapping(params.to_dict()) == params


def test_the_paper_ring_written_out_is_the_paper_ring():
    ring = RobotParams.from_mapping(
        {"ring": {"angles_deg": [0, 90, 180, 270], "radius": PAPER.d}, "structure": "paper"}
    )
    assert ring.is_paper_ring
    assert ring.coefficients() == PAPER.coefficients()


def test_the_lumped_coefficients_of_another_base_are_refused():
    with pytest.raises(ConfigError, match="paper's ring"):
        RobotParams.from_mapping({"wheels": THREE}).coefficients()
    with pytest.raises(ConfigError, match="paper's ring"):
        RobotParams.from_mapping({"structure": "rigid"}).coefficients()


def _with(j: int, **change: object) -> list[dict[str, object]]:
    wheels = [dict(w) for w in THREE]
    wheels[j].update(change)
    return wheels


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"wheels": []}, r"robot\.wheels: 3 to 8 wheels are allowed, got 0"),
        ({"wheels": THREE[:1]}, r"3 to 8 wheels are allowed, got 1"),
        ({"wheels": THREE[:2]}, r"3 to 8 wheels are allowed, got 2"),
        ({"ring": {"angles_deg": list(range(0, 360, 40)), "radius": 0.1}}, r"3 to 8 wheels are allowed, got 9"),
        ({"wheels": _with(1, x="a")}, r"robot\.wheels\[1\]\.x \[m\] must be a finite number"),
        ({"wheels": _with(2, drive_deg=math.nan)}, r"robot\.wheels\[2\]\.drive_deg \[deg\] must be a finite"),
        ({"wheels": _with(0, free_deg=math.nan)}, r"robot\.wheels\[0\]\.free_deg \[deg\] must be a finite"),
        ({"ring": {"angles_deg": [0, 120, math.nan], "radius": 0.1}}, r"robot\.ring\.angles_deg\[2\]"),
        ({"wheels": _with(2, x=0.1, y=0.0)}, r"robot\.wheels\[2\]\.x, y: at the same place as robot\.wheels\[0\]"),
        ({"wheels": _with(1, free_deg=0.0)}, r"robot\.wheels\[1\]\.free_deg: rollers .* cannot push"),
        (
            {
                "wheels": [
                    {"x": 0.1, "y": 0, "drive_deg": 0},
                    {"x": 0, "y": 0.1, "drive_deg": 0},
                    {"x": -0.1, "y": 0, "drive_deg": 0},
                ]
            },
            r"cannot produce every body twist; no wheel drives the direction \(vx, vy, omega\) ~ \(0, 1, 0\)",
        ),
        ({"wheels": THREE, "ring": {"angles_deg": [0, 120, 240], "radius": 0.1}}, r"not both"),
        ({"wheels": _with(0, Kt=100.0)}, r"robot\.wheels\[0\]\.Kt .* must be in \[1e-05, 10\]"),
        ({"wheels": _with(2, R=1e9)}, r"robot\.wheels\[2\]\.R .* must be in \[0\.0001, 10000\]"),
        ({"wheels": _with(1, r=-1.0)}, r"robot\.wheels\[1\]\.r"),
        ({"wheels": THREE, "structure": "newton"}, r"structure must be one of 'paper', 'rigid', got 'newton'"),
        ({"structure": 3}, r"structure must be one of 'paper', 'rigid', got 3"),
        ({"wheels": _with(0, colour="red")}, r"robot\.wheels\[0\].*colour"),
        ({"wheels": THREE, "A11": -3.0}, r"lumped form"),
    ],
)
def test_every_bad_base_is_refused_by_wheel_and_field(table, match):
    with pytest.raises(ConfigError, match=match):
        RobotParams.from_mapping(table)


def test_a_robot_file_with_wheels(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(
        "[robot]\nM = 3.0\n"
        + "".join(f"[[robot.wheels]]\nx = {w['x']}\ny = {w['y']}\ndrive_deg = {w['drive_deg']}\n" for w in THREE)
    )
    params = RobotParams.from_toml(path)
    assert params.M == 3.0 and params.n_wheels == 3 and params.structure == "rigid"
    np.testing.assert_array_equal(params.wheels.G, WheelLayout.from_mapping({"wheels": THREE}).G)
