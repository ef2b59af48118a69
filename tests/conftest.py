"""Shared fixtures: the paper's design and Section 5 run are computed once per session."""

from __future__ import annotations

import hypothesis_profiles  # noqa: F401  (registers the Hypothesis profiles, loads HYPOTHESIS_PROFILE's)
import numpy as np
import pytest

import omnilpv


def pytest_configure(config):
    """Under ``pytest -n N`` (``make test``), the xdist controller compiles the numba kernels once,
    in parallel processes, before the workers start (tests/numba_warmup.py): else both workers
    compile the same kernel at the same time on a cold cache."""
    import os
    import signal

    if hasattr(config, "workerinput"):
        # execnet starts the xdist workers with SIGINT ignored, and an ignored signal stays ignored
        # across exec: the CLI processes the tests start (and interrupt) would never see Ctrl-C.
        signal.signal(signal.SIGINT, signal.default_int_handler)
    workers = getattr(config.option, "numprocesses", None) or 0
    if (
        workers
        and not hasattr(config, "workerinput")
        and not os.environ.get("OMNILPV_NO_WARMUP")
        and not config.option.collectonly
    ):
        import numba_warmup

        numba_warmup.warm_in_parallel(log=lambda line: print(line, flush=True))


@pytest.fixture(scope="session")
def paper_params() -> omnilpv.RobotParams:
    return omnilpv.RobotParams.paper()


@pytest.fixture(scope="session")
def co(paper_params):
    return paper_params.coefficients()


@pytest.fixture(scope="session")
def paper_design(paper_params) -> omnilpv.Design:
    return omnilpv.design(paper_params, sigma=0.1, partition="quadrants")


@pytest.fixture(scope="session")
def paper_run(paper_design) -> omnilpv.Result:
    return omnilpv.simulate(paper_design, omnilpv.Circle(radius=2.0, period=20.0), duration=20.0, rate=1000.0)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


@pytest.fixture(scope="session")
def avoid_design() -> omnilpv.Design:
    from omnilpv.control.saturation import saturation_design

    return saturation_design(mode="avoid")


@pytest.fixture(scope="session")
def allow_design() -> omnilpv.Design:
    from omnilpv.control.saturation import saturation_design

    return saturation_design(mode="allow")


class NaNPath(omnilpv.Trajectory):
    """A path whose every sample is NaN (a CSV of blanks, a broken user class)."""

    def evaluate(self, t):
        z = np.full((3,) + np.shape(t), np.nan)
        return z, z, z

    def initial_reference_state(self):
        return np.zeros(6)


@pytest.fixture
def nan_path() -> omnilpv.Trajectory:
    return NaNPath()


@pytest.fixture(scope="session", autouse=True)
def _fresh_design_cache():
    """Under `make mutants` each mutant's tests run in a process forked from one that already
    designed: empty the caches of design() and of the virtual actuators, so that the mutated code
    runs instead of a cached answer."""
    import os

    if os.environ.get("MUTANT_UNDER_TEST"):
        from omnilpv.control.design import _design_cached
        from omnilpv.control.virtual_actuator import _VA_CACHE

        _design_cached.cache_clear()
        _VA_CACHE.clear()
