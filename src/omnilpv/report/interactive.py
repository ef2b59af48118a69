"""The report's interactive plots, as Plotly figure specifications (plain dicts, drawn by plotly.js in the page).
Colours named ``var(--...)`` are the page's theme colours, resolved by the page's
script, so a plot follows the browser's light or dark theme and prints in black. Text
from a folder (a file or column name) is passed through :func:`plot_text`: plotly.js
reads ``<b>``, ``<a href>`` and the like in its labels as markup.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .decimate import MAX_POINTS, minmax_indices, uniform_indices

__all__ = [
    "compact",
    "plot_text",
    "figure_paths",
    "figure_errors",
    "figure_inputs",
    "figure_timeseries",
    "animation_data",
    "figure_distributions",
    "figure_success_by_factor",
    "ERROR_LABELS",
    "ANIMATION_FRAMES",
]

#: Frames of the robot animation (uniform in time).
ANIMATION_FRAMES = 1000

ERROR_LABELS = (
    "e₁ = x_r − x [m]",
    "e₂ = vx_r − vx [m/s]",
    "e₃ = y_r − y [m]",
    "e₄ = vy_r − vy [m/s]",
    "e₅ = θ_r − θ [rad]",
    "e₆ = ω_r − ω [rad/s]",
)
_ROBOT, _REF, _DES, _FF, _LIMIT = "var(--robot)", "var(--ref)", "var(--des)", "#2da44e", "var(--bad)"


def plot_text(text: Any) -> str:
    """Text of a folder for a plotly.js label: shown as written, never read as markup (plotly decodes the entities)."""
    return html.escape(str(text), quote=False)


def compact(values: Any) -> list[float | None]:
    """Floats to six significant digits (what a plot can show), NaN and infinities as ``null``."""
    out: list[float | None] = []
    for v in np.asarray(values, dtype=float).ravel().tolist():
        out.append(float(f"{v:.6g}") if math.isfinite(v) else None)
    return out


def _line(
    x: np.ndarray,
    y: np.ndarray,
    name: str,
    color: str,
    *,
    width: float = 1.5,
    dash: str = "solid",
    keep: np.ndarray | None = None,
    **extra: Any,
) -> dict[str, Any]:
    keep = minmax_indices(y) if keep is None else keep
    return {
        "type": "scatter",
        "mode": "lines",
        "x": compact(x[keep]),
        "y": compact(y[keep]),
        "name": name,
        "line": {"color": color, "width": width, "dash": dash},
        **extra,
    }


def _axis(title: str, **extra: Any) -> dict[str, Any]:
    return {"title": {"text": title}, "showline": True, "mirror": True, "ticks": "outside", **extra}


def _grid_layout(title: str, rows: int, cols: int, height: int) -> dict[str, Any]:
    return {
        "title": {"text": title},
        "height": height,
        "margin": {"l": 70, "r": 20, "t": 60, "b": 50},
        "grid": {"rows": rows, "columns": cols, "pattern": "independent", "roworder": "top to bottom"},
        "legend": {"orientation": "h", "y": 1.06, "x": 1, "xanchor": "right"},
        "hovermode": "x unified",
    }


def figure_paths(cols: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Fig. 3: desired, reference-model and robot paths in the plane (equal axes)."""
    data = []
    if "xd" in cols and "yd" in cols:
        data.append(
            _line(cols["xd"], cols["yd"], "desired", _DES, width=2.5, keep=minmax_indices(cols["xd"], cols["yd"]))
        )
    if "xr" in cols and "yr" in cols:
        data.append(
            _line(
                cols["xr"],
                cols["yr"],
                "reference model",
                _REF,
                dash="dash",
                keep=minmax_indices(cols["xr"], cols["yr"]),
            )
        )
    data.append(_line(cols["x"], cols["y"], "robot", _ROBOT, width=1.3, keep=minmax_indices(cols["x"], cols["y"])))
    data.append(
        {
            "type": "scatter",
            "mode": "markers",
            "x": compact(cols["x"][:1]),
            "y": compact(cols["y"][:1]),
            "name": "start",
            "marker": {"color": _ROBOT, "size": 8},
        }
    )
    # the paper's figure numbers only where the figure is the paper's: a tracking run
    title = "Fig. 3: tracking of the desired trajectory" if len(data) > 2 else "Path of the robot"
    layout = {
        "title": {"text": title},
        "height": 560,
        "xaxis": _axis("x [m]"),
        "yaxis": _axis("y [m]", scaleanchor="x", scaleratio=1),
        "margin": {"l": 70, "r": 20, "t": 60, "b": 50},
        "hovermode": "closest",
    }
    return {"data": data, "layout": layout}


def figure_errors(cols: Mapping[str, np.ndarray]) -> dict[str, Any] | None:
    """Fig. 4: the six tracking errors ``e = q_r - q`` against time (errors of position left, velocity right)."""
    pairs = [("x", "xr"), ("vx", "vxr"), ("y", "yr"), ("vy", "vyr"), ("theta", "thetar"), ("omega", "omegar")]
    if not all(a in cols and b in cols for a, b in pairs):
        return None
    layout = _grid_layout("Fig. 4: tracking errors", 3, 2, 640)
    data = []
    t = cols["t"]
    for i, (q, qr) in enumerate(pairs):
        row, col = i % 3, i // 3  # e1..e3 down the left column, e4..e6 down the right, as in the paper
        n = row * 2 + col + 1
        axis = "" if n == 1 else str(n)
        data.append(
            _line(
                t,
                cols[qr] - cols[q],
                ERROR_LABELS[i].split(" =")[0],
                _ROBOT,
                width=1.2,
                xaxis=f"x{axis}",
                yaxis=f"y{axis}",
                showlegend=False,
            )
        )
        layout[f"yaxis{axis}"] = _axis(ERROR_LABELS[i], title_font={"size": 11})
        layout[f"xaxis{axis}"] = _axis("t [s]" if row == 2 else "", **({} if n == 1 else {"matches": "x"}))
    return {"data": data, "layout": layout}


def figure_inputs(cols: Mapping[str, np.ndarray], u_max: float | None) -> dict[str, Any] | None:
    """Fig. 5: the four motor voltages (applied and feedforward) with the saturation limits."""
    wheels = [j for j in range(8) if f"u{j}" in cols]  # the 3 to 8 wheels of the run's base
    if not wheels:
        return None
    title = ("Fig. 5: control inputs" if "xr" in cols else "Motor voltages") + (
        f" (saturation at ±{u_max:g} V)" if u_max is not None else ""
    )
    layout = _grid_layout(title, len(wheels), 1, 170 * len(wheels) + 110)
    data, shapes = [], []
    t = cols["t"]
    for row, j in enumerate(wheels):
        axis = "" if row == 0 else str(row + 1)
        data.append(
            _line(
                t,
                cols[f"u{j}"],
                "applied u",
                _ROBOT,
                width=1.1,
                xaxis=f"x{axis}",
                yaxis=f"y{axis}",
                legendgroup="u",
                showlegend=row == 0,
            )
        )
        if f"ur{j}" in cols:
            data.append(
                _line(
                    t,
                    cols[f"ur{j}"],
                    "feedforward uʳ",
                    _FF,
                    width=1.1,
                    dash="dot",
                    xaxis=f"x{axis}",
                    yaxis=f"y{axis}",
                    legendgroup="ur",
                    showlegend=row == 0,
                )
            )
        if u_max is not None:
            for level in (-u_max, u_max):
                shapes.append(
                    {
                        "type": "line",
                        "xref": f"x{axis} domain",
                        "x0": 0,
                        "x1": 1,
                        "yref": f"y{axis}",
                        "y0": level,
                        "y1": level,
                        "line": {"color": _LIMIT, "width": 1, "dash": "dash"},
                    }
                )
        layout[f"yaxis{axis}"] = _axis(f"u{j} [V]")
        layout[f"xaxis{axis}"] = _axis(
            "t [s]" if row == len(wheels) - 1 else "", **({} if row == 0 else {"matches": "x"})
        )
    layout["shapes"] = shapes
    return {"data": data, "layout": layout}


def figure_timeseries(title: str, t: np.ndarray, series: Mapping[str, np.ndarray], time_label: str) -> dict[str, Any]:
    """Any time series of a CSV: one trace per column (click the legend to show or hide one)."""
    palette = (
        "#1f77b4",
        "#ff7f0e",
        "#2ca02c",
        "#d62728",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#7f7f7f",
        "#bcbd22",
        "#17becf",
    )
    data = [
        _line(t, y, plot_text(name), palette[i % len(palette)], width=1.2) for i, (name, y) in enumerate(series.items())
    ]
    layout = {
        "title": {"text": plot_text(title)},
        "height": 460,
        "xaxis": _axis(plot_text(time_label)),
        "yaxis": _axis("value"),
        "margin": {"l": 70, "r": 20, "t": 60, "b": 50},
        "hovermode": "x unified",
    }
    return {"data": data, "layout": layout}


def animation_data(
    cols: Mapping[str, np.ndarray], half_width: float, *, frames: int = ANIMATION_FRAMES
) -> dict[str, Any]:
    """Poses for the top-view animation: ``frames`` instants uniform in time, the desired path decimated."""
    keep = uniform_indices(len(cols["t"]), frames)
    out: dict[str, Any] = {
        "d": float(half_width),
        "t": compact(cols["t"][keep]),
        "x": compact(cols["x"][keep]),
        "y": compact(cols["y"][keep]),
        "theta": compact(cols["theta"][keep]) if "theta" in cols else [0.0] * len(keep),
    }
    if all(k in cols for k in ("xr", "yr", "thetar")):
        out.update(xr=compact(cols["xr"][keep]), yr=compact(cols["yr"][keep]), thetar=compact(cols["thetar"][keep]))
    if "xd" in cols and "yd" in cols:
        path = minmax_indices(cols["xd"], cols["yd"], max_points=MAX_POINTS // 2)
        out.update(xd=compact(cols["xd"][path]), yd=compact(cols["yd"][path]))
    return out


# --- campaigns -----------------------------------------------------------------------------------------------------

_DISTRIBUTIONS = (
    ("final_position_error_m", "final position error [m]"),
    ("rms_position_error_m", "RMS position error [m]"),
    ("settling_time_s", "2 % settling time [s]"),
    ("time_in_saturation_s", "time in saturation [s]"),
)


def figure_distributions(cols: Mapping[str, np.ndarray], threshold_m: float | None) -> dict[str, Any]:
    """Histograms of the campaign's metrics (lengths on logarithmic bins), the success threshold marked."""
    layout = _grid_layout(f"Distributions over {len(cols['run'])} runs", 2, 2, 620)
    layout["hovermode"] = "closest"
    data, shapes = [], []
    for i, (name, title) in enumerate(_DISTRIBUTIONS):
        axis = "" if i == 0 else str(i + 1)
        values = np.asarray(cols.get(name, np.array([])), dtype=float)
        finite = values[np.isfinite(values)]
        log = name.endswith("_m") and finite.size > 0 and finite.min() > 0 and finite.max() > finite.min()
        if finite.size == 0:
            counts, edges = np.zeros(1), np.array([0.0, 1.0])
        elif log:
            counts, edges = np.histogram(finite, bins=np.geomspace(finite.min(), finite.max(), 41))
        else:
            counts, edges = np.histogram(finite, bins=min(40, max(1, finite.size)))
        # a filled step line over the bin edges: contiguous bins on a logarithmic axis too (bars are not)
        data.append(
            {
                "type": "scatter",
                "mode": "lines",
                "x": compact(edges),
                "y": counts.astype(int).tolist() + [int(counts[-1])],
                "line": {"shape": "hv", "width": 1, "color": "var(--robot)"},
                "fill": "tozeroy",
                "name": title,
                "xaxis": f"x{axis}",
                "yaxis": f"y{axis}",
                "showlegend": False,
                "hovertemplate": "from %{x:.4g}: %{y} runs<extra></extra>",
            }
        )
        missing = values.size - finite.size
        layout[f"xaxis{axis}"] = _axis(
            title + (f" ({missing} runs without a value)" if missing else ""), **({"type": "log"} if log else {})
        )
        layout[f"yaxis{axis}"] = _axis("runs")
        if name == "final_position_error_m" and threshold_m is not None:
            shapes.append(
                {
                    "type": "line",
                    "xref": "x",
                    "x0": threshold_m,
                    "x1": threshold_m,
                    "yref": "y domain",
                    "y0": 0,
                    "y1": 1,
                    "line": {"color": "var(--bad)", "dash": "dash", "width": 1.5},
                }
            )
    layout["shapes"] = shapes
    return {"data": data, "layout": layout}


def figure_success_by_factor(groups: Sequence[tuple[str, list[tuple[str, int, int]]]]) -> dict[str, Any]:
    """Success rate against each factor of the campaign: one bar per level, ``successes/runs`` on it."""
    layout = _grid_layout("Success rate against each factor", 1, len(groups), 400)
    layout["hovermode"] = "closest"
    data = []
    for i, (factor, levels) in enumerate(groups):
        axis = "" if i == 0 else str(i + 1)
        rates = [ok / n if n else None for _, ok, n in levels]
        data.append(
            {
                "type": "bar",
                "x": [plot_text(name) for name, _, _ in levels],
                "y": compact(rates),
                "text": [f"{ok}/{n}" for _, ok, n in levels],
                "textposition": "outside",
                "cliponaxis": False,
                "marker": {"color": "var(--robot)"},
                "xaxis": f"x{axis}",
                "yaxis": f"y{axis}",
                "showlegend": False,
                "hovertemplate": "%{x}: %{y:.3f} (%{text} runs)<extra></extra>",
            }
        )
        layout[f"xaxis{axis}"] = _axis(factor, type="category")
        layout[f"yaxis{axis}"] = _axis("success rate" if i == 0 else "", range=[0, 1.12])
    return {"data": data, "layout": layout}
