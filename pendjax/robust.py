"""Robustness at scale: Monte Carlo over plant parameters, basins of attraction, disturbance margins.

Every evaluation is one vectorised computation over the whole batch, cut
into chunks of ``chunk_size`` rollouts so memory stays bounded for any batch
size, each chunk split over the local devices as
:func:`pendjax.simulate_batch` does (``shard``; on CPU,
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` makes N devices, and the
``pendjax`` command sets it). With several processes
(:mod:`pendjax.distributed`) each computes its span of the batch and every
process gets the whole result; everything here goes through
:func:`evaluate_batch`, so all of it runs on several processes. Success is judged on the *hard* closed loop by a
criterion stated for any plant (:class:`~pendjax.metrics.Upright`: every
pendulum angle near upright and slow over the last seconds). Plants and
controllers are read through their protocols, so a user's own pass as ours do.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from . import distributed, metrics
from .plants.base import describe
from .signals import Impulse, Pulse, Step, Zero
from .sim import simulate_batch
from .validation import as_state, check_dtype, member_violations, positive_int, positive_seconds, steps_for

__all__ = [
    "Outcome",
    "evaluate_batch",
    "MonteCarloResult",
    "monte_carlo",
    "BasinResult",
    "basin",
    "MarginResult",
    "disturbance_margin",
    "initial_margin",
    "sampling_sweep",
]


class Outcome(NamedTuple):
    """Per-rollout summary, each of shape (B,)."""

    success: np.ndarray
    angle_itae: np.ndarray
    final_state: np.ndarray


def _summarise(traj: Any, plant: Any, criterion: Callable[[Any, Any], Any]) -> Outcome:
    """Success by ``criterion`` and the ITAE of the wrapped angle error (the criterion's angles, or the plant's)."""
    if isinstance(criterion, metrics.Upright):
        angles, _ = criterion.indices(plant)
    else:  # any callable (traj, plant) -> success: the angle error is the plant's own angles'
        angles = describe(plant).angle_indices
    # Device arrays here; the caller turns each chunk's into numpy before they are joined.
    return Outcome(
        criterion(traj, plant),
        metrics.itae(traj.ts, metrics.angle_error(traj.xs, angles)),  # type: ignore[arg-type]
        traj.xs[..., -1, :],
    )


def evaluate_batch(
    plant: Any,
    controller: Any,
    x0: ArrayLike,
    *,
    plant_axis: int | None = None,
    controller_axis: int | None = None,
    x0_axis: int | None = None,
    disturbance: Callable[[Any], Any] | None = None,
    disturbance_axis: int | None = None,
    duration: float = 3.0,
    dt: float = 1e-3,
    chunk_size: int = 4096,
    shard: bool | None = None,
    angle_tol: float = metrics.ANGLE_TOL,
    rate_tol: float = 0.5,
    window_s: float = 0.5,
    success: Callable[[Any, Any], Any] | None = None,
    record_every: int = 10,
    progress: bool = False,
    dtype: Any = None,
) -> Outcome:
    """Simulate a batch of closed loops chunk by chunk and summarise each rollout.

    Arguments as :func:`~pendjax.sim.simulate_batch`; the batched axes must
    be 0. Every member of the batch is checked before the first chunk runs
    (parameters in range, initial states finite). The trajectory is recorded
    every ``record_every`` steps (a positive integer; the largest divisor of
    the horizon's steps not above it is used; the
    success window and ITAE use that resolution) and dropped after each
    chunk, so memory is ``O(chunk_size · steps / record_every)`` whatever the
    batch. ``success`` is the criterion (:class:`~pendjax.metrics.Upright`;
    default: every angle of the plant within ``angle_tol`` rad and its rate
    within ``rate_tol`` rad/s over the last ``window_s`` s). ``dtype`` (e.g.
    ``jnp.float32``) sets the rollout precision; ``shard`` (True, False, or
    None: automatic, as :func:`~pendjax.simulate_batch`) splits each chunk
    over the local devices; ``progress`` shows a bar over the chunks.

    With several processes (:func:`pendjax.distributed.initialize`), every
    process checks the whole batch, computes its own contiguous span of it
    (:func:`~pendjax.distributed.process_span`; chunks of ``chunk_size``
    on its local devices, so memory stays bounded per process) and the
    spans are gathered: every process returns the whole outcome, the same
    as a one-process run. Every process must make the call.

    Returns
    -------
    Outcome
        ``success`` (B,) bool, ``angle_itae`` (B,) the ITAE of the wrapped angle error (not a tuning
        objective: see :class:`~pendjax.tune.Objective`), ``final_state`` (B, n).
    """
    from .sim.batch import check_axes, check_batch

    axes = check_axes((plant_axis, controller_axis, x0_axis, disturbance_axis), allowed={None, 0})
    plant_axis, controller_axis, x0_axis, disturbance_axis = axes
    dt = positive_seconds(dt, "dt")
    n_steps = steps_for(duration, dt)
    chunk_size = positive_int(chunk_size, "chunk_size")
    record_every = positive_int(record_every, "record_every")
    check_dtype(dtype, np.zeros(()))
    x0 = jnp.asarray(as_state(x0))
    dist = Zero() if disturbance is None else disturbance
    if not callable(dist):
        raise ValueError(
            f"disturbance must be a signal, a callable d(t) (e.g. pendjax.Pulse), or None; got {type(dist).__name__}"
        )
    # Every member of the whole batch now, not chunk by chunk after hours of rollouts.
    parts, B = check_batch(plant, controller, x0, dist, axes)
    criterion = success if success is not None else metrics.Upright(angle_tol, rate_tol, window_s)
    if isinstance(criterion, metrics.Upright):
        criterion.indices(plant)  # a clear error now, not after the rollouts
    elif not callable(criterion):
        raise ValueError(
            f"success must be a criterion (traj, plant) -> bool per trajectory, e.g. "
            f"pendjax.metrics.Upright; got {type(criterion).__name__}"
        )
    # The largest divisor of the horizon not above the requested recording interval.
    record_every = min(record_every, n_steps)
    while n_steps % record_every:
        record_every -= 1

    def take(part, lo, hi):
        leaves, treedef, flags = part
        return treedef.unflatten([leaf[lo:hi] if f else leaf for leaf, f in zip(leaves, flags)])

    # Several processes (pendjax.distributed): each runs its own contiguous span of the batch, chunk by chunk
    # on its own devices, and the spans are gathered in process order. One process: the whole batch, as ever.
    several = jax.process_count() > 1
    first, last = (0, B) if not several else distributed.process_span(B)
    # An empty span (more processes than rows) still runs one row, thrown away, so every process reaches the
    # gather with the same dtypes and the same compiled chunk.
    run_first, run_last = (first, last) if last > first else (0, 1)
    pieces = []
    starts = range(run_first, run_last, chunk_size)
    if progress and (not several or distributed.is_primary()):
        from tqdm.auto import tqdm

        starts = tqdm(
            starts, desc="rollouts" if not several else f"rollouts (process 0 of {jax.process_count()})", unit="chunk"
        )
    for lo in starts:
        hi = min(run_last, lo + chunk_size)
        args = [take(part, lo, hi) for part in parts]
        traj = simulate_batch(
            args[0],
            args[1],
            args[2],
            plant_axis=plant_axis,
            controller_axis=controller_axis,
            x0_axis=x0_axis,
            disturbance=args[3],
            disturbance_axis=disturbance_axis,
            n_steps=n_steps,
            dt=dt,
            save_every=record_every,
            dtype=dtype,
            shard=shard,
        )
        out = _summarise(traj, plant, criterion)
        pieces.append(jax.tree.map(np.asarray, out))
    out = Outcome(*(np.concatenate([getattr(p, f) for p in pieces]) for f in Outcome._fields))
    if several:
        out = Outcome(*distributed.gather(tuple(a[: last - first] for a in out), B))
    return out


@dataclasses.dataclass
class MonteCarloResult:
    """Monte Carlo over plant parameters: the draws, outcomes and their summary."""

    parameters: dict
    outcome: Outcome
    success_rate: float
    angle_itae_quantiles: dict
    worst: list

    def summary(self) -> dict:
        return {
            "success_rate": self.success_rate,
            "angle_itae_quantiles": self.angle_itae_quantiles,
            "worst": self.worst,
            "n": int(self.outcome.success.shape[0]),
        }


def _draws(nominal, spreads, n, key, distribution, relative):
    params = {}
    names = sorted(spreads)
    if distribution == "grid":
        per_axis = max(2, int(round(n ** (1.0 / len(names)))))
        axes = [np.linspace(-1.0, 1.0, per_axis) for _ in names]
        grid = np.meshgrid(*axes, indexing="ij")
        xis = {name: jnp.asarray(g.reshape(-1)) for name, g in zip(names, grid)}
    else:
        keys = jax.random.split(key, len(names))
        draw = (
            (lambda k: jax.random.uniform(k, (n,), minval=-1.0, maxval=1.0))
            if distribution == "uniform"
            else (lambda k: jax.random.normal(k, (n,)))
        )
        xis = {name: draw(k) for name, k in zip(names, keys)}
    for name in names:
        base = getattr(nominal, name)
        params[name] = base * (1.0 + spreads[name] * xis[name]) if relative else base + spreads[name] * xis[name]
    return params


def monte_carlo(
    plant: Any,
    controller: Any,
    x0: ArrayLike,
    *,
    spreads: dict,
    n: int = 1000,
    key: jax.Array | None = None,
    distribution: str = "uniform",
    relative: bool = True,
    worst_k: int = 5,
    **evaluate_kw: Any,
) -> MonteCarloResult:
    """Closed loops on ``n`` plants drawn around ``plant``, the controller keeping its nominal model.

    Parameters
    ----------
    plant : Plant
        The nominal plant.
    controller : Controller
        Unchanged across draws (it was designed on the nominal model).
    x0 : array (n_states,)
        Initial state of every draw.
    spreads : dict
        Field name -> spread: relative (``p (1 + s ξ)``) or absolute (``p + s ξ``).
    distribution : {"uniform", "normal", "grid"}
        ξ uniform in [-1, 1], standard normal, or a full grid (≈ n points).
    worst_k : int
        How many worst cases (highest ITAE, failures first) to return with their parameters.
    **evaluate_kw
        Passed to :func:`evaluate_batch` (duration, dt, chunk_size, shard, ...).
    """
    if not isinstance(spreads, dict) or not spreads:
        raise ValueError(
            f"spreads must be a dict of plant field -> spread with at least one field, e.g. "
            f"{{'m': 0.3}}; got {spreads!r}"
        )
    fields = {f.name: f for f in dataclasses.fields(plant)} if dataclasses.is_dataclass(plant) else {}
    for name, s in spreads.items():
        if not hasattr(plant, name) or (fields and name not in fields):
            raise ValueError(
                f"spreads: {type(plant).__name__} has no field {name!r}"
                + (f"; its fields: {sorted(fields)}" if fields else "")
            )
        if name in fields and fields[name].metadata.get("static") or not _is_number(getattr(plant, name)):
            raise ValueError(f"spreads: {type(plant).__name__}.{name} is not a numeric parameter to vary")
        if not _is_number(s) or not (math.isfinite(float(s)) and float(s) >= 0):
            raise ValueError(f"spreads[{name!r}] must be a finite number >= 0, got {s!r}")
    spreads = {k: float(v) for k, v in spreads.items()}
    if distribution not in ("uniform", "normal", "grid"):
        raise ValueError(f"distribution must be 'uniform', 'normal' or 'grid', got {distribution!r}")
    n = positive_int(n, "n")
    if isinstance(worst_k, (bool, np.bool_)) or not isinstance(worst_k, (int, np.integer)) or worst_k < 0:
        raise ValueError(f"worst_k must be a non-negative integer, got {worst_k!r}")
    if not isinstance(relative, (bool, np.bool_)):
        raise ValueError(f"relative must be True or False, got {relative!r}")
    key = jax.random.PRNGKey(0) if key is None else key
    try:
        jax.random.split(key)
    except Exception:  # anything that is not a key: an int seed, a wrong shape or dtype
        raise ValueError(
            f"key must be a JAX random key (jax.random.PRNGKey(seed) or jax.random.key(seed)), got "
            f"{type(key).__name__} {key!r}"[:300]
        ) from None
    params = _draws(plant, spreads, n, key, distribution, relative)
    plants = plant.replace(**params)
    _check_draws(plants, spreads, distribution, relative, n)
    out = evaluate_batch(plants, controller, jnp.asarray(as_state(x0)), plant_axis=0, **evaluate_kw)
    order = np.lexsort((-np.nan_to_num(out.angle_itae, nan=np.inf), out.success))  # failures first, then worst ITAE
    worst = [
        {
            "index": int(i),
            "success": bool(out.success[i]),
            "angle_itae": float(out.angle_itae[i]),
            **{k: float(np.asarray(v)[i]) for k, v in params.items()},
        }
        for i in order[:worst_k]
    ]
    finite = out.angle_itae[np.isfinite(out.angle_itae)]
    q = {f"q{int(p)}": float(np.quantile(finite, p / 100)) for p in (5, 50, 95)} if finite.size else {}
    return MonteCarloResult({k: np.asarray(v) for k, v in params.items()}, out, float(np.mean(out.success)), q, worst)


def _is_number(v) -> bool:
    if isinstance(v, (bool, np.bool_)):
        return False
    return isinstance(v, numbers.Real) or (
        hasattr(v, "dtype") and np.shape(v) == () and np.dtype(v.dtype).kind in "iuf"
    )


def _check_draws(plants, spreads, distribution, relative, n):
    """Drawn plants outside the model's range are an error naming the spreads, not statistics of nonsense."""
    bad = member_violations(plants, 0)
    if not bad:
        return
    field, expected, found = bad[0]
    mask, values = found
    count = int(np.sum(mask)) if np.ndim(mask) else n
    i = int(np.argmax(mask)) if np.ndim(mask) else 0
    hint = (
        "a relative uniform spread of 1 or more reaches 0 and below; use a spread below 1"
        if distribution == "uniform" and relative
        else "normal draws are unbounded; use distribution='uniform' with a relative spread below 1, or a smaller "
        "spread"
        if distribution == "normal"
        else "use a smaller spread"
    )
    raise ValueError(
        f"spreads={spreads} with distribution={distribution!r} draws plants outside the model's range: "
        f"{field} must be {expected}, but {count} of {n} draws are not (draw {i}: "
        f"{float(np.ravel(values)[i] if np.ndim(values) else values):.4g}); {hint}"
    )


@dataclasses.dataclass
class BasinResult:
    """Success map over a grid of (θ, θ̇)."""

    theta: np.ndarray
    theta_dot: np.ndarray
    success: np.ndarray  # (len(theta_dot), len(theta))

    @property
    def area_fraction(self) -> float:
        return float(np.mean(self.success))

    @property
    def area(self) -> float:
        """Area of the basin in the (θ, θ̇) plane, rad²/s."""
        return self.area_fraction * float(np.ptp(self.theta) * np.ptp(self.theta_dot))


def basin(
    plant: Any,
    controller: Any,
    *,
    theta_range: tuple[float, float] = (-0.6, 0.6),
    theta_dot_range: tuple[float, float] = (-3.0, 3.0),
    resolution: int | tuple[int, int] = 64,
    base_state: ArrayLike | None = None,
    axes: tuple[int, int] | None = None,
    **evaluate_kw: Any,
) -> BasinResult:
    """Basin of attraction over a grid of two initial states, all points in one chunked batch.

    ``axes = (i, j)`` are the state indices of the grid (default: the
    plant's first angle and its rate, so the grid is (θ, θ̇));
    ``base_state`` fixes the other states (default zeros). ``resolution`` is
    an int (square grid) or ``(n_theta, n_theta_dot)``.
    """
    info = describe(plant)
    if axes is None:
        if not info.angle_indices:
            raise ValueError(f"basin: {info.name} declares no angle_indices; give axes=(i, j)")
        axes = (info.angle_indices[0], info.rate_indices[0])
    try:
        ia, ir = (operator.index(a) for a in axes)
    except (TypeError, ValueError):
        raise ValueError(f"axes must be two state indices (i, j), got {axes!r}") from None
    if not (0 <= ia < info.state_dim and 0 <= ir < info.state_dim) or ia == ir:
        raise ValueError(
            f"axes must be two different state indices in [0, {info.state_dim}) of {info.name}, got {tuple(axes)}"
        )
    pair: Any = resolution
    if _is_number(resolution) or isinstance(resolution, (int, np.integer)):
        pair = (resolution, resolution)
    try:
        n_t, n_w = pair
    except (TypeError, ValueError):
        raise ValueError(
            f"resolution must be an integer >= 2 or a pair (n_theta, n_theta_dot), got {resolution!r}"
        ) from None
    for r in (n_t, n_w):
        if positive_int(r, "resolution") < 2:
            raise ValueError(f"resolution must be at least 2 points per axis, got {r!r}")
    theta = np.linspace(*_range(theta_range, "theta_range"), int(n_t))
    theta_dot = np.linspace(*_range(theta_dot_range, "theta_dot_range"), int(n_w))
    T, W = np.meshgrid(theta, theta_dot)
    base = np.zeros(info.state_dim) if base_state is None else np.asarray(as_state(base_state, "base_state"), float)
    if base.shape != (info.state_dim,) or not np.all(np.isfinite(base)):
        raise ValueError(
            f"base_state must be {info.state_dim} finite numbers (one per state of {info.name}), got {base.tolist()}"
        )
    x0 = np.tile(base, (T.size, 1))
    x0[:, ia] = T.reshape(-1)
    x0[:, ir] = W.reshape(-1)
    out = evaluate_batch(plant, controller, jnp.asarray(x0), x0_axis=0, **evaluate_kw)
    return BasinResult(theta, theta_dot, out.success.reshape(T.shape))


@dataclasses.dataclass
class MarginResult:
    """Largest disturbance survived, per case, bracketed: ``survives`` < ``fails``."""

    survives: np.ndarray
    fails: np.ndarray
    bracketed: np.ndarray


def _range(value, name) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) of numbers, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"{name} must be finite with low < high, got {value!r}")
    return lo, hi


def _check_margin_args(high, iterations, scan):
    if not _is_number(high) or not (math.isfinite(float(high)) and float(high) > 0):
        raise ValueError(f"high must be a positive number, got {high!r}")
    if isinstance(iterations, (bool, np.bool_)) or not isinstance(iterations, (int, np.integer)) or iterations < 0:
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    positive_int(scan, "scan")


def _first_failure_margin(survives, B: int, high: float, iterations: int, scan: int) -> MarginResult:
    """The end of the recovering interval that starts at 0, per case.

    Recovery is often not monotone in the disturbance (a large initial
    angle can land in a recovering island after a swing), so a plain
    bisection on ``[0, high]`` can report the edge of an island. Instead a
    grid of ``scan`` points finds each case's first failure, then
    ``iterations`` bisection steps refine the bracket below it.
    """
    grid = float(high) * np.arange(1, scan + 1) / scan
    ok_zero = np.asarray(survives(np.zeros(B)), bool)
    lo, hi = np.zeros(B), np.full(B, np.inf)
    open_ = ok_zero.copy()  # still recovering at every grid point so far
    for a in grid:
        if not open_.any():
            break
        ok = np.asarray(survives(np.full(B, a)), bool)
        failed_here = open_ & ~ok
        hi = np.where(failed_here, a, hi)
        lo = np.where(open_ & ok, a, lo)
        open_ = open_ & ok
    inside = ok_zero & np.isfinite(hi)
    if inside.any():
        b_lo, b_hi = lo.copy(), np.where(inside, hi, lo)
        for _ in range(iterations):
            mid = 0.5 * (b_lo + b_hi)
            ok = np.asarray(survives(np.where(inside, mid, 0.0)), bool)
            b_lo, b_hi = np.where(inside & ok, mid, b_lo), np.where(inside & ~ok, mid, b_hi)
        lo, hi = np.where(inside, b_lo, lo), np.where(inside, b_hi, hi)
    lo = np.where(ok_zero, lo, 0.0)
    hi = np.where(ok_zero, hi, 0.0)
    return MarginResult(survives=lo, fails=hi, bracketed=inside)


_KINDS = {
    "pulse": lambda m, start, duration: Pulse(m, start, duration),
    "impulse": lambda m, start, duration: Impulse(m, start, duration),
    "step": lambda m, start, duration: Step(m, start),
}


def disturbance_margin(
    plant: Any,
    controller: Any,
    x0: ArrayLike,
    *,
    kind: str = "pulse",
    high: float = 10.0,
    iterations: int = 8,
    scan: int = 16,
    start: float = 0.5,
    width: float = 0.1,
    controller_axis: int | None = None,
    x0_axis: int | None = None,
    **evaluate_kw: Any,
) -> MarginResult:
    """Largest disturbance each case survives with every smaller one, vectorised over all cases.

    Cases are the batch of ``controller`` (``controller_axis=0``) and/or
    ``x0`` (``x0_axis=0``). ``kind``: a ``"pulse"`` of height m for
    ``width`` s, an ``"impulse"`` of area m, or a constant ``"step"`` m, from
    ``start``. A grid of ``scan`` magnitudes on ``(0, high]`` finds each
    case's first failure (recovery need not be monotone in the magnitude),
    then ``iterations`` bisection steps refine it to ``high / scan / 2^iterations``;
    each step simulates every case once. A case that survives the whole grid
    is reported with ``survives = high``, ``fails = inf`` and
    ``bracketed = False``; one that fails with no disturbance has ``survives = 0``.
    """
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ValueError(f"kind must be one of {sorted(_KINDS)}, got {kind!r}")
    _check_margin_args(high, iterations, scan)
    if not _is_number(start) or not (math.isfinite(float(start)) and float(start) >= 0):
        raise ValueError(f"start must be a non-negative number of seconds, got {start!r}")
    if kind != "step":
        positive_seconds(width, "width")
    for name, a in (("controller_axis", controller_axis), ("x0_axis", x0_axis)):
        if a not in (None, 0) or isinstance(a, bool):
            raise ValueError(f"{name} must be None or 0, got {a!r}")
    x0 = as_state(x0)
    n = describe(plant).state_dim
    if np.shape(x0)[-1:] != (n,) or np.ndim(x0) != (2 if x0_axis == 0 else 1):
        raise ValueError(
            f"x0 must have shape {'(B, ' if x0_axis == 0 else '('}{n}{')' if x0_axis == 0 else ',)'} "
            f"for {describe(plant).name}"
            f" (x0_axis={x0_axis}), got shape {np.shape(x0)}"
        )
    from .sim.batch import batch_parts, batch_size

    if controller_axis == 0 or x0_axis == 0:
        parts = batch_parts((plant, controller, jnp.asarray(x0), Zero()), (None, controller_axis, x0_axis, None))
        B = batch_size(parts, (None, controller_axis, x0_axis, None))
    else:
        B = 1
    make = _KINDS[kind]

    def survives(magnitudes):
        d = make(jnp.asarray(magnitudes), start, width)
        out = evaluate_batch(
            plant,
            controller,
            x0,
            controller_axis=controller_axis,
            x0_axis=0 if x0_axis == 0 else None,
            disturbance=d,
            disturbance_axis=0,
            **evaluate_kw,
        )
        return out.success

    x0 = jnp.asarray(x0) if x0_axis == 0 else jnp.broadcast_to(jnp.asarray(x0), (B,) + jnp.shape(x0))
    x0_axis = 0
    return _first_failure_margin(survives, B, high, iterations, scan)


def initial_margin(
    plant: Any,
    controller: Any,
    *,
    direction: ArrayLike | None = None,
    high: float = 1.5,
    iterations: int = 8,
    scan: int = 16,
    controller_axis: int | None = None,
    **evaluate_kw: Any,
) -> MarginResult:
    """Largest initial deviation ``a`` along ``direction`` (default: the angle) each controller recovers from,
    with every smaller one.

    Grid scan then bisection on ``x0 = a · direction`` over ``(0, high]``,
    vectorised over the batch of controllers, as :func:`disturbance_margin`.
    """
    _check_margin_args(high, iterations, scan)
    info = describe(plant)
    d = np.zeros(info.state_dim)
    if direction is None:
        if not info.angle_indices:
            raise ValueError(f"initial_margin: {info.name} declares no angle_indices; give a direction")
        d[info.angle_indices[0]] = 1.0
    else:
        d = np.asarray(as_state(direction, "direction"), float)
        if d.shape != (info.state_dim,) or not np.all(np.isfinite(d)) or not np.any(d):
            raise ValueError(
                f"direction must be {info.state_dim} finite numbers, not all zero (one per state of "
                f"{info.name}), got {d.tolist()}"
            )
    if controller_axis not in (None, 0) or isinstance(controller_axis, bool):
        raise ValueError(f"controller_axis must be None or 0, got {controller_axis!r}")
    if controller_axis == 0:
        from .sim.batch import batch_parts, batch_size

        axes = (None, 0, None, None)
        B = batch_size(batch_parts((plant, controller, jnp.zeros(info.state_dim), Zero()), axes), axes)
    else:
        B = 1

    def survives(a):
        x0 = jnp.asarray(a)[:, None] * jnp.asarray(d)[None, :]
        return evaluate_batch(plant, controller, x0, controller_axis=controller_axis, x0_axis=0, **evaluate_kw).success

    return _first_failure_margin(survives, B, high, iterations, scan)


def sampling_sweep(
    plant: Any, make_controller: Callable[[float], object], periods: Iterable[float], x0: ArrayLike, **evaluate_kw: Any
) -> dict:
    """Success of a sampled controller over sampling periods (one batched evaluation per period)."""
    if not callable(make_controller):
        raise ValueError(f"make_controller must be a function T0 -> controller, got {type(make_controller).__name__}")
    try:
        periods = [positive_seconds(T0, "periods") for T0 in periods]
    except TypeError:
        raise ValueError(f"periods must be a sequence of sampling periods in s, got {periods!r}") from None
    if not periods:
        raise ValueError("periods must name at least one sampling period")
    result = {}
    for T0 in periods:
        out = evaluate_batch(
            plant, make_controller(float(T0)), jnp.atleast_2d(jnp.asarray(x0)), x0_axis=0, **evaluate_kw
        )
        result[float(T0)] = {"success_rate": float(np.mean(out.success)), "angle_itae": float(np.mean(out.angle_itae))}
    return result
