"""Animations of rollouts: the cart (or wheel) and the pendulum, several designs side by side, as GIF.

The 000 document shows its results as videos; :func:`animate` renders any
single rollouts the same way, one panel per design, through matplotlib's
animation machinery and its Pillow writer (Pillow comes with matplotlib).
:func:`save_trajectory` / :func:`load_trajectory` keep a rollout with its
plant on disk, so ``pendjax animate FILE.npz ...`` can render it later.

Drawing conventions (the physics' own, see :class:`~pendjax.plants.CartPole`
and :class:`~pendjax.plants.ReactionWheel`): θ = 0 is upright, the rod's
centre of mass is at ``(x + l sin θ, l cos θ)``; the rod is drawn from the
pivot to twice that distance (a uniform rod's length) and the wheel of 004
is drawn at the centre-of-mass distance, with a spoke at its angle θ_r.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .io import _atomic_write
from .plants import CartPole, ReactionWheel

__all__ = ["animate", "save_trajectory", "load_trajectory"]

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")


def _single(traj, name):
    ts, xs, us = (np.asarray(a, dtype=float) for a in (traj.ts, traj.xs, traj.us))
    if ts.ndim != 1 or xs.ndim != 2 or xs.shape[0] != ts.shape[0]:
        raise ValueError(f"{name}: expected one rollout (ts (T+1,), xs (T+1, n)), got ts {ts.shape}, xs {xs.shape}; "
                         "index a batch first, e.g. jax.tree.map(lambda a: a[0], traj)")
    if us.ndim == 1:
        us = us[:, None]
    return ts, xs, us


def animate(
    trajectories: Sequence,
    plants,
    labels: Sequence[str],
    path,
    *,
    fps: int = 20,
    speed: float = 1.0,
    duration: Optional[float] = None,
    title: Optional[str] = None,
    input_label: str = "u",
    dpi: int = 72,
) -> Path:
    """Render rollouts side by side as an animated GIF.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Single rollouts (no batch axis), drawn in one panel each.
    plants : Plant or sequence of Plant
        The plant of each rollout (or one for all): a
        :class:`~pendjax.plants.CartPole` or :class:`~pendjax.plants.ReactionWheel`.
    labels : sequence of str
        Panel titles, one per rollout.
    path : str or Path
        Output file; must end in ``.gif``.
    fps : int
        Frames per second of the GIF.
    speed : float
        Playback speed (2 = twice real time).
    duration : float, optional
        Simulated seconds to show (default: the longest rollout).
    title : str, optional
        Figure title.
    input_label : str
        Name and unit of the input, shown per panel (e.g. ``"F [N]"``).
    dpi : int
        Resolution; the default keeps a 3-panel GIF near a megabyte.

    Returns
    -------
    Path
        The written file.
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {str(path)!r}")
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("trajectories is empty")
    plants = list(plants) if isinstance(plants, (list, tuple)) else [plants] * len(trajectories)
    labels = list(labels)
    if len(plants) != len(trajectories) or len(labels) != len(trajectories):
        raise ValueError(f"need one plant and one label per trajectory: got {len(trajectories)} trajectories, "
                         f"{len(plants)} plants, {len(labels)} labels")
    for i, p in enumerate(plants):
        if not isinstance(p, (CartPole, ReactionWheel)):
            raise ValueError(f"plants[{i}]: can draw CartPole or ReactionWheel, got {type(p).__name__}")
    if not (isinstance(fps, int) and fps >= 1):
        raise ValueError(f"fps must be a positive integer, got {fps!r}")
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed!r}")
    data = [_single(t, f"trajectories[{i}]") for i, t in enumerate(trajectories)]
    t_end = duration if duration is not None else max(d[0][-1] - d[0][0] for d in data)
    frame_times = np.arange(0.0, t_end + 1e-12, speed / fps)

    n = len(data)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(3.2 * n, 3.3), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, squeeze=False)[0]
    if title:
        fig.suptitle(title, fontsize=10)
    artists = []
    for k, (ax, (ts, xs, us), plant, label) in enumerate(zip(axes, data, plants, labels)):
        colour = _COLOURS[k % len(_COLOURS)]
        ax.set_title(label, fontsize=9)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=7)
        if isinstance(plant, CartPole):
            rod = 2.0 * float(plant.l)
            x = xs[:, 0]
            # A window of fixed width; it follows the cart only if the cart would leave it.
            span = min(max(1.3 * rod, float(np.max(np.abs(x))) + 1.2 * rod), 3.0 * rod)
            ax.set_xlim(-span, span)
            ax.set_ylim(-0.7 * span, 1.0 * span)
            ax.axhline(0.0, color="0.6", lw=1)
            ax.set_xlabel("cart position x [m]", fontsize=8)
            w, h = 0.5 * rod, 0.25 * rod
            cart = ax.add_patch(Rectangle((0, 0), w, h, color="0.35"))
            (line,) = ax.plot([], [], color=colour, lw=3, solid_capstyle="round")
            follow = float(np.max(np.abs(x))) + 0.5 * w > span
            parts = {"kind": "cart", "cart": cart, "line": line, "rod": rod, "w": w, "h": h, "ax": ax,
                     "span": span, "follow": follow}
        else:
            # 004's parameters fix only m l, not l: drawn with unit rod length, no axes scale.
            r = 1.0
            ax.set_xlim(-1.6 * r, 1.6 * r)
            ax.set_ylim(-1.6 * r, 1.6 * r)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{label}\n(drawn not to scale)", fontsize=9)
            ax.plot([0], [0], "ko", ms=4)
            (line,) = ax.plot([], [], color=colour, lw=3, solid_capstyle="round")
            wheel = ax.add_patch(Circle((0, 0), 0.3 * r, fill=False, lw=2, color="0.3"))
            (spoke,) = ax.plot([], [], color="0.3", lw=1.5)
            parts = {"kind": "wheel", "line": line, "wheel": wheel, "spoke": spoke, "r": r}
        parts["text"] = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=7, family="monospace")
        parts["data"] = (ts, xs, us)
        parts["angle_index"] = plant.angle_index
        artists.append(parts)

    def draw(t_frame):
        for parts in artists:
            ts, xs, us = parts["data"]
            i = int(min(np.searchsorted(ts - ts[0], t_frame), len(ts) - 1))
            x = xs[i]
            u = us[min(i, len(us) - 1)]
            theta = x[parts["angle_index"]]
            if parts["kind"] == "cart":
                c, rod = x[0], parts["rod"]
                parts["cart"].set_xy((c - parts["w"] / 2, -parts["h"] / 2))
                parts["line"].set_data([c, c + rod * np.sin(theta)], [0.0, rod * np.cos(theta)])
                if parts["follow"]:
                    parts["ax"].set_xlim(c - parts["span"], c + parts["span"])
            else:
                r = parts["r"]
                tip = (r * np.sin(theta), r * np.cos(theta))
                parts["line"].set_data([0.0, tip[0]], [0.0, tip[1]])
                parts["wheel"].set_center(tip)
                phi = x[1]
                parts["spoke"].set_data([tip[0], tip[0] + 0.3 * r * np.sin(phi)],
                                        [tip[1], tip[1] + 0.3 * r * np.cos(phi)])
            deg = np.rad2deg((theta + np.pi) % (2 * np.pi) - np.pi)
            parts["text"].set_text(f"t = {ts[i] - ts[0]:5.2f} s\nθ = {deg:6.1f}°\n{input_label} = {u[0]:+.3g}")

    # Lay out once, then freeze: constrained layout on every frame triples the rendering time.
    fig.canvas.draw()
    fig.set_layout_engine("none")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.gif")
    # The writer directly, not FuncAnimation.save: that renders every frame twice.
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, tmp, dpi):
        for t_frame in frame_times:
            draw(t_frame)
            writer.grab_frame()
    tmp.replace(path)
    return path


def _plant_record(plant) -> dict:
    import dataclasses

    fields = {f.name: np.asarray(getattr(plant, f.name)).tolist() for f in dataclasses.fields(plant)}
    return {"type": type(plant).__name__, "fields": fields}


def save_trajectory(path, traj, plant, label: str = "") -> Path:
    """Save one rollout with its plant (type and parameters) and a label as ``.npz``, atomically."""
    import io as _io

    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"path must end in .npz, got {str(path)!r}")
    ts, xs, us = _single(traj, "traj")
    buf = _io.BytesIO()
    np.savez(buf, ts=ts, xs=xs, us=us, meta=np.array(json.dumps({"plant": _plant_record(plant), "label": label})))
    _atomic_write(path, buf.getvalue())
    return path


def load_trajectory(path):
    """Read a file written by :func:`save_trajectory`: ``(trajectory, plant, label)``."""
    from .sim import Trajectory

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            ts, xs, us, meta = f["ts"], f["xs"], f["us"], json.loads(str(f["meta"]))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (KeyError, ValueError, OSError) as e:
        raise ValueError(f"{path}: not a pendjax trajectory file ({e})") from None
    kinds = {"CartPole": CartPole, "ReactionWheel": ReactionWheel}
    record = meta["plant"]
    if record.get("type") not in kinds:
        raise ValueError(f"{path}: unknown plant type {record.get('type')!r}")
    import dataclasses

    cls = kinds[record["type"]]
    names = {f.name for f in dataclasses.fields(cls)}
    plant = cls(**{k: v for k, v in record["fields"].items() if k in names})
    return Trajectory(ts=ts, xs=xs, us=us), plant, meta.get("label", "")
