"""A campaign's summary (success rate, quantiles, worst runs, success against each factor) and its figures."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ...fault.campaign_faults import summarize_ftc
from ...sim.figures import finish_plane, pyplot, save_figure
from ...sim.timing import TIMING_FACTORS
from .draws import rerun
from .spec import CampaignSpec
from .store import load_results

__all__ = ["summarize", "summarize_certificate", "campaign_figures"]


def summarize(out_dir: str | Path, spec: CampaignSpec) -> dict[str, Any]:
    """Success rate, quantiles, worst runs (with their seeds) and success against each factor."""
    table = load_results(out_dir)
    if table.num_rows == 0:  # every chunk failed (or none ran yet): the same keys, nothing to count
        return {
            "runs_done": 0,
            "runs_total": spec.runs,
            "success_rate": math.nan,
            "success_threshold_m": spec.success_threshold_m,
            "steps": 0,
        }
    cols = {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}
    q = lambda x: {f"p{p}": float(np.nanpercentile(x, p)) for p in (5, 50, 95)} if np.any(np.isfinite(x)) else {}  # noqa: E731
    order = np.argsort(-np.nan_to_num(cols["final_position_error_m"], nan=np.inf))
    by: dict[str, dict[str, float | None]] = {}
    for factor in ("trajectory", "uncertainty_level", "noise_level", "rate_hz", "delay_samples", *TIMING_FACTORS):
        if factor in cols:  # a folder written before the timing factors has none of them
            by[factor] = {str(v): float(np.mean(cols["success"][cols[factor] == v])) for v in np.unique(cols[factor])}
    by["fault"] = {
        "none": float(np.mean(cols["success"][cols["fault_wheel"] < 0])) if np.any(cols["fault_wheel"] < 0) else None,
        "faulty": float(np.mean(cols["success"][cols["fault_wheel"] >= 0]))
        if np.any(cols["fault_wheel"] >= 0)
        else None,
    }
    return {
        "runs_done": int(table.num_rows),
        "runs_total": spec.runs,
        "success_rate": float(np.mean(cols["success"])),
        "success_threshold_m": spec.success_threshold_m,
        "rms_position_error_m": q(cols["rms_position_error_m"]),
        "settling_time_s": q(cols["settling_time_s"]),
        "time_in_saturation_s": q(cols["time_in_saturation_s"]),
        "success_by": by,
        "worst_runs": [
            {
                "run": int(cols["run"][k]),
                "seed": int(cols["seed"][k]),
                "final_position_error_m": float(cols["final_position_error_m"][k]),
            }
            for k in order[:10]
        ],
        "steps": int(np.sum(cols["rate_hz"] * spec.duration)),
        **({"ftc": summarize_ftc(cols)} if "ftc_success" in cols else {}),
        **({"certificate": summarize_certificate(cols)} if "cert_covered" in cols else {}),
    }


def summarize_certificate(cols: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Covered runs and those of them that broke the promise (with their seeds), from the ``cert_*`` columns."""
    covered = np.asarray(cols["cert_covered"], dtype=bool)
    left = np.asarray(cols["cert_left"], dtype=bool)
    quiet = np.asarray(cols["noise_level"]) == 0
    broken = np.flatnonzero(covered & left)
    return {
        "runs_covered": int(covered.sum()),
        "runs_covered_noise_free": int((covered & quiet).sum()),
        "covered_broken": int(broken.size),
        "covered_noise_free_broken": int((covered & left & quiet).sum()),
        "broken_runs": [
            {
                "run": int(cols["run"][k]),
                "seed": int(cols["seed"][k]),
                "noise_seed": int(cols["noise_seed"][k]),
                "noise_level": float(cols["noise_level"][k]),
                "max_V": float(cols["cert_max_V"][k]),
                "max_V_after_T": float(cols["cert_max_V_after_T"][k]),
            }
            for k in broken[:100]
        ],
        "uncovered": {
            "off_path": int(np.sum(~np.asarray(cols["cert_on_path"], dtype=bool))),
            "outside_box": int(np.sum(~np.asarray(cols["cert_in_box"], dtype=bool))),
            "outside_E": int(np.sum(~np.asarray(cols["cert_in_E"], dtype=bool))),
            "rate_below_proven": int(np.sum(~np.asarray(cols["cert_rate_ok"], dtype=bool))),
            "faulty": int(np.sum(np.asarray(cols["fault_wheel"]) >= 0)),
            "delayed": int(np.sum(np.asarray(cols["delay_samples"]) > 0)),
        },
        "left_uncovered": int(np.sum(~covered & left)),
    }


def campaign_figures(out_dir: str | Path, *, worst: int = 3) -> list[Path]:
    """Distributions of the metrics, success against each factor, and the worst runs' paths (PNG and SVG)."""

    out = Path(out_dir)
    table = load_results(out)
    if table.num_rows == 0:
        return []  # no finished run: nothing to draw (the summary says so)
    plt = pyplot()
    cols = {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}
    written: list[Path] = []
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, (name, label) in zip(
        axes.ravel(),
        (
            ("final_position_error_m", "final position error [m]"),
            ("rms_position_error_m", "RMS position error [m]"),
            ("settling_time_s", "2 % settling time [s]"),
            ("time_in_saturation_s", "time in saturation [s]"),
        ),
        strict=False,
    ):
        values = cols[name][np.isfinite(cols[name])]
        if name.endswith("_m") and values.size and values.min() > 0:
            ax.hist(values, bins=np.logspace(np.log10(values.min()), np.log10(values.max() + 1e-300), 40))
            ax.set_xscale("log")
        else:
            ax.hist(values, bins=40)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Campaign: {table.num_rows} runs")
    fig.tight_layout()
    written += save_figure(fig, out / "distributions")
    panels = [
        ("uncertainty_level", "parameter spread"),
        ("noise_level", "noise level"),
        ("rate_hz", "controller rate [Hz]"),
        ("delay_samples", "input delay [samples]"),
    ]
    # a timing factor gets its panel when the campaign varies it
    panels += [(f, label) for f, label in TIMING_FACTORS.items() if f in cols and len(np.unique(cols[f])) > 1]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.25 * len(panels), 3.5), sharey=True)
    for ax, (factor, label) in zip(axes, panels, strict=True):
        levels = np.unique(cols[factor])
        rates = [np.mean(cols["success"][cols[factor] == v]) for v in levels]
        ax.bar([f"{v:g}" for v in levels], rates, color="tab:blue")
        ax.set_xlabel(label)
        ax.set_ylim(0, 1.05)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("success rate")
    fig.suptitle("Success rate against each factor")
    fig.tight_layout()
    written += save_figure(fig, out / "success_by_factor")
    order = np.argsort(-np.nan_to_num(cols["final_position_error_m"], nan=np.inf))[:worst]
    fig, ax = plt.subplots(figsize=(6, 6))
    for k in order:
        d, _, result = rerun(out, int(cols["run"][k]))
        ax.plot(result.q[0, :, 0], result.q[0, :, 2], lw=1, label=f"run {d['run']} (seed {d['seed']})")
    p = result.qr[0]
    ax.plot(p[:, 0], p[:, 2], "k--", lw=1, label="reference (last run)")
    finish_plane(ax, xlabel="x [m]", ylabel="y [m]", title="The worst runs")
    written += save_figure(fig, out / "worst_runs")
    return written
