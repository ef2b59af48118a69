"""The switching partition follows the base's symmetry, and sectors that a turn of the base relabels are solved once.

A turn of the base by ``2 pi / k`` that maps every wheel onto another (its drive direction up to the sign, the same
rollers and motor) gives ``B(theta + 2 pi / k) = B(theta) P`` with ``P`` a signed permutation: the orders below are
the layouts' geometry and kinematics: the paper's "+" is 4-fold, three wheels at 120 deg 3-fold, omni wheels at
30, 150, 210 and 330 deg 2-fold, a RoboCup layout 1-fold. A mecanum rectangle in the X pattern is 4-fold: its
wheels push along (1, +-1) with the same torque arm a + b (half-sides a, b), so its input matrix is that of a
"+" of four, although its footprint turns onto itself only by half a turn."""

from __future__ import annotations

import numpy as np
import pytest
from test_base_examples import EXAMPLES

import omnilpv
from omnilpv.control.design import make_partition, symmetric_sectors
from omnilpv.robot import RobotParams
from omnilpv.robot.geometry import Wheel, WheelLayout
from omnilpv.robot.model import base_model
from omnilpv.studies.experiment import Experiment


def _robot(layout: WheelLayout, structure: str = "rigid") -> RobotParams:
    wheels = [
        {"x": w.x, "y": w.y, "drive_deg": w.drive_deg, "free_deg": w.free_deg, **({"Kt": w.Kt} if w.Kt else {})}
        for w in layout.wheels
    ]
    return RobotParams.from_mapping({**RobotParams.paper().to_dict(), "structure": structure, "wheels": wheels})


@pytest.mark.parametrize(
    ("angles", "order"),
    [([0, 90, 180, 270], 4), ([90, 210, 330], 3), ([0, 60, 120, 180, 240, 300], 6), ([0, 72, 144, 216, 288], 5)],
)
def test_a_ring_of_equal_angles_is_as_symmetric_as_its_wheels_are_many(angles, order):
    ring = WheelLayout.ring(angles, 0.1)
    assert base_model(_robot(ring)).rotation_order() == order
    assert base_model(_robot(ring.rotated(17.0))).rotation_order() == order  # turning the base keeps it


def test_the_example_layouts_have_the_orders_of_their_geometry():
    orders = {
        n: base_model(Experiment.from_toml(EXAMPLES / f"{n}.toml").params).rotation_order()
        for n in ("three_wheel", "mecanum", "robocup")
    }
    assert orders == {"three_wheel": 3, "mecanum": 4, "robocup": 1}
    assert base_model(RobotParams.paper()).rotation_order() == 4


def test_a_wheel_with_another_motor_breaks_the_symmetry():
    ring = WheelLayout.ring([0, 90, 180, 270], 0.1)
    wheels = list(ring.wheels)
    w = wheels[2]
    wheels[2] = Wheel(x=w.x, y=w.y, drive_deg=w.drive_deg, free_deg=w.free_deg, Kt=0.5)
    assert base_model(_robot(WheelLayout(tuple(wheels)))).rotation_order() == 1


@pytest.mark.parametrize(("order", "sectors"), [(1, 4), (2, 4), (3, 6), (4, 4), (5, 5), (6, 6), (7, 7), (8, 8)])
def test_the_symmetric_partition_is_the_smallest_multiple_of_the_order_of_at_least_four(order, sectors):
    if order == 1:  # the RoboCup example
        params = Experiment.from_toml(EXAMPLES / "robocup.toml").params
    else:
        angles = [30.0, 150.0, 210.0, 330.0] if order == 2 else [360.0 * j / order for j in range(order)]
        params = _robot(WheelLayout.ring(angles, 0.1))
    assert base_model(params).rotation_order() == order
    assert symmetric_sectors(params) == sectors == make_partition("symmetric", params).n_regions


def test_the_papers_default_partition_is_still_its_quadrants():
    assert symmetric_sectors(RobotParams.paper()) == 4
    assert make_partition("symmetric", RobotParams.paper()).name == make_partition("quadrants").name
    d = omnilpv.design(objective="feasibility")
    assert d.partition.name == make_partition("quadrants").name


def test_a_six_wheel_ring_solves_one_sector_of_six_and_certifies_all():
    """Six sectors, one solved: every other sector's vertex gains are the first's with the wheels relabelled,
    ``K^(r) = P^T K^(0)`` exactly (a signed permutation moves numbers, it does not round them), and the
    independent certificate checks all six."""
    params = _robot(WheelLayout.ring([0, 60, 120, 180, 240, 300], 0.1))
    d = omnilpv.design(params, sigma=0.3, objective="feasibility")
    assert d.partition.n_regions == 6 and d.certificate.passed
    K0 = d.gains[0]
    for r in range(1, 6):
        # sector r is sector 0 turned by r 60 deg, and the turn takes wheel k's column onto wheel k + r's:
        # T(r 60 deg) Bb = Bb P with P[k + r, k] = 1, so K^(r) = P^T K^(0) holds wheel k + r's row at row k
        P = np.roll(np.eye(6), r, axis=0)
        assert np.array_equal(d.gains[r], np.einsum("jk,ijn->ikn", P, K0))
