"""What a hidden fault asks of the other wheels, per campaign run: the voltage it needs along the path and
whether it is within u_max, and the summary that tells the failing runs that no controller could save
(the hiding law ``N (u^r - c)`` of the virtual actuator, affine in a stuck wheel's voltage)."""

from __future__ import annotations

import numpy as np
import pytest

import omnilpv
from omnilpv.fault.campaign_faults import summarize_ftc
from omnilpv.fault.study import fault_feasibility
from omnilpv.robot.wheel_faults import WheelFault


def test_a_wheel_stuck_against_the_others_needs_more_than_u_max(paper_design):
    circle = omnilpv.Circle()
    peaks = {}
    for v in (-5.9, -3.0, 0.0, 3.0):
        fault = WheelFault(0, "stuck", voltage=v, time=8.0)
        found = fault_feasibility(circle, paper_design, fault, duration=20.0, start=8.0)
        peaks[v] = max(found["peak_V"])
        assert found["feasible"] == (peaks[v] <= paper_design.params.u_max)
        whole = fault_feasibility(circle, paper_design, fault, duration=20.0)
        assert peaks[v] <= max(whole["peak_V"]) + 1e-12  # a maximum over part of the path is at most the whole's
    assert not peaks[-5.9] <= 12.0 and peaks[-3.0] <= 12.0  # the case the FTC loop used to lose: 13.8 V needed
    # affine in the stuck voltage: the compensating wheels' peak moves by the same step per volt
    assert peaks[-3.0] - peaks[0.0] == pytest.approx(peaks[0.0] - peaks[3.0], rel=1e-9)


def test_the_summary_tells_the_failing_runs_no_controller_could_save():
    cols = {
        "fault_wheel": np.array([0, 1, 2, -1, 3]),
        "fault_time_s": np.array([8.0, 8.0, 8.0, np.inf, 8.0]),
        "fault_kind": np.array(["stuck", "lost", "stuck", "", "reversed"]),
        "success": np.array([False, True, False, True, True]),
        "ftc_success": np.array([False, True, False, True, True]),
        "ftc_feasible": np.array([False, True, True, True, True]),
        "det_detected": np.array([True, True, True, False, True]),
        "det_time_s": np.array([8.1, 8.1, 8.2, np.inf, 8.1]),
        "det_wheel": np.array([0, 1, 2, -1, 3]),
    }
    s = summarize_ftc(cols)
    assert s["failing_ftc_runs"] == 2 and s["failing_ftc_runs_infeasible"] == 1 and s["infeasible_runs"] == 1
    assert s["success_rate_ftc_feasible"] == pytest.approx(3 / 4)
