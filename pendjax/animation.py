"""Animations of rollouts: the cart (or wheel) and the pendulum, several designs side by side, as GIF.

The 000 document shows its results as videos; :func:`animate` renders any
single rollouts the same way, one panel per design, through matplotlib's
animation machinery and its Pillow writer (Pillow comes with matplotlib).
:func:`save_trajectory` / :func:`load_trajectory` keep a rollout with its
plant on disk, so ``pendjax animate FILE.npz ...`` can render it later.

Any plant with a ``sketch(x)`` method can be drawn. It returns the geometry
of one state: ``points`` (k, 2), the chain of joints from the pivot to the
tip in m; ``cart``, the cart's position (or ``None``); ``wheel``, the angle
of a wheel at the tip (or ``None``); ``length``, a typical size for the
axes; and ``to_scale``. The plants' own conventions: θ = 0 is upright, a
cart-pole's rod is drawn to twice its centre-of-mass distance, 004's wheel
pendulum with unit length (its parameters fix only ``m l``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .plants import CartPole, DoublePendulumCart, ReactionWheel
from .plants.base import describe
from .storage import _atomic_write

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
    plants : plant or sequence of plants
        The plant of each rollout (or one for all); each must have a
        ``sketch(x)`` method (see the module's description).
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

    from .storage import writable_folder

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {str(path)!r}")
    writable_folder(path.parent, "path")
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("trajectories is empty")
    plants = list(plants) if isinstance(plants, (list, tuple)) else [plants] * len(trajectories)
    labels = list(labels)
    if len(plants) != len(trajectories) or len(labels) != len(trajectories):
        raise ValueError(f"need one plant and one label per trajectory: got {len(trajectories)} trajectories, "
                         f"{len(plants)} plants, {len(labels)} labels")
    for i, p in enumerate(plants):
        if not callable(getattr(p, "sketch", None)):
            raise ValueError(f"plants[{i}]: {type(p).__name__} has no sketch(x) method, so it cannot be drawn")
    if isinstance(fps, (bool, np.bool_)) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be a positive integer, got {fps!r}")
    if not _positive(speed):
        raise ValueError(f"speed must be positive, got {speed!r}")
    if duration is not None and not _positive(duration):
        raise ValueError(f"duration must be a positive number of seconds or None, got {duration!r}")
    if isinstance(dpi, (bool, np.bool_)) or not isinstance(dpi, (int, np.integer)) or dpi < 1:
        raise ValueError(f"dpi must be a positive integer, got {dpi!r}")
    for i, label in enumerate(labels):
        if not isinstance(label, str):
            raise ValueError(f"labels[{i}] must be a string, got {type(label).__name__} {label!r}")
    if title is not None and not isinstance(title, str):
        raise ValueError(f"title must be a string or None, got {type(title).__name__}")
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
        idx = np.minimum(np.searchsorted(ts - ts[0], frame_times), len(ts) - 1)
        geoms = [plant.sketch(xs[i]) for i in idx]
        size = float(geoms[0]["length"])
        carts = np.array([g["cart"] for g in geoms]) if geoms[0]["cart"] is not None else None
        if geoms[0]["to_scale"]:
            reach = float(np.max(np.abs(carts))) if carts is not None else 0.0
            # A window of fixed width; it follows the cart only if the cart would leave it.
            span = min(max(1.3 * size, reach + 1.2 * size), 3.0 * size)
            ax.set_xlim(-span, span)
            ax.set_ylim(-1.0 * span if carts is None else -0.7 * span, 1.0 * span)
            ax.set_xlabel("x [m]", fontsize=8)
        else:
            span = 1.6 * size
            ax.set_xlim(-span, span)
            ax.set_ylim(-span, span)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{label}\n(drawn not to scale)", fontsize=9)
        parts = {"geoms": geoms, "idx": idx, "span": span, "ax": ax, "follow": False}
        if carts is not None:
            ax.axhline(0.0, color="0.6", lw=1)
            w, h = 0.5 * size / max(1, len(geoms[0]["points"]) - 1), 0.25 * size / max(1, len(geoms[0]["points"]) - 1)
            parts.update(cart=ax.add_patch(Rectangle((0, 0), w, h, color="0.35")), w=w, h=h,
                         follow=float(np.max(np.abs(carts))) + 0.5 * w > span)
        else:
            ax.plot([0], [0], "ko", ms=4)
        (parts["line"],) = ax.plot([], [], color=colour, lw=3, solid_capstyle="round", marker="o", ms=3)
        if geoms[0]["wheel"] is not None:
            parts["wheel"] = ax.add_patch(Circle((0, 0), 0.3 * size, fill=False, lw=2, color="0.3"))
            (parts["spoke"],) = ax.plot([], [], color="0.3", lw=1.5)
            parts["radius"] = 0.3 * size
        parts["text"] = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=7, family="monospace")
        parts["data"] = (ts, xs, us)
        info = describe(plant)
        parts["angles"] = info.angle_indices
        parts["names"] = getattr(plant, "state_names", None)
        artists.append(parts)

    def draw(frame):
        for parts in artists:
            ts, xs, us = parts["data"]
            i = int(parts["idx"][frame])
            g = parts["geoms"][frame]
            x = xs[i]
            u = us[min(i, len(us) - 1)]
            pts = np.asarray(g["points"])
            parts["line"].set_data(pts[:, 0], pts[:, 1])
            if "cart" in parts:
                parts["cart"].set_xy((g["cart"] - parts["w"] / 2, -parts["h"] / 2))
                if parts["follow"]:
                    parts["ax"].set_xlim(g["cart"] - parts["span"], g["cart"] + parts["span"])
            if "wheel" in parts:
                tip, r, phi = pts[-1], parts["radius"], g["wheel"]
                parts["wheel"].set_center(tuple(tip))
                parts["spoke"].set_data([tip[0], tip[0] + r * np.sin(phi)], [tip[1], tip[1] + r * np.cos(phi)])
            lines = [f"t = {ts[i] - ts[0]:5.2f} s"]
            for j, ia in enumerate(parts["angles"]):
                name = "θ" if len(parts["angles"]) == 1 else f"θ{j + 1}"
                lines.append(f"{name} = {np.rad2deg((x[ia] + np.pi) % (2 * np.pi) - np.pi):6.1f}°")
            lines.append(f"{input_label} = {u[0]:+.3g}")
            parts["text"].set_text("\n".join(lines))

    # Lay out once, then freeze: constrained layout on every frame triples the rendering time.
    fig.canvas.draw()
    fig.set_layout_engine("none")
    # A temporary name of this process's own, renamed over the result: a reader (or a second animate to the
    # same path) never sees half a GIF. Pillow opens it plainly, so it has the user's normal file mode.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.gif")
    # The writer directly, not FuncAnimation.save: that renders every frame twice.
    writer = PillowWriter(fps=fps)
    try:
        with writer.saving(fig, tmp, dpi):
            for frame in range(len(frame_times)):
                draw(frame)
                writer.grab_frame()
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _positive(v) -> bool:
    import math
    import numbers

    return not isinstance(v, (bool, np.bool_)) and isinstance(v, (numbers.Real, np.floating, np.integer)) \
        and math.isfinite(float(v)) and float(v) > 0


def _plant_record(plant) -> dict:
    import dataclasses

    if not dataclasses.is_dataclass(plant) or isinstance(plant, type):
        raise ValueError(f"plant must be a dataclass plant (its fields are what is saved), got {type(plant).__name__}")
    try:
        fields = {f.name: np.asarray(getattr(plant, f.name)).tolist() for f in dataclasses.fields(plant)}
        json.dumps(fields)
    except (TypeError, ValueError):
        raise ValueError(f"plant: {type(plant).__name__} has a field that is not a number or array, so it cannot "
                         "be saved") from None
    return {"type": type(plant).__name__, "fields": fields}


def save_trajectory(path, traj, plant, label: str = "") -> Path:
    """Save one rollout with its plant (type and parameters) and a label as ``.npz``, atomically."""
    import io as _io

    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"path must end in .npz, got {str(path)!r}")
    if not isinstance(label, str):
        raise ValueError(f"label must be a string, got {type(label).__name__}")
    ts, xs, us = _single(traj, "traj")
    buf = _io.BytesIO()
    np.savez(buf, ts=ts, xs=xs, us=us, meta=np.array(json.dumps({"plant": _plant_record(plant), "label": label})))
    _atomic_write(path, buf.getvalue())
    return path


def load_trajectory(path, plant_types=()):
    """Read a file written by :func:`save_trajectory`: ``(trajectory, plant, label)``.

    pendjax's plants are rebuilt by their type name; pass a user's plant
    classes (dataclasses) in ``plant_types`` to rebuild those too.
    """
    from .sim import Trajectory

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            ts, xs, us, meta = f["ts"], f["xs"], f["us"], json.loads(str(f["meta"]))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder, not a trajectory file") from None
    except Exception as e:  # zipfile, truncation, JSON, missing keys: all mean it is not a file we wrote
        raise ValueError(f"{path}: not a pendjax trajectory file, or truncated ({type(e).__name__}: {e})") from None
    kinds = {cls.__name__: cls for cls in (CartPole, ReactionWheel, DoublePendulumCart, *plant_types)}
    record = meta.get("plant") if isinstance(meta, dict) else None
    if not isinstance(record, dict) or not isinstance(record.get("fields"), dict):
        raise ValueError(f"{path}: not a pendjax trajectory file (no plant record)")
    if record.get("type") not in kinds:
        raise ValueError(f"{path}: unknown plant type {record.get('type')!r}; pass its class in plant_types")
    import dataclasses

    cls = kinds[record["type"]]
    names = {f.name for f in dataclasses.fields(cls)}
    try:
        plant = cls(**{k: v for k, v in record["fields"].items() if k in names})
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: its {record['type']} record does not match the class ({e})") from None
    if ts.ndim != 1 or xs.ndim != 2 or xs.shape[0] != ts.shape[0] or us.shape[0] not in (ts.shape[0] - 1, ts.shape[0]):
        raise ValueError(f"{path}: inconsistent trajectory arrays (ts {ts.shape}, xs {xs.shape}, us {us.shape})")
    return Trajectory(ts=ts, xs=xs, us=us), plant, meta.get("label", "")
