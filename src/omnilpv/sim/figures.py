"""Figures like the paper's Figs. 2-5, written as PNG and SVG."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FigureError, OmnilpvError
from ..io import atomic_write
from ..lpv.regions import CirclePartition
from .simulate import Result

__all__ = [
    "pyplot",
    "finish_plane",
    "figure_polytopes",
    "figure_paths",
    "figure_errors",
    "figure_inputs",
    "save_figure",
    "paper_figures",
]


def pyplot():
    """``matplotlib.pyplot`` on the file-only Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, never a window
    import matplotlib.pyplot as plt

    return plt


def finish_plane(ax, *, xlabel: str, ylabel: str, title: str | None = None, legend_loc: str = "best") -> None:
    """Common look of the planar figures: labels with units, equal axes, a light grid, a legend."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc=legend_loc, fontsize=8)
    if title:
        ax.set_title(title)


#: What matplotlib raises on data it cannot draw (limits of inf, an image too large, ticks of 1e308).
_DRAWING_FAILURES = (ValueError, OverflowError, RuntimeError, ArithmeticError, np.linalg.LinAlgError)


def _figure_error(what: str, exc: BaseException) -> FigureError:
    return FigureError(
        f"{what} could not be drawn ({type(exc).__name__}: {' '.join(str(exc).split())}); "
        "the files written before it are complete"
    )


@contextmanager
def _drawing(fig, what: str) -> Iterator[None]:
    """matplotlib's failures while rendering as one :class:`FigureError` naming the figure;
    the figure is closed either way."""
    try:
        yield
    except OmnilpvError:
        raise
    except _DRAWING_FAILURES as exc:
        raise _figure_error(what, exc) from None
    finally:
        pyplot().close(fig)


def _draws(what: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A figure function whose matplotlib failures (e.g. in ``tight_layout``) are a :class:`FigureError`;
    the figures it opened are closed then."""

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def inner(*args: Any, **kwargs: Any) -> Any:
            plt = pyplot()
            before = set(plt.get_fignums())
            try:
                return fn(*args, **kwargs)
            except BaseException as exc:  # Ctrl-C included: no half-made figure stays open
                for number in set(plt.get_fignums()) - before:
                    plt.close(number)
                if isinstance(exc, _DRAWING_FAILURES) and not isinstance(exc, OmnilpvError):
                    raise _figure_error(what, exc) from None
                raise

        return inner

    return wrap


def save_figure(fig, path_stem: str | Path) -> list[Path]:
    """Save ``fig`` as ``<stem>.png`` and ``<stem>.svg`` (atomically) and close it."""
    stem = Path(path_stem)
    written = []
    with _drawing(fig, f"figure {stem.name!r}"):
        for ext in ("png", "svg"):

            def save(p: Path, ext: str = ext) -> None:
                fig.savefig(p, format=ext, dpi=150, bbox_inches="tight")

            written.append(atomic_write(stem.with_suffix(f".{ext}"), save))
    return written


@_draws("Fig. 2 (polytopes)")
def figure_polytopes(partition: CirclePartition | None = None):
    """Fig. 2: the unit circle of ``(sin theta, cos theta)``, the single polytope and the switching polygons."""
    plt = pyplot()
    partition = CirclePartition.sectors_of(4) if partition is None else partition
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    a = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.sin(a), np.cos(a), "b-", lw=2, label="admissible (sin θ, cos θ)")
    square = CirclePartition.single().sectors[0].polygon.vertices
    ax.plot(*np.vstack([square, square[:1]]).T, "k-.", lw=1.5, label="polytopic LPV (contains the origin)")
    for k, sector in enumerate(partition.sectors):
        v = sector.polygon.vertices
        ax.plot(*np.vstack([v, v[:1]]).T, "r--", lw=1.2, label="switching LPV regions" if k == 0 else None)
    ax.plot(0, 0, "kx", ms=8, label="B loses rank (40)")
    finish_plane(
        ax,
        xlabel="ϑ4 = sin θ [-]",
        ylabel="ϑ5 = cos θ [-]",
        legend_loc="lower left",
        title="Fig. 2: polytopic and switching polytopic approximations",
    )
    return fig


@_draws("Fig. 3 (paths)")
def figure_paths(result: Result):
    """Fig. 3: desired, reference-model and robot paths in the plane."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(result.desired[:, 0], result.desired[:, 1], "k-", lw=2.5, label="desired")
    ax.plot(result.qr[:, 0], result.qr[:, 2], "r--", lw=1.5, label="reference model")
    ax.plot(result.q[:, 0], result.q[:, 2], "b-", lw=1.2, label="robot")
    ax.plot(result.q[0, 0], result.q[0, 2], "bo", ms=5)
    finish_plane(ax, xlabel="x [m]", ylabel="y [m]", title="Fig. 3: tracking of the desired trajectory")
    return fig


_ERROR_LABELS = (
    "e1 = x_r - x [m]",
    "e2 = vx_r - vx [m/s]",
    "e3 = y_r - y [m]",
    "e4 = vy_r - vy [m/s]",
    "e5 = θ_r - θ [rad]",
    "e6 = ω_r - ω [rad/s]",
)


@_draws("Fig. 4 (errors)")
def figure_errors(result: Result):
    """Fig. 4: the six tracking errors."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(9, 7), sharex=True)
    e = result.errors
    for i, ax in enumerate(axes.T.ravel()):
        ax.plot(result.t, e[:, i], "b-", lw=1)
        ax.set_ylabel(_ERROR_LABELS[i], fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 4: tracking errors")
    fig.tight_layout()
    return fig


@_draws("Fig. 5 (inputs)")
def figure_inputs(result: Result, u_max: float):
    """Fig. 5: the motor voltages, one panel per wheel, with the saturation limits."""
    plt = pyplot()
    n = int(result.u.shape[1])
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.75 * n), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for j, ax in enumerate(axes):
        ax.plot(result.t, result.u[:, j], "b-", lw=1, label="applied u")
        ax.plot(result.t, result.ur[:, j], "g:", lw=1, label="feedforward u^r")
        for level in (-u_max, u_max):
            ax.axhline(level, color="r", ls="--", lw=0.8)
        ax.set_ylabel(f"u{j} [V]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Fig. 5: control inputs (saturation at ±{u_max:g} V)")
    fig.tight_layout()
    return fig


def paper_figures(result: Result, partition: CirclePartition, u_max: float, out_dir: str | Path) -> list[Path]:
    """Write Figs. 2-5 into ``out_dir`` as PNG and SVG."""
    out = Path(out_dir)
    written: list[Path] = []
    written += save_figure(figure_polytopes(partition), out / "fig2_polytopes")
    written += save_figure(figure_paths(result), out / "fig3_paths")
    written += save_figure(figure_errors(result), out / "fig4_errors")
    written += save_figure(figure_inputs(result, u_max), out / "fig5_inputs")
    return written


def animate_run(
    result: Result,
    half_width: float,
    path: str | Path,
    *,
    frames: int = 80,
    fps: int = 10,
    wheels: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """A GIF of the robot body and its wheels following the path (drawn to scale).

    ``half_width`` is the distance ``d`` from the centre to the wheels [m] (the paper's "+" of four wheels);
    ``wheels``, the positions ``(N, 2)`` and drive directions ``(N, 2)`` of a base of its own, each wheel
    drawn where it is, along its drive direction.
    """
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    idx = np.linspace(0, len(result.t) - 1, frames).astype(int)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(result.desired[:, 0], result.desired[:, 1], "k-", lw=1.5, label="desired")
    (trail,) = ax.plot([], [], "b-", lw=1, label="robot")
    (body,) = ax.plot([], [], "b-", lw=1.5)
    n_wheels = 4 if wheels is None else len(wheels[0])
    wheel_lines = [ax.plot([], [], "r-", lw=3)[0] for _ in range(n_wheels)]
    (front,) = ax.plot([], [], "g-", lw=1.5)
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=8)
    xs = np.concatenate([result.desired[:, 0], result.q[:, 0]])
    ys = np.concatenate([result.desired[:, 1], result.q[:, 2]])
    pad = 3 * half_width + 0.1
    with _drawing(fig, f"animation {Path(path).name!r}"):
        ax.set_xlim(xs.min() - pad, xs.max() + pad)
        ax.set_ylim(ys.min() - pad, ys.max() + pad)
    finish_plane(ax, xlabel="x [m]", ylabel="y [m]", legend_loc="lower right")
    d = half_width
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * d
    # wheels 1, 3 on the front axis (rolling along it), wheels 0, 2 on the normal: the "+" layout
    if wheels is None:
        wheel_segments = [
            np.array([[-0.4 * d, d], [0.4 * d, d]]),
            np.array([[d, -0.4 * d], [d, 0.4 * d]]),
            np.array([[-0.4 * d, -d], [0.4 * d, -d]]),
            np.array([[-d, -0.4 * d], [-d, 0.4 * d]]),
        ]
    else:  # each wheel a segment along its drive direction, centred where it touches the ground
        wheel_segments = [np.array([p - 0.4 * d * u, p + 0.4 * d * u]) for p, u in zip(*wheels, strict=True)]

    def draw(k: int):
        i = idx[k]
        x, y, th = result.q[i, 0], result.q[i, 2], result.q[i, 4]
        rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        place = lambda pts: pts @ rot.T + np.array([x, y])  # noqa: E731
        body.set_data(*place(square).T)
        for w, seg in zip(wheel_lines, wheel_segments, strict=True):
            w.set_data(*place(seg).T)
        front.set_data(*place(np.array([[0, 0], [1.5 * d, 0]])).T)
        trail.set_data(result.q[: i + 1, 0], result.q[: i + 1, 2])
        label.set_text(f"t = {result.t[i]:.1f} s")
        return [body, trail, front, label, *wheel_lines]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    with _drawing(fig, f"animation {Path(path).name!r}"):
        return atomic_write(Path(path), lambda p: anim.save(p, writer=PillowWriter(fps=fps)))
