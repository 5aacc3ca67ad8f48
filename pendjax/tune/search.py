"""Zeroth-order global search: many candidate parameter sets judged on the hard closed loop at once.

Gradients are local, and on chaotic problems (a swing-up that catches or
whirls) they can be useless far from a good design. :func:`search`
evaluates a whole population of candidates, built by the family and
simulated hard in one vectorised call per chunk (the controller batched),
on a draw that is neither the training batches nor the held-out test set,
and ranks them by success rate, then objective. :func:`perturb` draws such
a population around a start. A search followed by gradient or zeroth-order
refinement is the usual way out of a bad basin.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import combine, is_dynamic, is_trainable, partition
from ..validation import positive_int
from .problem import Problem

__all__ = ["SearchResult", "perturb", "search"]


@dataclasses.dataclass
class SearchResult:
    """Candidates ranked: ``success`` and ``objective`` per candidate, ``order`` best first, the best params."""

    success: np.ndarray
    objective: np.ndarray
    order: np.ndarray
    best: Any
    rollouts: int

    def best_n(self, candidates: Any, k: int) -> Any:
        """The ``k`` best candidates (a batched pytree)."""
        idx = jnp.asarray(self.order[:k])
        return jax.tree.map(lambda a: a[idx] if hasattr(a, "ndim") and a.ndim else a, candidates)


def _nonnegative(v: Any) -> bool:
    # typeshed's numbers.Real declares no __ge__: the comparison is a Real's own.
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v) and v >= 0  # type: ignore[operator]


def perturb(params: Any, n: int, scale: float | dict[str, float] = 0.5, key: jax.Array | None = None) -> Any:
    """``n`` candidates around ``params``: every trainable array plus uniform noise in ``±scale``.

    ``scale`` is a number or a dict of numbers by top-level key of
    ``params`` (pendjax's families keep positive quantities as logarithms,
    so ``scale = 0.5`` is a factor of e^±0.5). The first candidate is
    ``params`` itself. Returns a pytree with a leading axis of ``n``.
    """
    n = positive_int(n, "n")
    if isinstance(scale, dict):
        bad = {k: v for k, v in scale.items() if not _nonnegative(v)}
        if bad:
            raise ValueError(f"scale: every value must be a finite number >= 0, got {bad}")
    elif not _nonnegative(scale):
        raise ValueError(f"scale must be a finite number >= 0 or a dict of them by parameter, got {scale!r}")
    key = jax.random.PRNGKey(0) if key is None else key
    trainable, static = partition(params, is_trainable)
    # Scales per leaf: by the leaf's top-level key when params is a dict.
    paths = [
        jax.tree_util.keystr(p[:1]) for p, leaf in jax.tree_util.tree_flatten_with_path(params)[0] if is_trainable(leaf)
    ]
    leaves = jax.tree.leaves(trainable)
    keys = jax.random.split(key, len(leaves))
    out = []
    for leaf, k, path in zip(leaves, keys, paths):
        s = scale.get(path.strip("[]'\""), 0.0) if isinstance(scale, dict) else scale
        noise = s * jax.random.uniform(k, (n,) + leaf.shape, leaf.dtype, minval=-1.0, maxval=1.0)
        out.append(leaf[None] + noise.at[0].set(0.0))
    it = iter(out)
    batched = [next(it) if t is not None else None for t in trainable]
    return combine(batched, static)


def search(
    problem: Problem,
    candidates: Any,
    *,
    n_states: int | None = None,
    chunk: int = 64,
    key: jax.Array | None = None,
    progress: bool = False,
) -> SearchResult:
    """Judge every candidate (a batched params pytree, leading axis C) on the hard closed loop.

    Each candidate runs on the same ``n_states`` initial states (and
    plants, for a robust problem), drawn with ``key`` (default: a stream of
    the problem's seed that training and the test set do not use). Ranked by
    success rate (``problem.success``), then by the mean hard objective.
    Costs ``C · n_states`` rollouts.
    """
    from ..sim import simulate_batch

    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a pendjax.tune.Problem, got {type(problem).__name__}")
    leaves = [a for a in jax.tree.leaves(partition(candidates, is_trainable)[0])]
    if not leaves:
        raise ValueError("candidates: no floating-point arrays (a batched params pytree, e.g. from perturb)")
    sizes = {int(a.shape[0]) if a.ndim else None for a in leaves}
    if None in sizes or len(sizes) != 1:
        raise ValueError(
            f"candidates: every floating-point array needs the same leading (candidate) axis, got "
            f"shapes {[tuple(a.shape) for a in leaves]}"
        )
    C = cast(int, sizes.pop())  # None ruled out above
    n_states = problem.batch if n_states is None else positive_int(n_states, "n_states")
    chunk = positive_int(chunk, "chunk")
    key = jax.random.PRNGKey(problem.seed + 40_000) if key is None else key
    x0 = problem.sample_x0(key, n_states)
    plants = problem.sample_plants(jax.random.fold_in(key, 1), n_states)
    trainable, static = partition(candidates, is_trainable)
    first = [None if t is None else t[0] for t in trainable]
    ctrl_static = partition(problem.family.build(combine(first, static), False), is_dynamic)[1]
    success_parts: list[np.ndarray] = []
    objective_parts: list[np.ndarray] = []
    starts = range(0, C, chunk)
    if progress:
        from tqdm.auto import tqdm

        starts = tqdm(starts, desc="search", unit="chunk")
    for lo in starts:
        hi = min(C, lo + chunk)
        part = [None if t is None else t[lo:hi] for t in trainable]
        c = hi - lo
        # Build every candidate's hard controller as one batched pytree, then tile over the states. Only the
        # array leaves go through vmap (filter semantics): a controller may hold functions (a Policy's fn).
        ctrl = jax.vmap(lambda t: partition(problem.family.build(combine(t, static), False), is_dynamic)[0])(part)
        ctrl = combine(ctrl, ctrl_static)
        ctrl = jax.tree.map(lambda a: jnp.repeat(a, n_states, axis=0) if hasattr(a, "ndim") and a.ndim else a, ctrl)
        xs = jnp.tile(x0, (c, 1))
        if plants is None:
            traj = simulate_batch(
                problem.plant,
                ctrl,
                xs,
                controller_axis=0,
                x0_axis=0,
                n_steps=problem.n_steps,
                dt=problem.dt,
                method=problem.method,
            )
        else:
            ps = jax.tree.map(lambda a: jnp.tile(a, c) if hasattr(a, "ndim") and a.ndim else a, plants)
            traj = simulate_batch(
                ps,
                ctrl,
                xs,
                plant_axis=0,
                controller_axis=0,
                x0_axis=0,
                n_steps=problem.n_steps,
                dt=problem.dt,
                method=problem.method,
            )
        ok = np.asarray(problem.success(traj, problem.plant)).reshape(c, n_states)
        cost = np.asarray(problem.objective.per_trajectory(traj, False)).reshape(c, n_states)
        success_parts.append(ok.mean(axis=1))
        objective_parts.append(np.where(np.isfinite(cost), cost, np.inf).mean(axis=1))
    success, objective = np.concatenate(success_parts), np.concatenate(objective_parts)
    order = np.lexsort((objective, -success))
    best = jax.tree.map(lambda a: a[int(order[0])] if hasattr(a, "ndim") and a.ndim else a, candidates)
    return SearchResult(success=success, objective=objective, order=order, best=best, rollouts=C * n_states)
