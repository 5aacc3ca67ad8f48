"""Gradient health of a tuning problem at given parameters, measured, with verdicts a user can act on.

:func:`diagnose` measures, for the smooth loss the optimiser descends:

* the analytic gradient against central finite differences of the same loss
  (per parameter for small families, along random directions for large ones);
* its signal-to-noise ratio across independent batch draws (how much of a
  step is the state of the draw rather than the design);
* how its norm, its SNR and the finite-difference agreement change with the
  horizon, and the horizon beyond which it stops being useful;
* how concentrated it is: the share carried by the few largest
  per-trajectory gradients (a few chaotic rollouts can dominate a step);
* degenerate directions: parameters that always get the same gradient
  (equal poles of a symmetric start) and dead ones that get none;
* the smooth–hard gap of the objective against the surrogate sharpness;
* descent itself: the optimiser's first steps, taken as a run would take
  them, on the smooth and on the hard loss, and at smaller step sizes when
  its own climbs (an accurate gradient with too long a step still climbs).

The verdicts name what to do about each finding (a horizon curriculum, a
sharpness homotopy, robust aggregation, a larger batch, another start or
parametrisation), and say so when the gradient is healthy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._pytree import combine, is_trainable, partition
from ..actuators import sharpness_of
from .engine import with_sharpness
from .estimators import BatchLoss
from .problem import Problem

if TYPE_CHECKING:
    import optax

__all__ = ["Diagnosis", "diagnose"]


@dataclasses.dataclass
class Diagnosis:
    """What :func:`diagnose` measured (arrays over the flat trainable parameters, named in ``names``)."""

    names: list
    gradient: np.ndarray
    finite_difference: np.ndarray
    fd_mode: str
    fd_error: float
    fd_settled: bool
    draws: np.ndarray
    snr: float
    snr_per_parameter: np.ndarray
    horizons: list
    useful_horizon: float | None
    sharpness: list
    top_share: float
    top_count: int
    batch_size: int
    equal_pairs: list
    dead: list
    verdicts: list
    descent: list = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}

    def text(self) -> str:
        """The verdicts and the key figures, as a short report."""
        lines = ["# Gradient health", ""]
        lines += [f"- {v}" for v in self.verdicts]
        lines += ["", "| horizon [s] | gradient norm | SNR | finite-difference error |", "|---|---|---|---|"]
        lines += [
            f"| {h['horizon']:g} | {h['grad_norm']:.3g} | {h['snr']:.2f} | {h['fd_error']:.2g} |" for h in self.horizons
        ]
        if self.descent:
            lines += [
                "",
                "| step scale | steps | smooth loss: start → end | hard loss: start → end |",
                "|---|---|---|---|",
            ]
            lines += [
                f"| ×{r['scale']:g} | {r['steps']} | {r['smooth'][0]:.4g} → {r['smooth'][-1]:.4g} | "
                f"{r['hard'][0]:.4g} → {r['hard'][-1]:.4g} |"
                for r in self.descent
            ]
        if self.sharpness:
            lines += ["", "| sharpness | smooth loss | smooth − hard gap |", "|---|---|---|"]
            lines += [f"| {s['sharpness']:g} | {s['loss']:.4g} | {s['gap']:.3g} |" for s in self.sharpness]
        return "\n".join(lines) + "\n"


def _path_name(path) -> str:
    """``theta``, ``hidden[0].w``: a readable name for a pytree path."""
    out = ""
    for key in path:
        if isinstance(key, jax.tree_util.DictKey):
            out += ("." if out else "") + str(key.key)
        elif isinstance(key, jax.tree_util.GetAttrKey):
            out += ("." if out else "") + key.name
        elif isinstance(key, jax.tree_util.SequenceKey):
            out += f"[{key.idx}]"
        else:
            out += str(key)
    return out or "params"


def _names(params) -> list:
    """Names of the flat trainable parameters, in ``ravel_pytree`` order: the path in ``params``, then the index."""
    out = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        if not is_trainable(leaf):
            continue
        base = _path_name(path)
        n = int(np.size(leaf))
        out += [base] if n == 1 else [f"{base}[{i}]" for i in range(n)]
    return out


def _snr(G):
    """``‖mean‖ / rms(deviation)`` over the rows of ``G`` (draws × parameters), and per parameter."""
    mean = G.mean(axis=0)
    dev = G - mean
    noise = np.sqrt(np.mean(np.sum(dev**2, axis=1)))
    per = np.abs(mean) / (G.std(axis=0, ddof=1) + 1e-300) if G.shape[0] > 1 else np.full(G.shape[1], np.inf)
    return float(np.linalg.norm(mean) / (noise + 1e-300)), per


def _family_sharpness(family: Any) -> float | None:
    """The family's own ``sharpness``, else that of its first smooth surrogate (``None``: it has none)."""
    value = getattr(family, "sharpness", None)
    value = sharpness_of(family) if value is None else value
    return None if value is None else float(value)


def diagnose(
    problem: Problem,
    params: Any = None,
    *,
    draws: int = 8,
    horizons: Sequence[float] | None = None,
    sharpness: Sequence[float] | None = None,
    fd_step: float = 1e-5,
    fd_directions: int = 6,
    max_coordinates: int = 16,
    seed: int = 0,
    optimizer: optax.GradientTransformation | None = None,
    descent_steps: int = 10,
) -> Diagnosis:
    """Measure the gradient of ``problem``'s smooth loss at ``params`` (default: ``problem.start``).

    Parameters
    ----------
    problem : Problem
    params : pytree, optional
    draws : int
        Independent training draws for the signal-to-noise ratio (the first
        ``draws`` draws a run would see).
    horizons : sequence of float, optional
        Horizons (s) to compare (default: 10 %, 25 %, 50 %, 75 % and 100 % of
        the problem's).
    sharpness : sequence of float, optional
        Surrogate sharpness values for the smooth–hard gap (default: ×¼, ×½,
        ×1, ×2, ×4 the family's; skipped for families without one).
    fd_step : float
        Relative step of the central differences.
    fd_directions : int
        Random directions for the finite-difference check when the family
        has more than ``max_coordinates`` parameters (else every coordinate).
    seed : int
        Key of the random directions.
    optimizer : optax.GradientTransformation, optional
        The optimiser whose first steps are tried (default: what :func:`tune`
        uses, :func:`~pendjax.tune.default_optimizer` for 150 steps). It
        runs on the flattened trainable parameters.
    descent_steps : int
        Its first steps, taken as :func:`tune` takes them (the training draw
        of each step), without step control; the smooth and the hard loss
        are measured on the first draw before and after each. When they
        climb, the same steps are tried at ×¼ and ×1/16 of the step size.
        0 skips this.

    Returns
    -------
    Diagnosis
    """
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a pendjax.tune.Problem, got {type(problem).__name__}")
    if isinstance(draws, (bool, np.bool_)) or not isinstance(draws, (int, np.integer)) or draws < 2:
        raise ValueError(f"draws must be an integer >= 2 (a noise estimate needs two), got {draws!r}")
    draws = int(draws)
    if (
        isinstance(descent_steps, (bool, np.bool_))
        or not isinstance(descent_steps, (int, np.integer))
        or descent_steps < 0
    ):
        raise ValueError(f"descent_steps must be a non-negative integer, got {descent_steps!r}")
    if optimizer is not None and not (
        callable(getattr(optimizer, "init", None)) and callable(getattr(optimizer, "update", None))
    ):
        raise ValueError(f"optimizer must be an optax GradientTransformation, got {type(optimizer).__name__}")
    params = problem.start if params is None else params
    trainable, static = partition(params, is_trainable)
    flat, unravel = ravel_pytree(trainable)
    p = flat.shape[0]
    names = _names(params)

    def loss_fn(prob):
        @jax.jit
        def f(v, x0, plants):
            return prob.loss(combine(unravel(v), static), x0, plants)

        return f, jax.jit(jax.grad(f))

    batches = [problem.train_batch(i) for i in range(draws)]
    f_full, g_full = loss_fn(problem)
    G = np.stack([np.asarray(g_full(flat, *b)) for b in batches])
    grad0 = G[0]

    # Finite differences of the same smooth loss on the first draw.
    rng = np.random.default_rng(seed)
    if p <= max_coordinates:
        dirs, fd_mode = np.eye(p), "coordinates"
    else:
        dirs = rng.standard_normal((fd_directions, p))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        fd_mode = f"{fd_directions} random directions"

    def fd_along(f, v0, batch, d, factor=1.0):
        h = factor * fd_step * max(1.0, float(np.linalg.norm(v0)))
        return (float(f(v0 + h * d, *batch)) - float(f(v0 - h * d, *batch))) / (2 * h)

    # Two step sizes: differences that settle as the step shrinks but disagree with the analytic gradient
    # mean a broken gradient; differences that move with the step mean a loss too rough to check there.
    fd = np.array([fd_along(f_full, flat, batches[0], jnp.asarray(d)) for d in dirs])
    fd_small = np.array([fd_along(f_full, flat, batches[0], jnp.asarray(d), 0.1) for d in dirs])
    analytic = dirs @ grad0
    scale = max(np.max(np.abs(analytic)), np.max(np.abs(fd)), 1e-300)
    fd_error = float(min(np.max(np.abs(fd - analytic)), np.max(np.abs(fd_small - analytic))) / scale)
    fd_settled = bool(np.max(np.abs(fd - fd_small)) <= 0.1 * max(np.max(np.abs(fd)), 1e-300))

    snr, snr_per = _snr(G)

    # Per-trajectory gradients: how much the largest few carry.
    # One compiled program: called eagerly, vmap(grad) of the rollout dispatched ~200 small programs, each
    # compiled on first use (the rollout inside was jitted already), and so did the per-row ravel below.
    @jax.jit
    def per_trajectory(t, x0, plants):
        costs, per = BatchLoss(problem, static, x0, plants).per_trajectory(t)
        return costs, jax.vmap(lambda tree: ravel_pytree(tree)[0])(per)

    costs, per_flat = per_trajectory(trainable, *batches[0])
    per_flat = np.asarray(per_flat)
    norms = np.linalg.norm(per_flat, axis=1)
    norms = np.where(np.isfinite(norms), norms, np.inf)
    top_count = max(1, int(np.ceil(0.05 * len(norms))))
    total = float(np.sum(norms)) if np.all(np.isfinite(norms)) else np.inf
    top_share = float(np.sum(np.sort(norms)[-top_count:]) / total) if np.isfinite(total) and total > 0 else 1.0

    # Horizons.
    hs = sorted(
        set(
            float(h)
            for h in (horizons if horizons is not None else [problem.horizon * f for f in (0.1, 0.25, 0.5, 0.75, 1.0)])
        )
    )
    hs = [h for h in hs if h > problem.dt]
    horizon_rows = []
    for h in hs:
        prob_h = problem if abs(h - problem.horizon) < 1e-12 else dataclasses.replace(problem, horizon=h)
        f_h, g_h = (f_full, g_full) if prob_h is problem else loss_fn(prob_h)
        Gh = G if prob_h is problem else np.stack([np.asarray(g_h(flat, *b)) for b in batches[: max(2, draws // 2)]])
        snr_h, _ = _snr(Gh)
        mean = Gh.mean(axis=0)
        d = mean / (np.linalg.norm(mean) + 1e-300)
        an_h = float(Gh[0] @ d)
        err_h = min(
            abs(fd - an_h) / max(abs(fd), abs(an_h), 1e-300)
            for fd in (fd_along(f_h, flat, batches[0], jnp.asarray(d), factor) for factor in (1.0, 0.1))
        )
        horizon_rows.append(
            {
                "horizon": h,
                "grad_norm": float(np.mean(np.linalg.norm(Gh, axis=1))),
                "snr": snr_h,
                "fd_error": float(err_h),
            }
        )
    # The longest horizon up to which every shorter one is also useful.
    useful_horizon = None
    for r in horizon_rows:
        if r["snr"] >= 1.0 and r["fd_error"] < 0.1:
            useful_horizon = r["horizon"]
        else:
            break

    # Sharpness.
    sharp_rows = []
    base = _family_sharpness(problem.family)
    values = sharpness if sharpness is not None else ([base * f for f in (0.25, 0.5, 1.0, 2.0, 4.0)] if base else [])
    for s in values:
        try:
            fam = with_sharpness(problem.family, s)
        except ValueError:
            break
        prob_s = dataclasses.replace(problem, family=fam)
        m = prob_s.evaluate(fam.build(params, False), fam.build(params, True), *batches[0])
        sharp_rows.append(
            {
                "sharpness": float(s),
                "loss": m["objective_smooth"],
                "gap": m["smooth_hard_gap"],
                "hard": m["objective_hard"],
            }
        )

    # Degenerate and dead directions, over the draws.
    equal_pairs, dead = [], []
    colnorm = np.linalg.norm(G, axis=0)
    big = np.max(colnorm) if colnorm.size else 0.0
    for i in range(p):
        if colnorm[i] <= 1e-9 * max(big, 1e-300):
            dead.append(i)
    for i in range(p):
        for j in range(i + 1, p):
            if i in dead or j in dead:
                continue
            if np.max(np.abs(G[:, i] - G[:, j])) <= 1e-6 * max(colnorm[i], colnorm[j]) / np.sqrt(draws):
                equal_pairs.append((i, j))

    descent = (
        _descent(problem, flat, unravel, static, f_full, g_full, batches[0], optimizer, int(descent_steps))
        if descent_steps
        else []
    )

    diag = Diagnosis(
        names=names,
        gradient=grad0,
        finite_difference=fd,
        fd_mode=fd_mode,
        fd_error=fd_error,
        fd_settled=fd_settled,
        draws=G,
        snr=snr,
        snr_per_parameter=snr_per,
        horizons=horizon_rows,
        useful_horizon=useful_horizon,
        sharpness=sharp_rows,
        top_share=top_share,
        top_count=top_count,
        batch_size=int(len(norms)),
        equal_pairs=equal_pairs,
        dead=dead,
        verdicts=[],
        descent=descent,
    )
    diag.verdicts = _verdicts(diag, problem)
    return diag


def _descent(problem, flat, unravel, static, f, g, first, optimizer, n_steps) -> list:
    """The optimiser's first ``n_steps`` steps at step scale 1, and at ¼ and 1/16 when scale 1 climbs.

    Each row: ``scale``, ``steps``, and the smooth and hard losses on the
    first draw at the start and after every step (``smooth``, ``hard``).
    """
    import optax

    from .engine import default_optimizer

    opt = optax.with_extra_args_support(optimizer if optimizer is not None else default_optimizer(150))

    def hard(v):
        return problem.score(problem.family.build(combine(unravel(v), static), False), *first)["objective_hard"]

    smooth0, hard0 = float(f(flat, *first)), hard(flat)
    rows = []
    for scale in (1.0, 0.25, 0.0625):
        v, state = flat, opt.init(flat)
        smooth, hards = [smooth0], [hard0]
        for step in range(n_steps):
            batch = problem.train_batch(step)
            grad = g(v, *batch)
            # As tune passes them: the step's loss, its gradient and its loss function (optax.lbfgs uses them).
            updates, state = opt.update(
                grad, state, v, value=f(v, *batch), grad=grad, value_fn=lambda w, batch=batch: f(w, *batch)
            )
            v = optax.apply_updates(v, scale * updates)
            smooth.append(float(f(v, *first)))
            hards.append(hard(v))
        rows.append(
            {"scale": scale, "steps": n_steps, "smooth": smooth, "hard": hards, "default_optimizer": optimizer is None}
        )
        if not _climbs(rows[-1]):
            break
    return rows


def _climbs(row) -> bool:
    """The smooth or the hard loss ends higher than it started (or not finite)."""
    return any(not (np.isfinite(v[-1]) and v[-1] <= v[0]) for v in (row["smooth"], row["hard"]))


def _groups(pairs) -> list:
    """Connected groups of the equal-gradient pairs, each sorted."""
    parent: dict[int, int] = {}

    def find(i):
        while parent.setdefault(i, i) != i:
            i = parent[i]
        return i

    for i, j in pairs:
        parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in parent:
        groups.setdefault(find(i), []).append(i)
    return sorted(sorted(g) for g in groups.values())


def _verdicts(d: Diagnosis, problem: Problem) -> list:
    out = []
    short = d.horizons[0] if d.horizons else None
    if not np.isfinite(d.gradient).all():
        out.append(
            "the gradient is not finite at these parameters: the smooth loss is NaN/Inf for some draw "
            "(a diverging rollout); start from a design that holds, or shorten the horizon"
        )
    if d.fd_error > 0.1:
        if d.fd_settled:
            out.append(
                f"the analytic gradient does NOT match finite differences of the same loss (error "
                f"{d.fd_error:.2g}, {d.fd_mode}), which settle as the step shrinks: a stop_gradient or a "
                "non-differentiable element in the smooth controller, or a bug — fix before tuning"
            )
        elif short is not None and short["fd_error"] <= 0.1:
            out.append(
                f"analytic and finite-difference gradients agree at short horizons but not at "
                f"{problem.horizon:g} s (error {d.fd_error:.2g}; the differences move as the step "
                "shrinks): the smooth loss is rough there (chaotic sensitivity), a local gradient says "
                "little about a step"
            )
        else:
            out.append(
                f"finite differences of the smooth loss do not settle as the step shrinks, even at "
                f"{d.horizons[0]['horizon']:g} s (error {d.fd_error:.2g}): the loss is too rough at that "
                "scale to check the gradient (steep surrogates or chaotic rollouts); a local gradient "
                "says little about a step"
            )
    else:
        out.append(f"the analytic gradient matches central finite differences (error {d.fd_error:.1g}, {d.fd_mode})")
    if d.useful_horizon is not None and d.useful_horizon < problem.horizon - 1e-9:
        out.append(
            f"gradients stop being useful beyond {d.useful_horizon:g} s (SNR < 1 or finite differences "
            f"disagree at longer horizons): use a horizon curriculum, Schedule(horizon=((0, "
            f"{d.useful_horizon:g}), ...))"
        )
    elif d.useful_horizon is None and d.horizons:
        out.append(
            f"the gradient is not useful even at {d.horizons[0]['horizon']:g} s (SNR "
            f"{d.horizons[0]['snr']:.2f}, finite-difference error {d.horizons[0]['fd_error']:.2g})"
        )
    if len(d.horizons) >= 2:
        growth = d.horizons[-1]["grad_norm"] / max(d.horizons[0]["grad_norm"], 1e-300)
        if growth > 1e3:
            out.append(
                f"the gradient norm grows {growth:.2g}× from {d.horizons[0]['horizon']:g} s to "
                f"{d.horizons[-1]['horizon']:g} s: exploding sensitivities"
            )
    if d.snr < 1.0:
        out.append(
            f"the gradient is mostly noise of the batch draw (SNR {d.snr:.2f} across draws): a larger "
            "batch, robust aggregation (RobustAggregate(TrimmedMean(0.1)) or RobustAggregate(Median())) or a "
            "zeroth-order estimate over the hard loop"
        )
    else:
        out.append(f"the gradient is consistent across batch draws (SNR {d.snr:.2f})")
    if d.top_share > 0.5:
        out.append(
            f"the gradient is dominated by a few trajectories: {d.top_count} of {d.batch_size} carry "
            f"{100 * d.top_share:.0f} % of the per-trajectory gradient norm (robust aggregation, "
            "RobustAggregate(TrimmedMean(0.1)) or RobustAggregate(ClippedMean(3.0)), keeps them from "
            "steering the step)"
        )
    for group in _groups(d.equal_pairs):
        out.append(
            "parameters " + ", ".join(d.names[i] for i in group) + " get the same gradient in every draw: "
            "the family is tuning their common value only (a symmetric start); start them apart or use an "
            "ordered parametrisation (PolePlacementFamily(pole_kind='ordered'))"
        )
    if d.dead:
        out.append(
            "no gradient reaches "
            + ", ".join(d.names[i] for i in d.dead)
            + ": dead parameters (outside the active region of their switch, or unused)"
        )
    if len(d.sharpness) >= 2:
        gaps = [abs(r["gap"]) / max(abs(r["hard"]), 1e-300) for r in d.sharpness]
        here = next(
            (r for r in d.sharpness if abs(r["sharpness"] - (_family_sharpness(problem.family) or np.nan)) < 1e-12),
            d.sharpness[len(d.sharpness) // 2],
        )
        rel = abs(here["gap"]) / max(abs(here["hard"]), 1e-300)
        if rel > 0.2:
            out.append(
                f"the smooth objective is {100 * rel:.0f} % off the hard one at sharpness {here['sharpness']:g} "
                f"(min {100 * min(gaps):.0f} % over the sharpness tried): the surrogate misleads; a sharpness "
                "homotopy, Schedule(sharpness=...), ends on the sharp one"
            )
    if d.descent:
        first = d.descent[0]
        k = first["steps"]

        def moved(row):
            return (
                f"the smooth loss {row['smooth'][0]:.4g} → {row['smooth'][-1]:.4g}, the hard loss "
                f"{row['hard'][0]:.4g} → {row['hard'][-1]:.4g}"
            )

        if not _climbs(first):
            out.append(f"the optimiser's first {k} steps descend ({moved(first)})")
        else:
            good = next((r for r in d.descent[1:] if not _climbs(r)), None)
            lr = (
                f" (lr = {0.2 * good['scale']:g} for the default optimiser)"
                if good is not None and good.get("default_optimizer")
                else ""
            )
            advice = (
                f"at ×{good['scale']:g} of it they descend ({moved(good)}): use a step size {1 / good['scale']:g}× "
                f"smaller{lr}"
                if good is not None
                else f"and still at ×{d.descent[-1]['scale']:g} of it ({moved(d.descent[-1])}): look at the "
                "objective and the start before the step size"
            )
            out.append(
                f"the loss CLIMBS at the optimiser's step size: its first {k} steps raise it ({moved(first)}); "
                + advice
                + " (tune's StepControl halves the step when the first step climbs or the loss runs "
                "away, but a step size that works from the start saves those steps)"
            )
    if not any(
        (
            "NOT" in v
            or "noise" in v
            or "dominated" in v
            or "stop being" in v
            or "same gradient" in v
            or "dead" in v
            or "misleads" in v
            or "rough" in v
            or "not useful" in v
            or "not finite" in v
            or "CLIMBS" in v
        )
        for v in out
    ):
        out.append("healthy: plain gradient descent should work here")
    return out
