"""A tuning problem, assembled from objects: plant, family, objective, samplers, baselines.

Nothing here routes through names: the plant is any object following the
plant protocol, the family any object with ``build(params, smooth)`` (or a
function ``params -> controller``), the objective any per-trajectory cost,
the samplers any ``(key, n) -> batch``. :class:`~pendjax.tune.TuneConfig`
is a thin adapter that builds a :class:`Problem` for the presets (and for
factories named ``"package.module:function"``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import numbers
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .. import metrics
from .._pytree import combine, filter_jit, is_trainable, partition, register_fields
from ..controllers.base import as_controller
from ..plants.base import describe
from ..signals import Zero
from ..sim import simulate_batch
from ..sim.checks import check_single
from ..sim.integrators import as_integrator, check_name
from ..validation import check_members, check_memory, positive_seconds
from .families import as_family
from .objectives import as_objective

if TYPE_CHECKING:
    from ..sim.trajectory import Trajectory

__all__ = ["Problem", "Box", "RelativeSpread", "Candidate", "evaluate"]


@register_fields
@dataclasses.dataclass(frozen=True)
class Box:
    """Initial states drawn uniformly in the box ``low ≤ x ≤ high`` (one bound per state)."""

    low: tuple
    high: tuple

    def __post_init__(self) -> None:
        low, high = tuple(float(v) for v in self.low), tuple(float(v) for v in self.high)
        if len(low) != len(high):
            raise ValueError(f"Box: low and high must have one entry per state, got {len(low)} and {len(high)}")
        if not all(math.isfinite(v) for v in low + high):
            raise ValueError(f"Box: bounds must be finite, got low={low}, high={high}")
        if not all(lo <= hi for lo, hi in zip(low, high)):
            raise ValueError(
                f"Box: empty initial-state distribution, every low must be <= high (low={low}, high={high})"
            )
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def __call__(self, key: jax.Array, n: int) -> jax.Array:
        lo, hi = jnp.asarray(self.low), jnp.asarray(self.high)
        return lo + (hi - lo) * jax.random.uniform(key, (n, lo.shape[0]))


@register_fields
@dataclasses.dataclass(frozen=True)
class RelativeSpread:
    """Plants drawn around ``nominal``: each named field uniform in ``p (1 ± s)``, one plant per draw.

    The controller keeps its nominal model; this is the simulated plant.
    """

    nominal: Any
    spreads: Mapping[str, float]

    def __post_init__(self) -> None:
        if not self.spreads:
            raise ValueError("plant spreads: give at least one field, e.g. {'m': 0.3}")
        for name, s in self.spreads.items():
            if not hasattr(self.nominal, name):
                raise ValueError(f"plant spreads: {type(self.nominal).__name__} has no field {name!r}")
            if isinstance(s, bool) or not isinstance(s, numbers.Real) or not 0 <= s < 1:
                raise ValueError(
                    f"plant spreads: the spread of {name!r} must be a number in [0, 1) (a relative "
                    f"spread of 1 or more draws non-positive parameters), got {s!r}"
                )
        object.__setattr__(self, "spreads", dict(sorted(self.spreads.items())))

    def __call__(self, key: jax.Array, n: int) -> Any:
        keys = jax.random.split(key, len(self.spreads))
        return self.nominal.replace(
            **{
                name: getattr(self.nominal, name) * (1.0 + s * jax.random.uniform(k, (n,), minval=-1.0, maxval=1.0))
                for (name, s), k in zip(self.spreads.items(), keys)
            }
        )


@register_fields
@dataclasses.dataclass(frozen=True)
class Candidate:
    """A controller to evaluate (a classical baseline, the start, a tuned result): hard, smooth and physical values.

    Its hard controller is the one every reported figure uses; ``smooth`` is
    only for the smooth-vs-hard gap of a report (without it the hard
    controller stands for both). Named apart from :mod:`pendjax.design`,
    which synthesises gains.
    """

    hard: Any
    smooth: Any = None
    physical: Mapping = dataclasses.field(default_factory=dict)

    @classmethod
    def from_family(cls, family: Any, params: Any) -> Candidate:
        family = as_family(family)
        physical = family.physical(params) if callable(getattr(family, "physical", None)) else {}
        return cls(family.build(params, False), family.build(params, True), physical)


def _as_candidate(value, label) -> Candidate:
    if isinstance(value, Candidate):
        return value
    if isinstance(value, tuple) and len(value) == 2:
        return Candidate(
            as_controller(value[0], f"baselines[{label!r}][0]"), as_controller(value[1], f"baselines[{label!r}][1]")
        )
    return Candidate(as_controller(value, f"baselines[{label!r}]"))


def _digest(obj) -> str:
    """A short, process-independent fingerprint of ``obj``'s repr (memory addresses removed)."""
    text = re.sub(r" at 0x[0-9a-fA-F]+", "", repr(obj))
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _digest_params(params) -> str:
    leaves = [np.asarray(leaf) for leaf in jax.tree.leaves(partition(params, is_trainable)[0])]
    h = hashlib.sha1()
    for leaf in leaves:
        h.update(str(leaf.shape).encode() + str(leaf.dtype).encode() + np.ascontiguousarray(leaf).tobytes())
    return h.hexdigest()[:16]


def _positive_int(value, name):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


@register_fields(meta=("horizon", "dt", "batch", "test_batch", "method", "name"))
@dataclasses.dataclass(frozen=True)
class Problem:
    """Everything a tuning run needs, as objects.

    Parameters
    ----------
    plant : plant
        The nominal simulated plant (any object following the plant protocol).
    family : family or callable
        ``build(params, smooth) -> controller`` (see :mod:`pendjax.tune.families`),
        or a function ``params -> controller``.
    initial_states : Box, (low, high) or callable
        ``(key, n) -> x0`` of shape (n, state_dim), or a box.
    objective : objective or callable, optional
        :class:`~pendjax.tune.Objective` (default: ITAE of the positions),
        or ``(traj, smooth) -> (B,)`` costs, or an object with
        ``per_trajectory`` and ``reduce``.
    plants : dict or callable, optional
        Robust tuning: relative spreads of plant fields (``{"m": 0.3}``) or
        any ``(key, n) -> batched plant``; each training and held-out state
        comes with its own plant. Default: the nominal plant only.
    start : pytree, optional
        Initial parameters (default: ``family.init()``). Its floating-point
        arrays are tuned; other leaves are held fixed.
    horizon, dt : float
        Rollout length and integration step, s.
    batch, test_batch : int
        Initial states per training step (drawn afresh each step) and in the
        held-out test set.
    seed, test_seed : int
        Keys of the training draws (folded with the step) and of the test set.
    success : Upright
        When a held-out rollout counts as a success (default: every angle of
        the plant within 2° of upright and slower than 0.5 rad/s over the last 0.5 s).
    baselines : mapping of str to controller, (hard, smooth) or Candidate
        Fixed designs to compare with on the same held-out states.
    input_limit : float, optional
        The actuator limit, for the "time saturated" metric.
    method : integrator
        :class:`~pendjax.sim.RK4` (default), :class:`~pendjax.sim.Euler`, or
        any hashable object with ``step(f, t, y, dt)``; a name (``"rk4"``)
        is parsed once into its object.
    name : str
        For reports.
    """

    plant: Any
    family: Any
    initial_states: Any
    objective: Any = None
    plants: Any = None
    start: Any = None
    horizon: float = 2.0
    dt: float = 1e-3
    batch: int = 128
    test_batch: int = 256
    seed: int = 0
    test_seed: int = 1
    success: metrics.Upright = metrics.Upright()
    baselines: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    input_limit: float | None = None
    method: Any = "rk4"
    name: str = ""

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass normalisation)
        info = describe(self.plant)
        set_("family", as_family(self.family))
        set_("objective", as_objective(self.objective, self.plant))
        init = self.initial_states
        if isinstance(init, Box) or not callable(init):
            if not isinstance(init, Box):
                try:
                    low, high = init
                except (TypeError, ValueError):
                    raise ValueError(
                        "initial_states must be a Box, a (low, high) pair or a function (key, n) -> "
                        f"x0; got {type(init).__name__}"
                    ) from None
                init = Box(low, high)
            if len(init.low) != info.state_dim:
                raise ValueError(
                    f"initial_states: the box needs {info.state_dim} bounds (one per state of "
                    f"{info.name}), got {len(init.low)}"
                )
            set_("initial_states", init)
        if isinstance(self.plants, Mapping):
            set_("plants", RelativeSpread(self.plant, self.plants) if self.plants else None)
        elif self.plants is not None and not callable(self.plants):
            raise ValueError(
                f"plants must be relative spreads (a dict), a function (key, n) -> plants, or None; "
                f"got {type(self.plants).__name__}"
            )
        set_("method", as_integrator(self.method))
        set_("horizon", positive_seconds(self.horizon, "horizon"))
        set_("dt", positive_seconds(self.dt, "dt"))
        if not self.dt < self.horizon:
            raise ValueError(f"dt ({self.dt} s) must be smaller than the horizon ({self.horizon} s)")
        set_("batch", _positive_int(self.batch, "batch"))
        set_("test_batch", _positive_int(self.test_batch, "test_batch"))
        for key in ("seed", "test_seed"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise ValueError(f"{key} must be an integer, got {v!r}")
        if not isinstance(self.success, metrics.Upright) and not callable(self.success):
            raise ValueError(
                f"success must be a criterion (traj, plant) -> bool per trajectory, e.g. "
                f"pendjax.metrics.Upright; got {type(self.success).__name__}"
            )
        if isinstance(self.success, metrics.Upright):
            self.success.indices(self.plant)
        if self.input_limit is not None:
            set_("input_limit", float(self.input_limit))
        if self.start is None:
            if not callable(getattr(self.family, "init", None)):
                raise ValueError("start: give the initial parameters (the family has no init())")
            try:
                set_("start", self.family.init())
            except NotImplementedError:
                raise ValueError(
                    "start: give the initial parameters (the family has no classical starting point of its own)"
                ) from None
            except (TypeError, ValueError) as e:
                raise ValueError(f"start: the family has no default starting point ({e}); give start=") from None
        if not jax.tree.leaves(partition(self.start, is_trainable)[0]):
            raise ValueError("start: the parameters have no floating-point array to tune")
        set_("baselines", {str(label): _as_candidate(v, label) for label, v in dict(self.baselines).items()})
        self._check_shapes(info)

    def _check_shapes(self, info):
        """Trace the samplers and the family once, so a mismatch is an error now, not deep in a run."""
        key = jax.random.PRNGKey(0)
        try:
            x = jax.eval_shape(lambda k: self.sample_x0(k, 3), key)
        except Exception as e:
            raise ValueError(f"initial_states: the sampler failed for (key, 3): {type(e).__name__}: {e}") from None
        if getattr(x, "shape", None) != (3, info.state_dim):
            raise ValueError(
                f"initial_states: the sampler must return shape (n, {info.state_dim}), got "
                f"{getattr(x, 'shape', x)} for n = 3"
            )
        if self.plants is not None:
            try:
                jax.eval_shape(lambda k: self.sample_plants(k, 3), key)
            except Exception as e:
                raise ValueError(f"plants: the sampler failed for (key, 3): {type(e).__name__}: {e}") from None
            # A few concrete draws: a sampler that leaves the model's range is named now. (Rarer bad draws
            # inside training make their rollouts NaN, and the step is rejected and counted.)
            check_members(self.sample_plants(key, 8), 0, "plants")
        for smooth in (True, False):
            controller = as_controller(self.family.build(self.start, smooth), f"family.build(start, smooth={smooth})")
            check_single(
                self.plant,
                controller,
                jnp.zeros(info.state_dim),
                self.dt,
                self.n_steps,
                self.method,
                Zero(),
            )
        # Rollouts of the larger of the two batches (training is about 2x the forward pass per step, and
        # reverse mode more: this catches only what cannot fit at all).
        check_memory(
            "Problem (horizon / dt steps, batch)",
            self.n_steps,
            1,
            info.state_dim,
            info.input_dim,
            jnp.result_type(float),
            batch=max(self.batch, self.test_batch),
        )

    # ------------------------------------------------------------ sampling

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon / self.dt))

    def sample_x0(self, key: jax.Array, n: int) -> jax.Array:
        """``n`` initial states, shape (n, state_dim)."""
        return jnp.asarray(self.initial_states(key, n))

    def sample_plants(self, key: jax.Array, n: int) -> Any:
        """``n`` plants from the plant sampler (``None`` without one)."""
        return None if self.plants is None else self.plants(key, n)

    def train_batch(self, step: int | jax.Array) -> tuple[jax.Array, Any]:
        """The training draw of ``step``: ``(x0, plants)``, from ``fold_in(seed, step)``."""
        key = jax.random.fold_in(jax.random.PRNGKey(self.seed), step)
        return self.sample_x0(key, self.batch), self.sample_plants(jax.random.fold_in(key, 1), self.batch)

    def test_set(self) -> tuple[jax.Array, Any]:
        """The held-out initial states (and plants, when robust), from ``test_seed``."""
        return _held_out(self, n=self.test_batch, validation=False)

    def validation_set(self, n: int | None = None) -> tuple[jax.Array, Any]:
        """A second held-out draw, independent of the test set, for choosing the best parameters of a run."""
        n = self.test_batch if n is None else _positive_int(n, "validation_batch")
        return _held_out(self, n=n, validation=True)

    # ------------------------------------------------------------ rollouts and costs

    def rollouts(self, controller: Any, x0: ArrayLike, plants: Any = None, checkpoint: bool = False) -> Trajectory:
        """Hard or smooth rollouts of ``controller`` from ``x0`` (B, n), on ``plants`` (batched) or the nominal plant."""
        # Several processes: the batch is laid over the global mesh by the caller (pendjax.distributed), and a
        # shard_map over this process's devices alone would fight that layout; XLA splits the batch instead.
        shard = False if jax.process_count() > 1 else None
        if plants is None:
            return simulate_batch(
                self.plant,
                controller,
                x0,
                n_steps=self.n_steps,
                dt=self.dt,
                method=self.method,
                checkpoint=checkpoint,
                shard=shard,
            )
        return simulate_batch(
            plants,
            controller,
            x0,
            plant_axis=0,
            x0_axis=0,
            n_steps=self.n_steps,
            dt=self.dt,
            method=self.method,
            checkpoint=checkpoint,
            shard=shard,
        )

    def rollout_one(self, controller: Any, x0: ArrayLike, plant: Any = None, checkpoint: bool = False) -> Trajectory:
        """One rollout from ``x0`` (n,) on ``plant`` (default: the nominal plant); traceable, vmappable."""
        from ..sim import simulate

        return simulate(
            self.plant if plant is None else plant,
            controller,
            x0,
            n_steps=self.n_steps,
            dt=self.dt,
            method=self.method,
            checkpoint=checkpoint,
        )

    def loss(self, params: Any, x0: ArrayLike, plants: Any = None) -> jax.Array:
        """Smooth objective of the smooth controller on the batch ``x0`` (and ``plants``)."""
        traj = self.rollouts(self.family.build(params, True), x0, plants=plants, checkpoint=True)
        return self.objective.reduce(self.objective.per_trajectory(traj, True))

    def evaluate(self, hard: Any, smooth: Any = None, x0: ArrayLike | None = None, plants: Any = None) -> dict:
        """Held-out metrics of a design (default: on the test set); see :func:`evaluate`."""
        if x0 is None:
            x0, plants = self.test_set()
        return evaluate(self, hard, hard if smooth is None else smooth, x0, plants)

    def score(self, hard: Any, x0: ArrayLike | None = None, plants: Any = None) -> dict:
        """Success rate and hard objective of the hard controller ``hard`` (default: on the test set).

        The two numbers a tuning run ranks its candidates by (see
        :func:`evaluate` for the full set of metrics); one batch of hard
        rollouts.
        """
        if x0 is None:
            x0, plants = self.test_set()
        return _score_floats(_controller_score(self, hard, x0, plants))

    def evaluate_params(self, params: Any, x0: ArrayLike | None = None, plants: Any = None, family: Any = None) -> dict:
        """:meth:`evaluate` of the family's design at ``params`` (built inside one compiled program).

        ``family`` defaults to the problem's (a schedule's stage passes its
        own sharpness).
        """
        if x0 is None:
            x0, plants = self.test_set()
        trainable, static = partition(params, is_trainable)
        family = self.family if family is None else family
        return _metric_floats(_family_metrics(self, family, trainable, static, x0, plants), self.input_limit)

    def score_params(self, params: Any, x0: ArrayLike | None = None, plants: Any = None) -> dict:
        """:meth:`score` of the family's hard design at ``params`` (built inside one compiled program)."""
        if x0 is None:
            x0, plants = self.test_set()
        trainable, static = partition(params, is_trainable)
        return _score_floats(_family_score(self, trainable, static, x0, plants))

    def designs(self, params: Any = None) -> dict:
        """label -> :class:`Candidate`: ``"tuned"`` (for ``params``), ``"classical (start)"``, then the baselines."""
        out: dict[str, Candidate] = {}
        if params is not None:
            out["tuned"] = Candidate.from_family(self.family, params)
        out["classical (start)"] = Candidate.from_family(self.family, self.start)
        out.update(self.baselines)
        return out

    def fingerprint(self) -> dict:
        """What must match for a run to resume: settings and digests of every object that shapes training."""
        return {
            "horizon": self.horizon,
            "dt": self.dt,
            "batch": self.batch,
            "test_batch": self.test_batch,
            "seed": self.seed,
            "test_seed": self.test_seed,
            # A checkpoint of the default names it "rk4", as before integrators were objects.
            "method": check_name(self.method) or _digest(self.method),
            "plant": _digest(self.plant),
            "family": _digest(self.family),
            "objective": _digest(self.objective),
            "initial_states": _digest(self.initial_states),
            "plants": _digest(self.plants),
            "success": _digest(self.success),
            "start": _digest_params(self.start),
        }

    def describe(self) -> str:
        """One line for reports: family on plant."""
        fam = getattr(self.family, "name", type(self.family).__name__)
        return self.name or f"{fam} on {describe(self.plant).name}"


def evaluate(problem: Problem, controller_hard: Any, controller_smooth: Any, x0: ArrayLike, plants: Any = None) -> dict:
    """Held-out metrics: hard objective, success rate, effort, chattering, saturation, and the smooth-vs-hard gap.

    The success criterion and the objective are the problem's; every number
    but ``objective_smooth`` and the gap comes from the hard closed loop.
    One compiled program per structure (plant, controllers, batch shape):
    the values of the problem and of the controllers are its arguments.
    """
    return _metric_floats(
        _controller_metrics(problem, controller_hard, controller_smooth, x0, plants), problem.input_limit
    )


# ------------------------------------------------------------------ compiled parts
# Module-level programs with the problem as an argument: its values (plant parameters, bounds, seeds, limits)
# are traced, its structure (horizon, dt, batch, method, the kinds of its objects) is the compilation key.


@functools.partial(filter_jit, static_argnames=("n", "validation"))
def _held_out(problem, *, n, validation):
    key = jax.random.PRNGKey(problem.test_seed + 10_000)
    if validation:
        return problem.sample_x0(jax.random.fold_in(key, 2), n), problem.sample_plants(jax.random.fold_in(key, 3), n)
    return problem.sample_x0(key, n), problem.sample_plants(jax.random.fold_in(key, 1), n)


def _metric_arrays(problem, controller_hard, controller_smooth, x0, plants):
    hard = problem.rollouts(controller_hard, x0, plants=plants)
    smooth = problem.rollouts(controller_smooth, x0, plants=plants)
    cost_hard = problem.objective.per_trajectory(hard, False)
    cost_smooth = problem.objective.per_trajectory(smooth, True)
    ok = problem.success(hard, problem.plant)
    finite = jnp.isfinite(cost_hard)
    limit = problem.input_limit
    return {
        "objective_hard": jnp.mean(jnp.where(finite, cost_hard, jnp.nan)),
        "objective_smooth": jnp.mean(cost_smooth),
        "smooth_hard_gap": jnp.mean(cost_smooth - cost_hard),
        "success_rate": jnp.mean(ok),
        "effort": jnp.mean(jnp.sum(hard.us**2, axis=(-2, -1)) * problem.dt),
        "chattering_tv": jnp.mean(metrics.total_variation(hard.us)),
        "time_saturated": None if limit is None else jnp.mean(jnp.abs(hard.us) >= limit * (1 - 1e-9)),
        "finite": jnp.all(finite),
        "cvar90_hard": jnp.mean(
            jax.lax.top_k(jnp.where(finite, cost_hard, jnp.inf), max(1, cost_hard.shape[0] // 10))[0]
        ),
    }


def _metric_floats(arrays, limit) -> dict:
    return {k: (None if v is None else bool(v) if k == "finite" else float(v)) for k, v in arrays.items()}


def _score_arrays(problem, controller_hard, x0, plants):
    traj = problem.rollouts(controller_hard, x0, plants=plants)
    cost = problem.objective.per_trajectory(traj, False)
    finite = jnp.isfinite(cost)
    return {
        "success_rate": jnp.mean(problem.success(traj, problem.plant)),
        "objective_hard": jnp.mean(jnp.where(finite, cost, jnp.nan)),
        "finite": jnp.all(finite),
    }


def _score_floats(arrays) -> dict:
    return {
        "success_rate": float(arrays["success_rate"]),
        "objective_hard": float(arrays["objective_hard"]),
        "finite": bool(arrays["finite"]),
    }


_controller_metrics = filter_jit(_metric_arrays)
_controller_score = filter_jit(_score_arrays)


@filter_jit
def _family_metrics(problem, family, trainable, static, x0, plants):
    params = combine(trainable, static)
    return _metric_arrays(problem, family.build(params, False), family.build(params, True), x0, plants)


@filter_jit
def _family_score(problem, trainable, static, x0, plants):
    return _score_arrays(problem, problem.family.build(combine(trainable, static), False), x0, plants)
