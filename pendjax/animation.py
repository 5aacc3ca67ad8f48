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
pendulum with unit length (its parameters fix only ``m l``). A plant
without ``sketch`` is drawn generically, not to scale: each of its
``angle_indices`` a unit link from the end of the previous one, at that
angle from upright (θ = 0 up, positive clockwise as pendjax's own plants).

A saved trajectory records its plant's class as ``"module:QualName"``;
:func:`load_trajectory` imports that module to rebuild a plant that is not
pendjax's own (so the module must be importable where the file is read,
or the class passed in ``plant_types``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .plants import CartPole, DoublePendulumCart, FurutaPendulum, ReactionWheel
from .plants.base import describe
from .storage import _atomic_write

if TYPE_CHECKING:
    from .sim import Trajectory

__all__ = ["animate", "save_trajectory", "load_trajectory", "import_plant_class", "generic_sketch"]

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")


def _single(traj, name):
    ts, xs, us = (np.asarray(a, dtype=float) for a in (traj.ts, traj.xs, traj.us))
    if ts.ndim != 1 or xs.ndim != 2 or xs.shape[0] != ts.shape[0]:
        raise ValueError(
            f"{name}: expected one rollout (ts (T+1,), xs (T+1, n)), got ts {ts.shape}, xs {xs.shape}; "
            "index a batch first, e.g. jax.tree.map(lambda a: a[0], traj)"
        )
    if us.ndim == 1:
        us = us[:, None]
    return ts, xs, us


def animate(
    trajectories: Sequence[Trajectory],
    plants: Any,
    labels: Sequence[str],
    path: str | os.PathLike,
    *,
    fps: int = 20,
    speed: float = 1.0,
    duration: float | None = None,
    title: str | None = None,
    input_label: str = "u",
    dpi: int = 72,
) -> Path:
    """Render rollouts side by side as an animated GIF.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Single rollouts (no batch axis), drawn in one panel each.
    plants : plant or sequence of plants
        The plant of each rollout (or one for all), drawn by its
        ``sketch(x)`` method, or by :func:`generic_sketch` when it has none
        (see the module's description).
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
        raise ValueError(
            f"need one plant and one label per trajectory: got {len(trajectories)} trajectories, "
            f"{len(plants)} plants, {len(labels)} labels"
        )
    sketches = [_sketcher(p, f"plants[{i}]") for i, p in enumerate(plants)]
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
    for k, (ax, (ts, xs, us), plant, sketch, label) in enumerate(zip(axes, data, plants, sketches, labels)):
        colour = _COLOURS[k % len(_COLOURS)]
        ax.set_title(label, fontsize=9)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=7)
        idx = np.minimum(np.searchsorted(ts - ts[0], frame_times), len(ts) - 1)
        geoms = [sketch(xs[i]) for i in idx]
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
            parts.update(
                cart=ax.add_patch(Rectangle((0, 0), w, h, color="0.35")),
                w=w,
                h=h,
                follow=float(np.max(np.abs(carts))) + 0.5 * w > span,
            )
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

    return (
        not isinstance(v, (bool, np.bool_))
        and isinstance(v, (numbers.Real, np.floating, np.integer))
        and math.isfinite(float(v))
        and float(v) > 0
    )


def generic_sketch(plant: Any, name: str = "plant") -> Callable[[Any], dict]:
    """A ``sketch(x)`` for a plant that has none: its angles as a chain of unit links, not to scale.

    Each of ``angle_indices`` (θ = 0 upright) is a link of length 1 from the
    end of the previous one, from a fixed pivot; other states are not drawn.

    Raises
    ------
    ValueError
        When ``plant`` is not a plant, or has no ``angle_indices``: there is nothing to draw.
    """
    if not callable(getattr(plant, "dynamics", None)):
        raise ValueError(
            f"{name}: {type(plant).__name__} has no sketch(x) method and is not a plant (it has no "
            "dynamics), so it cannot be drawn"
        )
    angles = describe(plant, name).angle_indices
    if not angles:
        raise ValueError(
            f"{name}: {type(plant).__name__} has no sketch(x) method and no angle_indices, so it "
            "cannot be drawn; give it a sketch(x) returning points, cart, wheel, length and to_scale "
            "(see pendjax.animation)"
        )

    def sketch(x):
        x = np.asarray(x, dtype=float)
        theta = x[list(angles)]
        steps = np.stack([np.sin(theta), np.cos(theta)], axis=1)
        points = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
        return {"points": points, "cart": None, "wheel": None, "length": float(len(angles)), "to_scale": False}

    return sketch


def _sketcher(plant, name):
    sketch = getattr(plant, "sketch", None)
    return sketch if callable(sketch) else generic_sketch(plant, name)


def _plant_record(plant) -> dict:
    import dataclasses

    if not dataclasses.is_dataclass(plant) or isinstance(plant, type):
        raise ValueError(
            f"plant must be a dataclass plant (its fields are what is saved), got {type(plant).__name__}; "
            "make its class one with @pendjax.plant_dataclass"
        )
    values = {f.name: getattr(plant, f.name) for f in dataclasses.fields(plant)}
    try:
        fields = {k: np.asarray(v).tolist() for k, v in values.items()}
        json.dumps(fields)
    except (TypeError, ValueError):
        raise ValueError(
            f"plant: {type(plant).__name__} has a field that is not a number or array, so it cannot be saved"
        ) from None
    cls = type(plant)
    # JSON has lists only: the tuples (static indices, names) are named so that they come back hashable.
    return {
        "type": cls.__name__,
        "class": f"{cls.__module__}:{cls.__qualname__}",
        "fields": fields,
        "tuples": sorted(k for k, v in values.items() if isinstance(v, tuple)),
    }


def import_plant_class(spec: str, name: str = "plant type", hint: str | None = None) -> type:
    """The plant class named ``"module:QualName"`` (e.g. ``"user_rig:MotorPendulum"``), imported.

    The class must be a dataclass with a ``dynamics`` method: a file (or a
    command line) names it, so nothing else is called. ``hint`` ends the
    error when the module does not import or lacks the class (default: how
    to make it importable, or to pass the class in ``plant_types``).

    Raises
    ------
    ValueError
        Naming ``name`` and the module when it cannot be imported, has no
        such class, or the class is not a dataclass plant.
    """
    import dataclasses
    import importlib

    module_name, sep, qualname = spec.partition(":") if isinstance(spec, str) else ("", "", "")
    if not sep or not module_name or not qualname:
        raise ValueError(f"{name} must be 'module:Class' (e.g. 'user_rig:MotorPendulum'), got {spec!r}")
    if hint is None:
        hint = (
            f"make {module_name!r} importable (PYTHONPATH) or pass the class itself in plant_types= "
            "(pendjax animate: --plant-type MODULE:CLASS)"
        )
    hint = f"; {hint}" if hint else ""
    if module_name == "__main__" or "<locals>" in qualname:
        raise ValueError(
            f"{name} {spec!r} was defined in a script or inside a function, so it cannot be "
            "imported; pass the class itself in plant_types="
        )
    try:
        obj = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"{name} {spec!r}: cannot import module {module_name!r} ({e}){hint}") from None
    for part in qualname.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{name} {spec!r}: module {module_name!r} has no {qualname!r}{hint}")
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj) and callable(getattr(obj, "dynamics", None))):
        raise ValueError(f"{name} {spec!r} is not a plant class (a dataclass with dynamics(x, u, disturbance))")
    return obj


def _as_tuple(value):
    return tuple(_as_tuple(v) for v in value) if isinstance(value, list) else value


def save_trajectory(path: str | os.PathLike, traj: Trajectory, plant: Any, label: str = "") -> Path:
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


def load_trajectory(path: str | os.PathLike, plant_types: Sequence[type] = ()) -> tuple[Trajectory, Any, str]:
    """Read a file written by :func:`save_trajectory`: ``(trajectory, plant, label)``.

    The plant is rebuilt from its class, recorded as ``"module:QualName"``:
    a class in ``plant_types`` of that name first, else the recorded
    module, imported (load only files you trust: their plant's module is
    imported); files written before the class was recorded name pendjax's
    plants by their type name. Array fields come back as numpy arrays,
    tuples as tuples.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file.
    plant_types : sequence of type
        Plant classes (dataclasses) to rebuild by name without importing
        the recorded module: one defined in a script, or in a module that is
        not importable here.

    Raises
    ------
    ValueError
        For a missing, truncated or foreign file, and for a plant class that
        cannot be found: naming the module that does not import, and
        suggesting ``plant_types``.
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
    import dataclasses

    plant_types = tuple(plant_types)
    for i, cls in enumerate(plant_types):
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            raise ValueError(f"plant_types[{i}] must be a dataclass plant class, got {cls!r}")
    record = meta.get("plant") if isinstance(meta, dict) else None
    if not isinstance(record, dict) or not isinstance(record.get("fields"), dict):
        raise ValueError(f"{path}: not a pendjax trajectory file (no plant record)")
    given: dict[Any, type] = {
        **{c.__name__: c for c in plant_types},
        **{f"{c.__module__}:{c.__qualname__}": c for c in plant_types},
    }
    spec = record.get("class")
    if spec in given or record.get("type") in given:
        cls = given.get(spec) or given[record["type"]]
    elif isinstance(spec, str):
        try:
            cls = import_plant_class(spec, "its plant class")
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    else:  # written before the class was recorded: pendjax's own, by name
        kinds = {cls.__name__: cls for cls in (CartPole, ReactionWheel, DoublePendulumCart, FurutaPendulum)}
        if record.get("type") not in kinds:
            raise ValueError(f"{path}: unknown plant type {record.get('type')!r}; pass its class in plant_types")
        cls = kinds[record["type"]]
    names = {f.name for f in dataclasses.fields(cls)}
    tuples = set(record.get("tuples", ()))
    values = {
        k: _as_tuple(v) if k in tuples else (np.asarray(v) if isinstance(v, list) else v)
        for k, v in record["fields"].items()
        if k in names
    }
    try:
        plant = cls(**values)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: its {record['type']} record does not match the class ({e})") from None
    if ts.ndim != 1 or xs.ndim != 2 or xs.shape[0] != ts.shape[0] or us.shape[0] not in (ts.shape[0] - 1, ts.shape[0]):
        raise ValueError(f"{path}: inconsistent trajectory arrays (ts {ts.shape}, xs {xs.shape}, us {us.shape})")
    return Trajectory(ts=ts, xs=xs, us=us), plant, meta.get("label", "")
