"""What each run of a campaign draws, from its own seed ``SeedSequence([seed, run])``, and one run reproduced.
The draws are the same whatever the chunking and the number of workers, so :func:`rerun` gives
one stored run again on its own.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import numpy as np

from ...fault.campaign_faults import draw_fault, faults_of
from ...robot.params import RobotParams
from ...sim.batch import simulate_batch
from ...validate import count
from .spec import PARAM_NAMES, STATE_NAMES, CampaignSpec, observer_of, sensors_of, timing_of
from .store import check_inputs, current_inputs, read_campaign_folder, stored_design

__all__ = ["draw_run", "rerun", "sensing_of"]


@functools.lru_cache(maxsize=8)
def _nominal_values(nominal: RobotParams) -> dict[str, float]:
    return nominal.to_dict()  # dataclasses.asdict is slow: once per design, not once per run


def draw_run(spec: CampaignSpec, nominal: RobotParams, run: int) -> dict[str, Any]:
    """The inputs of run ``run``, from its own stream: identical whatever chunk or worker draws them."""
    rng = np.random.default_rng([spec.seed, run])
    level = float(spec.levels[rng.integers(len(spec.levels))])
    values = dict(_nominal_values(nominal))
    factors = {}
    for name in PARAM_NAMES:
        if spec.distribution == "uniform":
            f = 1.0 + level * rng.uniform(-1.0, 1.0)
        else:
            f = max(0.05, 1.0 + level * rng.normal())
        if name not in spec.parameters:
            f = 1.0
        factors[name] = f
        values[name] = values[name] * f
    state = np.array(spec.state_mean) + np.array(spec.state_spread) * rng.uniform(-1.0, 1.0, 6)
    noise_level = float(spec.noise_levels[rng.integers(len(spec.noise_levels))])
    rate = float(spec.rates[rng.integers(len(spec.rates))])
    delay = int(spec.delays[rng.integers(len(spec.delays))])
    faulty = rng.uniform() < spec.fault_probability
    wheel = int(rng.integers(nominal.n_wheels))  # four on the paper's ring: the draws it always had
    stuck = rng.uniform() < spec.stuck_probability
    gain = 0.0 if stuck else float(rng.uniform(*spec.effectiveness))
    t_fault = float(rng.uniform(*spec.fault_time)) if spec.fault_time[1] > spec.fault_time[0] else spec.fault_time[0]
    noise_seed = int(rng.integers(0, 2**63 - 1))
    trajectory = int(rng.integers(len(spec.trajectories)))
    kinds = (
        draw_fault(
            rng,
            kinds=spec.fault_kinds,
            effectiveness=spec.effectiveness,
            stuck_voltage=spec.stuck_voltage,
            ramp=spec.fault_ramp,
        )
        if spec.fault_kinds
        else {}
    )
    if kinds:
        gain = kinds["fault_gamma"]
    # drawn last, so that a spec without [timing] draws every other value as it always did
    timing = {
        "jitter": float(spec.timing_jitter[rng.integers(len(spec.timing_jitter))]),
        "compute_delay": float(spec.timing_compute_delay[rng.integers(len(spec.timing_compute_delay))]),
        "pwm_bits": int(spec.timing_pwm_bits[rng.integers(len(spec.timing_pwm_bits))]),
        "battery_level": float(spec.timing_battery_level[rng.integers(len(spec.timing_battery_level))]),
        "battery_resistance_ohm": float(
            spec.timing_battery_resistance[rng.integers(len(spec.timing_battery_resistance))]
        ),
    }
    # [sensors], drawn after everything else: a spec without it draws what it always did
    sensing = {
        f"{part}_{name}": float(values[rng.integers(len(values))])
        for part in ("gyro", "pose")
        for name, values in spec.sensors.get(part, {}).items()
    }
    return {
        "run": run,
        "seed": spec.seed,
        "noise_seed": noise_seed,
        "trajectory": trajectory,
        "uncertainty_level": level,
        **{f"factor_{k}": v for k, v in factors.items()},
        "params": values,
        **{f"q0_{n}": float(v) for n, v in zip(STATE_NAMES, state, strict=False)},
        "noise_level": noise_level,
        "rate_hz": rate,
        "delay_samples": delay,
        **timing,
        **sensing,
        "fault_wheel": wheel if faulty else -1,
        "fault_gain": gain if faulty else 1.0,
        "fault_time_s": t_fault if faulty else math.inf,
        **kinds,
    }


def sensing_of(spec: CampaignSpec, design: Any, group: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``sensors`` (one per run) and ``estimator`` keywords of ``simulate_batch`` for the drawn runs
    ``group``: none without ``[sensors]``, else the compiled sensing kernel with the campaign's LPV observer."""
    observer = observer_of(spec, design)
    if observer is None:
        return {}
    return {"sensors": [sensors_of(spec, d) for d in group], "estimator": observer}


def rerun(out_dir: str | Path, run: int) -> Any:
    """Reproduce one run of a campaign alone: ``(inputs drawn, trajectory, BatchResult of one run)``.

    The folder is checked first (:func:`read_campaign_folder`), and so are the files the run
    depends on (``gains.json``, the CSV paths stored): a changed one would give another run.
    """
    out = Path(out_dir)
    doc = read_campaign_folder(out)
    spec = CampaignSpec.from_stored(doc["spec"], source=f"{str(out / 'spec.json')!r}")
    run = count("--run", run, minimum=0, maximum=spec.runs - 1)
    read = {k: v for k, v in doc["inputs"].items() if k != "design_file"}  # the design is gains.json's
    check_inputs(read, current_inputs(read, out), out)
    design = stored_design(out, doc["design_sha256"])
    d = draw_run(spec, design.params, run)
    return (
        d,
        spec.make_trajectory(d["trajectory"]),
        simulate_batch(
            design,
            spec.make_trajectory(d["trajectory"]),
            initial_state=np.array([[d[f"q0_{n}"] for n in STATE_NAMES]]),
            plant=[RobotParams.from_mapping(d["params"])],
            duration=spec.duration,
            rate=d["rate_hz"],
            noise_std=np.array(spec.noise_std) * d["noise_level"],
            seed=np.array([d["noise_seed"]], dtype=np.uint64),
            delay=np.array([d["delay_samples"]]),
            timing=[timing_of(d)],
            record_rate=d["rate_hz"],
            faults=[faults_of(d, design.params.u_max, spec.duration)],
            **sensing_of(spec, design, [d]),
        ),
    )
