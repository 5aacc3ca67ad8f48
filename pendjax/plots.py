"""Matplotlib figures (Agg-safe: functions return figures and never call ``show``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pathlib import Path

    from jax.typing import ArrayLike
    from matplotlib.figure import Figure

__all__ = ["plot_rollouts", "plot_basin", "plot_outcome_histogram", "plot_diagnosis", "save_figure"]

_UNITS = {
    "x": "m",
    "theta": "rad",
    "x_dot": "m/s",
    "theta_dot": "rad/s",
    "theta_p": "rad",
    "theta_r": "rad",
    "theta_p_dot": "rad/s",
    "theta_r_dot": "rad/s",
    "theta1": "rad",
    "theta2": "rad",
    "theta1_dot": "rad/s",
    "theta2_dot": "rad/s",
}


def _figure(nrows, ncols, size):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def plot_rollouts(
    traj: Any,
    plant: Any,
    labels: Sequence[str],
    *,
    title: str | None = None,
    input_label: str = "u",
    input_limit: float | None = None,
    second_state: int | None = None,
    angle_range_deg: tuple[float, float] | None = None,
    second_range: tuple[float, float] | None = None,
) -> Figure:
    """Pendulum angle, one more state and the input against time for a batch of rollouts.

    Parameters
    ----------
    traj : Trajectory
        Batched: ``xs`` (B, T+1, n), ``us`` (B, T, m), ``ts`` (B, T+1) or (T+1,).
    plant : plant
        For the state names and the angles (every angle of the plant is
        drawn in the top panel, one line style per angle).
    labels : sequence of str
        One legend entry per rollout.
    title : str, optional
    input_label : str
        Axis label of the input, with its unit (e.g. ``"F [N]"``).
    input_limit : float, optional
        Draw the actuator limit ``±input_limit``.
    second_state : int, optional
        Index of the state in the middle panel (default: the first position
        that is not the angle).
    angle_range_deg, second_range : (float, float), optional
        Fix the vertical range of the angle and middle panels, so that a few
        diverging rollouts do not flatten the others (they leave the axes).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .plants.base import describe

    xs, us = np.asarray(traj.xs), np.asarray(traj.us)
    ts = np.asarray(traj.ts)
    if xs.ndim == 2:
        xs, us, ts = xs[None], us[None], ts[None]
    ts = np.broadcast_to(ts, xs.shape[:2])
    if len(labels) != xs.shape[0]:
        raise ValueError(f"labels: need {xs.shape[0]} labels, got {len(labels)}")
    info = describe(plant)
    angles = info.angle_indices or (0,)
    n_q = info.state_dim // 2
    if second_state is not None:
        other = second_state
    else:
        positions = [i for i in range(max(n_q, 1)) if i not in angles]
        other = positions[0] if positions else (info.rate_indices[0] if info.rate_indices else 0)
    names = getattr(plant, "state_names", None) or tuple(f"x{i}" for i in range(info.state_dim))
    fig, axes = _figure(3, 1, (7.0, 7.5))
    ax_th, ax_x, ax_u = axes[:, 0]
    styles = ("-", "--", ":", "-.")
    for i, label in enumerate(labels):
        colour = f"C{i % 10}"
        for k, ia in enumerate(angles):
            ax_th.plot(
                ts[i],
                np.rad2deg(xs[i, :, ia]),
                styles[k % len(styles)],
                color=colour,
                lw=1.2,
                label=label if k == 0 else None,
            )
        ax_x.plot(ts[i], xs[i, :, other], color=colour, lw=1.2)
        ax_u.plot(ts[i, :-1], us[i, :, 0], color=colour, lw=1.0)
    angle_names = ", ".join(names[ia] + (f" ({styles[k]})" if len(angles) > 1 else "") for k, ia in enumerate(angles))
    ax_th.set_ylabel(f"{angle_names} [deg]")
    ax_x.set_ylabel(f"{names[other]} [{_UNITS.get(names[other], '')}]")
    ax_u.set_ylabel(input_label)
    ax_u.set_xlabel("t [s]")
    if input_limit is not None:
        for s in (-1, 1):
            ax_u.axhline(s * input_limit, color="0.4", ls="--", lw=0.8)
    if angle_range_deg is not None:
        ax_th.set_ylim(*angle_range_deg)
    if second_range is not None:
        ax_x.set_ylim(*second_range)
    for ax in (ax_th, ax_x, ax_u):
        ax.grid(True, alpha=0.3)
    ax_th.legend(fontsize=8, ncol=min(4, len(labels)))
    if title:
        fig.suptitle(title)
    return fig


def plot_basin(result: Any, *, title: str | None = None, label: str = "recovers") -> Figure:
    """A basin of attraction (:class:`~pendjax.robust.BasinResult`) as a filled map over (θ, θ̇)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    fig, axes = _figure(1, 1, (6.0, 4.6))
    ax = axes[0, 0]
    ax.pcolormesh(
        np.rad2deg(result.theta),
        result.theta_dot,
        result.success.astype(float),
        cmap=ListedColormap(["#f2d7d5", "#2e86c1"]),
        vmin=0,
        vmax=1,
        shading="nearest",
    )
    ax.set_xlabel("initial θ [deg]")
    ax.set_ylabel("initial θ̇ [rad/s]")
    ax.legend(
        handles=[Patch(color="#2e86c1", label=label), Patch(color="#f2d7d5", label="falls")],
        loc="upper right",
        fontsize=8,
    )
    ax.set_title(
        title or f"basin: {100 * result.area_fraction:.1f}% of the grid, area {result.area:.3g} rad²/s", fontsize=10
    )
    return fig


def plot_outcome_histogram(itae: ArrayLike, success: ArrayLike, *, title: str | None = None) -> Figure:
    """Histogram of a Monte Carlo's ITAE, recovered and failed cases stacked (log-spaced bins)."""
    itae, success = np.asarray(itae, float), np.asarray(success, bool)
    finite = np.isfinite(itae) & (itae > 0)
    fig, axes = _figure(1, 1, (6.0, 3.8))
    ax = axes[0, 0]
    if finite.any():
        bins = np.geomspace(itae[finite].min(), itae[finite].max() * 1.0001, 40)
        ax.hist(
            [itae[finite & success], itae[finite & ~success]],
            bins=bins,
            stacked=True,
            label=[f"recovers ({success.sum()})", f"falls ({(~success).sum()})"],
            color=["#2e86c1", "#e74c3c"],
        )
        ax.set_xscale("log")
    ax.set_xlabel("ITAE of θ [rad s²]")
    ax.set_ylabel("plants")
    ax.legend(fontsize=8)
    ax.set_title(title or f"{100 * success.mean():.1f}% recover", fontsize=10)
    return fig


def plot_diagnosis(diagnosis: Any, *, title: str | None = None) -> Figure:
    """A gradient diagnosis (:class:`~pendjax.tune.Diagnosis`): norm and SNR against the horizon, the
    finite-difference agreement, and the smooth–hard gap against the surrogate sharpness."""
    d = diagnosis
    n_panels = 3 if d.sharpness else 2
    fig, axes = _figure(1, n_panels, (4.0 * n_panels, 3.4))
    hs = [r["horizon"] for r in d.horizons]
    ax = axes[0, 0]
    ax.semilogy(hs, [r["grad_norm"] for r in d.horizons], "o-", color="#1f77b4", label="gradient norm")
    ax.set_xlabel("horizon [s]")
    ax.set_ylabel("gradient norm (mean over draws)", color="#1f77b4")
    twin = ax.twinx()
    twin.semilogy(hs, [max(r["snr"], 1e-3) for r in d.horizons], "s--", color="#d62728", label="SNR")
    twin.axhline(1.0, color="#d62728", lw=0.8, ls=":")
    twin.set_ylabel("SNR across draws", color="#d62728")
    if d.useful_horizon is not None:
        ax.axvline(d.useful_horizon, color="0.4", lw=0.8, ls="--")
    ax.set_title("gradient against the horizon", fontsize=10)
    ax.grid(alpha=0.3)
    ax = axes[0, 1]
    ax.semilogy(hs, [max(r["fd_error"], 1e-16) for r in d.horizons], "o-", color="#2ca02c")
    ax.axhline(0.1, color="0.4", lw=0.8, ls=":")
    ax.set_xlabel("horizon [s]")
    ax.set_ylabel("|analytic - finite difference| / |.|")
    ax.set_title("agreement with finite differences", fontsize=10)
    ax.grid(alpha=0.3)
    if d.sharpness:
        ax = axes[0, 2]
        rel = [abs(r["gap"]) / max(abs(r["hard"]), 1e-300) for r in d.sharpness]
        ax.loglog([r["sharpness"] for r in d.sharpness], rel, "o-", color="#9467bd")
        ax.set_xlabel("surrogate sharpness")
        ax.set_ylabel("|smooth - hard| / hard objective")
        ax.set_title("smooth-hard gap", fontsize=10)
        ax.grid(alpha=0.3, which="both")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Save a figure atomically (PNG unless the suffix names another format), creating the folder.

    The same as :func:`pendjax.storage.save_figure`: an interrupted save
    leaves the previous file, never half a PNG.
    """
    from .storage import save_figure as _save

    return _save(fig, path, dpi=dpi)
