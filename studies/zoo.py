"""Plant zoo: the default tuning of LQR weights and of poles on every shipped plant and on users' plants.

Does tuning with every default work on plants the defaults were not tuned
for? For each entry of the zoo (a plant, its actuator limit and a symmetric
box of initial states) and each of two families, ``tune`` runs with every
default: ``Problem(plant=, family=, initial_states=Box(-h, h),
input_limit=u_max, baselines=...)`` (horizon 2 s, dt 1 ms, batch 128,
held-out test batch 256, the default objective, ITAE of the positions, and
the default success criterion: every angle within 2° of upright and slower
than 0.5 rad/s over the last 0.5 s) and ``tune(problem)`` (150 steps, the
default optimiser and step control, ``keep="best"``). Every design is then
judged on the same held-out initial states under the hard limit
(``pendjax.tune.report.compare``).

Families and their starts, what a user without knowledge of the plant
would start from:

* ``LQRFamily(plant, limit=SoftplusClip(u_max))`` from ``Q = I, R = 1``;
* ``PolePlacementFamily(plant, limit=SoftplusClip(u_max))`` (real poles, each its own
  parameter) from poles derived from the plant (:func:`pole_start`): the
  closed-loop eigenvalues of LQR with ``Q = I, R = 1`` on the upright
  linearisation, projected to the real axis as ``-|λ|``, sorted slowest
  first, and nudged apart so that each is at least 1 % faster than the one
  before (equal poles get equal gradients and would stay equal).

Hand-picked designs to beat, per entry: Bryson's rule for every plant
(:func:`bryson`: LQR with ``Q = diag(1/x_max²)``, ``R = 1/u_max²``; ``x_max``
derived from the box unless the entry gives it: a position's
``max(2 × its half-width, 0.5)``, its rate's 10 × that per second), plus
the source document's design where there is one (000 poles at -10, 004's
printed K at |u| ≤ 50, 003's preset stabiliser ``Q = diag(1, 50, 1, 1)``).

The verdict per row: whether the returned design improves on its start
(``TuneResult.improved``), or the start is returned because nothing better
was found; a returned design worse than its start on the held-out set
would be a bug and is flagged as one. And which hand-picked designs the
tuned one beats (``pendjax.tune.report.beats``: lower held-out hard
objective at no lower success rate).

Users' plants join with ``--with MODULE:FUNCTION`` (repeatable): a function
of no arguments returning :class:`ZooEntry` objects. ``MODULE`` is a module
name (the current directory is put on ``sys.path``; anything else is the
user's ``PYTHONPATH``) or a ``.py`` file, imported with its folder put on
``sys.path`` as Python does for a script, e.g.
``pendjax study run zoo --with tests/zoo_user_plants.py:zoo_entries``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import math
import os
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Families of the zoo, in table order.
FAMILIES = ("lqr", "poles")
#: The quick run: these shipped entries, the LQR family, and these problem and tune settings.
QUICK_ENTRIES = ("000 cart-rod", "QUBE-Servo 2")
QUICK_FAMILIES = ("lqr",)
QUICK_PROBLEM = {"batch": 16, "test_batch": 32, "horizon": 1.0}
QUICK_TUNE = {"steps": 12}
START = "classical (start)"
BRYSON = "Bryson's rule"
#: Relative tolerance of "worse than the start" on the held-out objective (rounding, not design).
WORSE_RTOL = 1e-9


@dataclasses.dataclass(frozen=True)
class ZooEntry:
    """One plant of the zoo.

    Parameters
    ----------
    name : str
        Row label (unique in a run).
    plant : plant
        Any object following the plant protocol.
    u_max : float
        Actuator limit (hard clip in every judged design, smooth in training).
    x0_high : tuple of float
        Half-widths of the symmetric box of initial states, one per state
        (``Box(-x0_high, x0_high)``).
    hand_picked : mapping of str to controller
        Hard designs to compare with (besides Bryson's rule, which the study
        adds for every entry).
    note : str
        Where the plant and its numbers come from.
    x_max : tuple of float, optional
        Bryson's maxima per state; default derived from the box (:func:`bryson`).
    """

    name: str
    plant: Any
    u_max: float
    x0_high: tuple
    hand_picked: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    note: str = ""
    x_max: tuple | None = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass normalisation)
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"ZooEntry.name must be a non-empty string, got {self.name!r}")
        u = float(self.u_max)
        if not (math.isfinite(u) and u > 0):
            raise ValueError(f"ZooEntry {self.name!r}: u_max must be a positive number, got {self.u_max!r}")
        set_("u_max", u)
        high = tuple(float(v) for v in self.x0_high)
        if not all(math.isfinite(v) and v >= 0 for v in high):
            raise ValueError(f"ZooEntry {self.name!r}: x0_high must be finite half-widths >= 0, got {high}")
        set_("x0_high", high)
        set_("hand_picked", dict(self.hand_picked or {}))
        for label in self.hand_picked:
            if label in ("tuned", START, BRYSON):
                raise ValueError(f"ZooEntry {self.name!r}: the hand-picked label {label!r} is the study's own")
        if self.x_max is not None:
            x_max = tuple(float(v) for v in self.x_max)
            if len(x_max) != len(high) or not all(math.isfinite(v) and v > 0 for v in x_max):
                raise ValueError(f"ZooEntry {self.name!r}: x_max needs one positive maximum per state, got {x_max}")
            set_("x_max", x_max)


#: The shipped entries' names, in table order (:func:`shipped_entries` builds them).
SHIPPED = ("000 cart-rod", "002 point mass", "003 lab rig", "004 wheel", "double pendulum", "QUBE-Servo 2")


def shipped_entries(names: Sequence[str] | None = None) -> list[ZooEntry]:
    """The plants pendjax ships, each with its limit, box and the document's design where there is one.

    ``names``: only these (of :data:`SHIPPED`), in table order; only they are built.
    """
    import pendjax as pj
    from pendjax.controllers import presets as P

    names = SHIPPED if names is None else tuple(names)
    unknown = [n for n in names if n not in SHIPPED]
    if unknown:
        raise ValueError(f"zoo: no shipped entry {unknown}; known: {list(SHIPPED)}")
    deg = np.deg2rad
    build = {
        "000 cart-rod": lambda: ZooEntry(
            "000 cart-rod",
            pj.preset("000"),
            0.45,
            (0.0, deg(30.0), 0.0, 0.0),
            {"poles at -10 (document)": P.pole_placement_000(-10.0)},
            "000's cart with a uniform rod, the document's 0.45 N limit, θ ±30°",
        ),
        "002 point mass": lambda: ZooEntry(
            "002 point mass",
            pj.preset("002"),
            60.0,
            (0.0, deg(20.0), 0.0, 0.0),
            {},
            "002's point-mass cart-pole, 60 N, θ ±20° (the document's laws are SMC and FL: no state feedback "
            "to compare with)",
        ),
        "003 lab rig": lambda: ZooEntry(
            "003 lab rig",
            pj.preset("003"),
            1.0,
            (0.0, deg(20.0), 0.0, 0.0),
            {"Q = diag(1, 50, 1, 1) (preset)": P.lqr_003(1.0)},
            "003's lab rig with friction and motor, |u| ≤ 1, θ ±20°",
        ),
        "004 wheel": lambda: ZooEntry(
            "004 wheel",
            pj.preset("004"),
            50.0,
            (0.3, 0.0, 0.0, 0.0),
            {"printed K (document)": P.up_controller_004().replace(saturation=pj.Clip(50.0))},
            "004's reaction wheel, |u| ≤ 50 (assumed), θ_p ±0.3 rad",
        ),
        "double pendulum": lambda: ZooEntry(
            "double pendulum",
            pj.preset("double_pendulum"),
            40.0,
            (0.0, deg(4.0), deg(4.0), 0.0, 0.0, 0.0),
            {},
            "double inverted pendulum on a cart (no document), 40 N, both links ±4°",
        ),
        "QUBE-Servo 2": lambda: ZooEntry(
            "QUBE-Servo 2",
            pj.preset("qube"),
            5.0,
            (0.0, deg(20.0), 0.0, 0.0),
            {},
            "Quanser QUBE-Servo 2 (no document), 5 V (the rig's 10 V halved so saturation matters), α ±20°",
        ),
    }
    return [build[n]() for n in SHIPPED if n in names]


def bryson(entry: ZooEntry) -> dict:
    """Bryson's rule weights ``Q = diag(1/x_max²)``, ``R = 1/u_max²`` (one ``R`` per input).

    ``x_max`` is the entry's, or derived from the box: the first half of
    the states are positions (pendjax's ``(q, q̇)`` order), each with
    ``max(2 × its half-width, 0.5)`` (m or rad), and its rate (the state
    ``n/2`` later) 10 × that per second. An odd state count: the extra last
    state is treated as a rate of 10 × 0.5.
    """
    from pendjax.plants.base import describe

    info = describe(entry.plant)
    if entry.x_max is not None:
        x_max = np.asarray(entry.x_max, dtype=float)
    else:
        n, half = info.state_dim, info.state_dim // 2
        pos = [max(2.0 * entry.x0_high[i], 0.5) for i in range(half)]
        rates = [10.0 * pos[i] if i < half else 5.0 for i in range(n - half)]
        x_max = np.asarray(pos + rates)
    return {"Q_diag": (1.0 / x_max**2).tolist(), "R_diag": [1.0 / entry.u_max**2] * info.input_dim}


def pole_start(plant: Any) -> list[float]:
    """Real starting poles from the plant: LQR(Q = I, R = 1)'s closed-loop eigenvalues λ as ``-|λ|``.

    Sorted slowest first and nudged apart so each is at least 1 % faster
    than the one before (``|p_i| ≥ 1.01 |p_{i-1}|``): a complex pair
    projects onto one real value twice, and equal poles of the
    ``"independent"`` parametrisation get equal gradients and stay equal.
    """
    import pendjax as pj
    from pendjax.design import lqr

    A, B = (np.asarray(M) for M in pj.linearize(plant))
    K = np.asarray(lqr(A, B, np.eye(A.shape[0]), np.eye(B.shape[1])).K)
    mags = np.sort(np.abs(np.linalg.eigvals(A - B @ K)))
    if not np.all(np.isfinite(mags)) or mags[0] <= 0:
        raise ValueError(f"pole_start: LQR(Q = I, R = 1) does not stabilise the linearisation (|λ| = {mags})")
    out: list[float] = []
    for m in mags:
        out.append(float(max(m, 1.01 * out[-1])) if out else float(m))
    return [-m for m in out]


def _family(kind: str, entry: ZooEntry, saturation: str = "softplus"):
    """The family and its start for one entry; ``saturation``: its smooth limit's kind (the softplus clip)."""
    from pendjax.studies.common import smooth_limit
    from pendjax.tune import LQRFamily, PolePlacementFamily

    limit = smooth_limit(saturation)(entry.u_max)
    if kind == "lqr":
        fam = LQRFamily(entry.plant, limit=limit)
        return fam, fam.init()
    fam = PolePlacementFamily(entry.plant, limit=limit)
    return fam, fam.init(poles=pole_start(entry.plant))


def _hand_picked(entry: ZooEntry) -> dict:
    import pendjax as pj
    from pendjax.tune import LQRFamily

    fam = LQRFamily(entry.plant, limit=pj.SoftplusClip(entry.u_max))  # built hard: the clip
    return {BRYSON: fam.build(fam.init(**bryson(entry)), False), **entry.hand_picked}


def _key(m: dict) -> tuple:
    """Lower is better: success first, then the held-out hard objective (non-finite is worst), as ``tune`` ranks."""
    obj = m["objective_hard"]
    return (-m["success_rate"], obj if obj is not None and np.isfinite(obj) else math.inf)


def vs_start(tuned: dict, start: dict) -> str:
    """``"improves"``, ``"same"`` or ``"WORSE"``: the tuned design's held-out metrics against its start's."""
    (st, ot), (ss, os_) = _key(tuned), _key(start)
    if st > ss or (st == ss and ot > os_ * (1 + WORSE_RTOL)):
        return "WORSE"
    if st < ss or ot < os_:
        return "improves"
    return "same"


def _verdict(row: dict) -> str:
    if row.get("error"):
        return f"ERROR (bug?): {row['error']}"
    if row.get("not_applicable"):
        return f"not applicable: {row['not_applicable']}"
    if row["vs_start"] == "WORSE":
        head = "WORSE than start (a bug: tune promises never worse)"
    elif row["improved"]:
        head = "improves on start" if row["vs_start"] == "improves" else "improves on start (ties it held out)"
    else:
        head = "no better design found: start returned"
    won = [k for k, b in row["beats"].items() if b]
    lost = [k for k, b in row["beats"].items() if not b]
    parts = [head] + ([f"beats {', '.join(won)}"] if won else [])
    parts += [f"does not beat {', '.join(lost)}"] if lost else []
    return "; ".join(parts)


def _one(
    entry: ZooEntry, kind: str, hand_picked: dict, quick: bool, progress: bool, saturation: str = "softplus"
) -> dict:
    """Tune one family on one entry with the defaults and judge it held out."""
    from pendjax.tune import Box, Problem, tune
    from pendjax.tune.report import beats, compare

    row: dict = {"entry": entry.name, "family": kind}
    try:
        family, start = _family(kind, entry, saturation)
    except ValueError as e:  # e.g. pole placement on a plant with several inputs
        row["not_applicable"] = str(e)
        row["verdict"] = _verdict(row)
        return row
    t0 = time.perf_counter()
    try:
        problem = Problem(
            plant=entry.plant,
            family=family,
            start=start,
            initial_states=Box(tuple(-v for v in entry.x0_high), entry.x0_high),
            input_limit=entry.u_max,
            baselines=hand_picked,
            name=f"{kind} on {entry.name}",
            **(QUICK_PROBLEM if quick else {}),
        )
        result = tune(problem, progress=progress, **(QUICK_TUNE if quick else {}))
        t1 = time.perf_counter()
        comparison = compare(result)
    except Exception as e:  # noqa: BLE001 (one row's failure is reported, the zoo goes on)
        row.update(error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc(), wall_s=time.perf_counter() - t0)
        row["verdict"] = _verdict(row)
        print(f"zoo: {kind} on {entry.name} FAILED: {row['error']}", file=sys.stderr)
        return row
    metrics = {("start" if k == START else k): v["metrics"] for k, v in comparison.items()}
    labels = list(hand_picked)
    best = min(labels, key=lambda k: _key(metrics[k]))
    row.update(
        metrics=metrics,
        physical={"tuned": comparison["tuned"]["physical"], "start": comparison[START]["physical"]},
        improved=result.improved,
        n_diverged=result.n_diverged,
        n_rejected=result.n_rejected,
        events=list(result.events),
        summary=result.summary,
        best_step=result.best_step,
        stopped_early=result.stopped_early,
        tune_s=t1 - t0,
        wall_s=time.perf_counter() - t0,
        vs_start=vs_start(metrics["tuned"], metrics["start"]),
        beats={k: beats(metrics, "tuned", k) for k in labels},
        best_hand_picked=best,
        result=result,
    )
    row["verdict"] = _verdict(row)
    if row["vs_start"] == "WORSE":
        print(
            f"zoo: BUG: {kind} on {entry.name}: the returned design is WORSE than its start held out "
            f"({metrics['tuned']} vs {metrics['start']})",
            file=sys.stderr,
        )
    return row


def run(
    quick: bool = False,
    progress: bool = True,
    extra: Sequence[Any] = (),
    shipped: Sequence[str] | None = None,
    saturation: str = "softplus",
) -> dict:
    """Tune every family on every entry (shipped, then ``extra``) with the defaults; rows in that order.

    ``quick``: the shipped entries :data:`QUICK_ENTRIES` (and every extra
    one), the LQR family only, with :data:`QUICK_PROBLEM` and
    :data:`QUICK_TUNE` instead of the defaults. ``shipped``: names of the
    shipped entries to run instead (``()``: none, only ``extra``).
    ``saturation``: the families' smooth limit (``--saturation``).
    """
    start = time.perf_counter()
    shipped = shipped_entries((QUICK_ENTRIES if quick else SHIPPED) if shipped is None else shipped)
    entries = shipped + [as_entry(e) for e in extra]
    names = [e.name for e in entries]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"zoo: entry names must be unique, repeated: {dup}")
    families = QUICK_FAMILIES if quick else FAMILIES
    rows = []
    for entry in entries:
        hand = _hand_picked(entry)
        for kind in families:
            rows.append(_one(entry, kind, hand, quick, progress, saturation))
    return {
        "entries": entries,
        "families": families,
        "rows": rows,
        "quick": quick,
        "saturation": saturation,
        "elapsed_s": time.perf_counter() - start,
    }


# ---------------------------------------------------------------- users' entries


def as_entry(obj: Any) -> ZooEntry:
    """``obj`` as a :class:`ZooEntry` (any object with the same fields is accepted: a module loaded twice)."""
    if isinstance(obj, ZooEntry):
        return obj
    fields = [f.name for f in dataclasses.fields(ZooEntry)]
    if all(hasattr(obj, k) for k in ("name", "plant", "u_max", "x0_high")):
        return ZooEntry(**{k: getattr(obj, k) for k in fields if hasattr(obj, k)})
    raise ValueError(f"not a zoo entry: {type(obj).__name__} (give pendjax.studies.zoo.ZooEntry objects)")


def load_entries(spec: str) -> list[ZooEntry]:
    """The entries returned by ``FUNCTION()`` of ``spec = "MODULE:FUNCTION"`` (module name or ``.py`` file)."""
    module_part, sep, func_name = spec.rpartition(":")
    if not sep or not module_part or not func_name:
        raise ValueError(f"--with {spec!r}: give MODULE:FUNCTION (a module name or a .py file, then a function)")
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    path = Path(module_part)
    if module_part.endswith(".py") or os.sep in module_part or "/" in module_part:
        if not path.is_file():
            raise ValueError(f"--with {spec!r}: no such file {path}")
        folder = str(path.resolve().parent)
        if folder not in sys.path:
            sys.path.insert(0, folder)  # as Python does for a script: its siblings import
        name = path.stem
        loader = importlib.util.spec_from_file_location(name, path)
        if loader is None or loader.loader is None:
            raise ValueError(f"--with {spec!r}: cannot import {path}")
        module = importlib.util.module_from_spec(loader)
        sys.modules[name] = module
        try:
            loader.loader.exec_module(module)
        except Exception as e:
            sys.modules.pop(name, None)
            raise ValueError(f"--with {spec!r}: importing {path} failed: {type(e).__name__}: {e}") from e
    else:
        try:
            module = importlib.import_module(module_part)
        except ImportError as e:
            raise ValueError(
                f"--with {spec!r}: cannot import {module_part!r} ({e}); put its folder on PYTHONPATH "
                "or give the .py file"
            ) from e
    fn = getattr(module, func_name, None)
    if not callable(fn):
        raise ValueError(f"--with {spec!r}: {module_part} has no function {func_name!r}")
    got = fn()
    try:
        items = list(got)
    except TypeError:
        raise ValueError(
            f"--with {spec!r}: {func_name}() must return a list of ZooEntry, got {type(got).__name__}"
        ) from None
    return [as_entry(e) for e in items]


# ---------------------------------------------------------------- report


def _cell(m: dict | None) -> str:
    if m is None:
        return "—"
    obj = m["objective_hard"]
    return f"{100 * m['success_rate']:.0f} %, " + (f"{obj:.4g}" if obj is not None and np.isfinite(obj) else "—")


def table(r: dict) -> str:
    """plant | family | start | tuned | best hand-picked | verdict | divergences."""
    from pendjax.studies.common import markdown_table

    rows = []
    for row in r["rows"]:
        m = row.get("metrics")
        if m is None:
            rows.append([row["entry"], row["family"], "—", "—", "—", row["verdict"], "—"])
            continue
        best = row["best_hand_picked"]
        div = str(row["n_diverged"]) + (f" ({row['n_rejected']} rejected)" if row["n_rejected"] else "")
        rows.append(
            [
                row["entry"],
                row["family"],
                _cell(m["start"]),
                _cell(m["tuned"]),
                f"{best}: {_cell(m[best])}",
                row["verdict"],
                div,
            ]
        )
    return markdown_table(
        [
            "plant",
            "family",
            "start (success, ITAE)",
            "tuned (success, ITAE)",
            "best hand-picked (label: success, ITAE)",
            "verdict",
            "divergences",
        ],
        rows,
    )


def step_table(r: dict) -> str:
    """Per row: wall time, returned step, and what the step control did."""
    from pendjax.studies.common import markdown_table

    rows = []
    for row in r["rows"]:
        if "metrics" not in row:
            continue
        rows.append(
            [
                row["entry"],
                row["family"],
                f"{row['tune_s']:.1f}",
                f"{row['wall_s']:.1f}",
                row["best_step"],
                "; ".join(e.rstrip(".") for e in row["events"]) or "—",
            ]
        )
    return markdown_table(["plant", "family", "tune [s]", "with judging [s]", "returned step", "events"], rows)


def findings(r: dict) -> list[str]:
    rows = [row for row in r["rows"] if "metrics" in row]
    out = []
    worse = [row for row in rows if row["vs_start"] == "WORSE"]
    errors = [row for row in r["rows"] if row.get("error")]
    if worse:
        out.append(
            "**BUG: the returned design is WORSE than its start on the held-out set** for "
            + ", ".join(f"{row['family']} on {row['entry']}" for row in worse)
            + " (tune promises never worse than the start)."
        )
    if errors:
        out.append(
            "**ERRORS** (tuning raised): "
            + "; ".join(f"{row['family']} on {row['entry']}: {row['error']}" for row in errors)
            + "."
        )
    improved = [row for row in rows if row["improved"]]
    returned = [row for row in rows if not row["improved"]]
    out.append(
        f"{len(improved)} of {len(rows)} default tunings improve on their start on the held-out hard states"
        + (
            f"; {len(returned)} found nothing better and return the start ("
            + ", ".join(f"{row['family']} on {row['entry']}" for row in returned)
            + ")"
            if returned
            else ""
        )
        + ("" if worse else "; none is worse than its start")
        + "."
    )
    beat_best = [row for row in rows if row["beats"][row["best_hand_picked"]]]
    beat_all = [row for row in rows if all(row["beats"].values())]
    out.append(
        f"The tuned design beats every hand-picked design in {len(beat_all)} of {len(rows)} rows and the best "
        f"one in {len(beat_best)}"
        + (
            ": not in "
            + ", ".join(
                f"{row['family']} on {row['entry']} (best: {row['best_hand_picked']})"
                for row in rows
                if row not in beat_best
            )
            if len(beat_best) < len(rows)
            else ""
        )
        + "."
    )
    ratios = [
        (row, row["metrics"]["tuned"]["objective_hard"] / row["metrics"]["start"]["objective_hard"])
        for row in improved
        if _finite_ratio(row)
    ]
    if ratios:
        row, best = min(ratios, key=lambda t: t[1])
        out.append(
            f"Largest gain: {row['family']} on {row['entry']}, held-out ITAE ×{best:.3g} of the start's "
            f"(success {100 * row['metrics']['start']['success_rate']:.0f} % → "
            f"{100 * row['metrics']['tuned']['success_rate']:.0f} %)."
        )
    low = [row for row in rows if row["metrics"]["tuned"]["success_rate"] < 1.0]
    if low:
        out.append(
            "Not every held-out state ends upright with the returned design: "
            + ", ".join(
                f"{row['family']} on {row['entry']} {100 * row['metrics']['tuned']['success_rate']:.1f} %"
                for row in low
            )
            + "."
        )
    div = sum(row["n_diverged"] for row in rows)
    stopped = [row for row in rows if row["stopped_early"]]
    out.append(
        f"The step control answered {div} divergence(s) in {sum(row['n_diverged'] > 0 for row in rows)} of "
        f"{len(rows)} runs"
        + ("; stopped early: " + ", ".join(f"{row['family']} on {row['entry']}" for row in stopped) if stopped else "")
        + "."
    )
    return out


def _finite_ratio(row) -> bool:
    t, s = row["metrics"]["tuned"]["objective_hard"], row["metrics"]["start"]["objective_hard"]
    return t is not None and s is not None and np.isfinite(t) and np.isfinite(s) and s > 0


def figure(r: dict, out: Path) -> Path:
    """Held-out hard ITAE of the tuned design over its start's, per entry and family (log scale)."""
    from matplotlib.figure import Figure

    from pendjax import plots

    names = [e.name for e in r["entries"]]
    families = list(r["families"])
    by = {(row["entry"], row["family"]): row for row in r["rows"]}
    fig = Figure(figsize=(max(6.0, 1.1 * len(names) + 2.0), 4.4), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(families)
    colours = {"improves": "#1e8449", "same": "#909497", "WORSE": "#c0392b"}
    for j, kind in enumerate(families):
        for i, name in enumerate(names):
            row = by.get((name, kind))
            xpos = i + (j - (len(families) - 1) / 2) * width
            if row is None or "metrics" not in row or not _finite_ratio(row):
                ax.text(xpos, 1.0, "n/a", ha="center", va="bottom", fontsize=7, rotation=90)
                continue
            ratio = row["metrics"]["tuned"]["objective_hard"] / row["metrics"]["start"]["objective_hard"]
            # From 1 to the ratio: up is worse than the start, down better (log axis, both ends positive).
            ax.bar(
                xpos,
                ratio - 1.0,
                width * 0.9,
                bottom=1.0,
                color=colours[row["vs_start"]],
                hatch="//" if kind == "poles" else None,
                edgecolor="black",
                linewidth=0.5,
            )
            if ratio == 1.0:  # the start returned: no bar, a mark on the line
                ax.plot(xpos, 1.0, marker="s", color=colours[row["vs_start"]], markeredgecolor="black")
            s0, s1 = row["metrics"]["start"]["success_rate"], row["metrics"]["tuned"]["success_rate"]
            ax.text(
                xpos,
                ratio,
                f"{kind}\n{100 * s0:.0f}→{100 * s1:.0f} %",
                ha="center",
                va="bottom" if ratio >= 1 else "top",
                fontsize=6,
            )
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("held-out hard ITAE, tuned / start (log)")
    ax.grid(alpha=0.3, axis="y", which="both")
    from matplotlib.patches import Patch

    handles = [
        Patch(color=colours["improves"], label="improves on start"),
        Patch(color=colours["same"], label="start returned"),
        Patch(color=colours["WORSE"], label="worse than start (bug)"),
    ]
    if "poles" in families:
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="//", label="poles (plain: LQR)"))
    ax.legend(handles=handles, fontsize=7, loc="best")
    ax.margins(y=0.12)
    ax.set_title(
        "plant zoo, every default (LQR from Q = I, R = 1; poles from LQR's -|λ|)\nlabels: held-out success, "
        "start → tuned; below 1: lower ITAE than the start",
        fontsize=9,
    )
    return plots.save_figure(fig, out / "zoo.png")


def _jsonable_row(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "result"}


def _config(r) -> dict:
    from pendjax.tune import Problem

    defaults = {
        f.name: f.default
        for f in dataclasses.fields(Problem)
        if f.name in ("horizon", "dt", "batch", "test_batch", "seed", "test_seed")
    }
    return {
        "families": list(r["families"]),
        "saturation": r.get("saturation", "softplus"),
        "problem": {**defaults, **(QUICK_PROBLEM if r["quick"] else {})},
        "tune": QUICK_TUNE if r["quick"] else "defaults (pendjax.tune.tune)",
        "entries": [
            {
                "name": e.name,
                "plant": type(e.plant).__name__,
                "u_max": e.u_max,
                "x0_high": e.x0_high,
                "hand_picked": [BRYSON, *e.hand_picked],
                "bryson": bryson(e),
                "note": e.note,
                **({"pole_start": _safe_pole_start(e.plant)} if "poles" in r["families"] else {}),
            }
            for e in r["entries"]
        ],
    }


def _safe_pole_start(plant):
    try:
        return pole_start(plant)
    except ValueError as e:
        return str(e)


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, parser, write_outputs

    argv = list(sys.argv[1:] if argv is None else argv)
    full = parser("zoo", __doc__.splitlines()[0])
    full.add_argument(
        "--with",
        dest="with_",
        action="append",
        default=[],
        metavar="MODULE:FUNCTION",
        help="add the entries FUNCTION() returns (a module name or a .py file); repeatable",
    )
    full.parse_args(argv)  # --help and argument errors, with --with listed
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--with", dest="with_", action="append", default=[])
    ns, rest = pre.parse_known_args(argv)
    args = begin("zoo", __doc__, rest)  # float64 from here: users' plants are built after this
    try:
        extra = [e for spec in ns.with_ for e in load_entries(spec)]
    except ValueError as e:
        print(f"pendjax study run zoo: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    r = run(args.quick, progress=not args.no_progress, extra=extra, saturation=args.saturation)
    found = findings(r)
    cfg = _config(r)
    p = cfg["problem"]
    text = (
        "# Plant zoo: the default tuning on every plant (held out, hard limits)\n\n"
        f"Every default: horizon {p['horizon']:g} s, dt {1e3 * p['dt']:g} ms, batch {p['batch']}, "
        f"{p['test_batch']} held-out states, "
        + (f"{QUICK_TUNE['steps']} steps (quick)" if r["quick"] else "tune's defaults (150 steps)")
        + ". Start: LQR Q = I, R = 1; poles from LQR(Q = I, R = 1) as -|λ|. Success and ITAE on the held-out "
        "states; the best hand-picked design is ranked by success, then ITAE.\n\n"
        + table(r)
        + "\n## Step control and wall time\n\n"
        + step_table(r)
        + f"\nTotal {r['elapsed_s']:.0f} s.\n\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    write_outputs(
        out,
        "zoo",
        config=cfg,
        text=text,
        quick=args.quick,
        summary={"rows": [_jsonable_row(row) for row in r["rows"]], "findings": found, "elapsed_s": r["elapsed_s"]},
    )
    figure(r, out)
    print(f"wrote {out}/table.md, summary.json and zoo.png")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
