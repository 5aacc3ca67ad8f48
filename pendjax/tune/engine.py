"""The tuning loop: optax on smooth rollouts, hard evaluation on held-out states, checkpoints."""

from __future__ import annotations

import dataclasses
import io as _io
import json
from pathlib import Path
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import metrics
from ..io import _atomic_write, run_metadata, save_json
from ..sim import simulate_batch
from .config import ConfigError, TuneConfig
from .families import EnergyFamily, LQRFamily, PolePlacementFamily, SlidingModeFamily
from .objectives import Objective

__all__ = ["TuneResult", "Problem", "build_problem", "tune", "CheckpointError", "evaluate"]


class CheckpointError(ValueError):
    """A checkpoint is corrupt, or was written by a different configuration."""


def _plant(name):
    from ..plants import preset

    return preset(name)


def _family(config: TuneConfig, family_name: str):
    model = _plant(config.plant)
    if family_name == "poles":
        init = config.init if family_name == config.family else (config.reference or {}).get("init", {})
        n_pairs = len(init.get("pairs", ()))
        return PolePlacementFamily(model=model, u_max=config.u_max, n_real=model.state_dim - 2 * n_pairs,
                                   n_pairs=n_pairs, sharpness=config.sharpness)
    if family_name == "lqr":
        return LQRFamily(model=model, u_max=config.u_max, sharpness=config.sharpness)
    if family_name == "smc":
        return SlidingModeFamily(model=model, u_max=config.u_max, sharpness=config.sharpness)
    from ..controllers import presets

    return EnergyFamily(model=model, stabilizer=presets.lqr_003(config.u_max), u_max=config.u_max,
                        sharpness=config.sharpness)


@dataclasses.dataclass(frozen=True)
class Problem:
    """A tuning problem assembled from a config: plant, family, objective, distributions."""

    config: TuneConfig
    plant: Any
    family: Any
    objective: Objective

    @property
    def n_steps(self):
        return int(round(self.config.horizon / self.config.dt))

    def sample_x0(self, key, n):
        lo, hi = jnp.asarray(self.config.x0_low), jnp.asarray(self.config.x0_high)
        return lo + (hi - lo) * jax.random.uniform(key, (n, lo.shape[0]))

    def sample_plants(self, key, n):
        """``n`` plants with the configured relative spreads (``None`` without spreads)."""
        spreads = self.config.plant_spreads
        if not spreads:
            return None
        keys = jax.random.split(key, len(spreads))
        return self.plant.replace(**{
            name: getattr(self.plant, name) * (1.0 + s * jax.random.uniform(k, (n,), minval=-1.0, maxval=1.0))
            for (name, s), k in zip(sorted(spreads.items()), keys)})

    def rollouts(self, controller, x0, checkpoint=False, plants=None):
        if plants is None:
            return simulate_batch(self.plant, controller, x0, n_steps=self.n_steps, dt=self.config.dt,
                                  checkpoint=checkpoint)
        return simulate_batch(plants, controller, x0, plant_axis=0, x0_axis=0, n_steps=self.n_steps,
                              dt=self.config.dt, checkpoint=checkpoint)

    def test_set(self):
        """The held-out initial states (and plants, when robust), from ``test_seed``."""
        key = jax.random.PRNGKey(self.config.test_seed + 10_000)
        return (self.sample_x0(key, self.config.test_batch),
                self.sample_plants(jax.random.fold_in(key, 1), self.config.test_batch))

    def loss(self, params, x0, plants=None):
        """Smooth objective of the smooth controller on the batch ``x0`` (and ``plants``)."""
        traj = self.rollouts(self.family.build(params, smooth=True), x0, checkpoint=True, plants=plants)
        return self.objective(traj, smooth=True)


def build_problem(config: TuneConfig) -> Problem:
    """Check the config and assemble the problem (no compilation)."""
    config.validate()
    plant = _plant(config.plant)
    obj = Objective(**{"angle_index": plant.angle_index,
                       **{k: (tuple(v) if isinstance(v, list) else v) for k, v in config.objective.items()}})
    family = _family(config, config.family)
    try:
        family.init(**config.init)
    except TypeError as e:
        raise ConfigError(f"init: {e}") from None
    except ValueError as e:
        raise ConfigError(f"init: {e}") from None
    return Problem(config=config, plant=plant, family=family, objective=obj)


def evaluate(problem: Problem, controller_hard, controller_smooth, x0, plants=None) -> dict:
    """Held-out metrics: hard objective, success rate, effort, chattering, saturation, and the smooth-vs-hard gap."""
    cfg = problem.config
    hard = problem.rollouts(controller_hard, x0, plants=plants)
    smooth = problem.rollouts(controller_smooth, x0, plants=plants)
    cost_hard = problem.objective.per_trajectory(hard, smooth=False)
    cost_smooth = problem.objective.per_trajectory(smooth, smooth=True)
    ia = problem.objective.angle_index
    ok = metrics.upright_at_end(hard.xs, ia, ia + 2, angle_tol=np.deg2rad(cfg.success_angle_deg), rate_tol=0.5,
                                window=min(500, problem.n_steps // 2))
    dt = cfg.dt
    finite = jnp.isfinite(cost_hard)
    return {
        "objective_hard": float(jnp.mean(jnp.where(finite, cost_hard, jnp.nan))),
        "objective_smooth": float(jnp.mean(cost_smooth)),
        "smooth_hard_gap": float(jnp.mean(cost_smooth - cost_hard)),
        "success_rate": float(jnp.mean(ok)),
        "effort": float(jnp.mean(jnp.sum(hard.us**2, axis=(-2, -1)) * dt)),
        "chattering_tv": float(jnp.mean(metrics.total_variation(hard.us))),
        "time_saturated": float(jnp.mean(jnp.abs(hard.us) >= cfg.u_max * (1 - 1e-9))),
        "finite": bool(jnp.all(finite)),
        "cvar90_hard": float(jnp.mean(jax.lax.top_k(jnp.where(finite, cost_hard, jnp.inf),
                                                     max(1, cost_hard.shape[0] // 10))[0])),
    }


@dataclasses.dataclass
class TuneResult:
    """Tuned parameters, their physical values, the history and the held-out comparison."""

    params: dict
    physical: dict
    history: list
    test: dict
    n_rejected: int
    config: TuneConfig

    def controller(self, smooth=False):
        return build_problem(self.config).family.build(self.params, smooth)


# ------------------------------------------------------------------ checkpoints


def _flatten(tree):
    leaves, treedef = jax.tree.flatten(tree)
    return [np.asarray(l) for l in leaves], treedef


def save_checkpoint(path: Path, state: dict, config: TuneConfig):
    """Atomically write params, optimiser state and loop state with the config and metadata."""
    (p_leaves, _), (o_leaves, _) = _flatten(state["params"]), _flatten(state["opt_state"])
    meta = {"config": config.to_dict(), "step": state["step"], "n_rejected": state["n_rejected"],
            "lr_scale": state["lr_scale"], "history": state["history"], "n_params": len(p_leaves),
            "n_opt": len(o_leaves), "metadata": run_metadata()}
    buf = _io.BytesIO()
    arrays = {f"p{i}": a for i, a in enumerate(p_leaves)} | {f"o{i}": a for i, a in enumerate(o_leaves)}
    np.savez(buf, meta=np.frombuffer(json.dumps(meta, default=float).encode(), dtype=np.uint8), **arrays)
    _atomic_write(path, buf.getvalue())


def load_checkpoint(path: Path, config: TuneConfig, template: dict) -> dict:
    """Read a checkpoint; a corrupt file or one from another config raises :class:`CheckpointError`."""
    try:
        with np.load(path) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            p = [data[f"p{i}"] for i in range(meta["n_params"])]
            o = [data[f"o{i}"] for i in range(meta["n_opt"])]
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint to resume from") from None
    except Exception as e:  # zipfile, json, missing keys: all mean the file is not a checkpoint we wrote
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(e).__name__}: {e}); it was left untouched") from None
    stored = meta["config"]
    current = config.to_dict()
    diff = sorted(k for k in set(stored) | set(current) if stored.get(k) != current.get(k))
    if diff:
        raise CheckpointError(f"{path}: written by a different configuration (differs in {diff}); "
                              "resume with the same config, or start a new run in another folder")
    _, p_def = jax.tree.flatten(template["params"])
    _, o_def = jax.tree.flatten(template["opt_state"])
    if len(p) != p_def.num_leaves or len(o) != o_def.num_leaves:
        raise CheckpointError(f"{path}: parameter structure does not match this configuration")
    return {"params": p_def.unflatten([jnp.asarray(a) for a in p]),
            "opt_state": o_def.unflatten([jnp.asarray(a) for a in o]),
            "step": meta["step"], "n_rejected": meta["n_rejected"], "lr_scale": meta["lr_scale"],
            "history": meta["history"]}


# ------------------------------------------------------------------ the loop


def tune(
    config: TuneConfig,
    out: Optional[Path] = None,
    *,
    resume: bool = False,
    optimizer: Optional[optax.GradientTransformation] = None,
    progress: bool = True,
    stop_after: Optional[int] = None,
) -> TuneResult:
    """Tune ``config.family`` on ``config.plant`` by gradient descent on smooth rollouts.

    Each step draws ``batch`` initial states with ``fold_in(seed, step)``,
    rolls out the *smooth* controller, and takes an optax step (default:
    adam with global-norm clipping and a cosine-decayed step size). Every ``eval_every`` steps the *hard*
    controller is evaluated on the held-out set (drawn with ``test_seed``).
    A step whose loss or gradient is not finite is rejected: the parameters
    stay at the last good ones, the step size is halved, and the event is
    counted. With ``out``, a checkpoint is written atomically every
    ``checkpoint_every`` steps and at the end; ``resume=True`` continues from
    it to the same final parameters an uninterrupted run reaches.

    Parameters
    ----------
    config : TuneConfig
    out : Path, optional
        Run folder (``checkpoint.npz``, ``history.json``).
    resume : bool
        Continue from ``out/checkpoint.npz``. Without it, an existing
        checkpoint there is an error (it is never overwritten silently).
    optimizer : optax.GradientTransformation, optional
        Replaces the default; its updates are still scaled down after
        rejected steps.
    progress : bool
        Show a tqdm progress bar.
    stop_after : int, optional
        Return after this step (for tests of interruption).

    Returns
    -------
    TuneResult
    """
    from tqdm.auto import tqdm

    problem = build_problem(config)
    out = Path(out) if out is not None else None
    ckpt = out / "checkpoint.npz" if out is not None else None
    if ckpt is not None and ckpt.exists() and not resume:
        raise CheckpointError(f"{ckpt} exists: pass resume=True (pendjax tune --resume {out}) or choose another folder")
    # Cosine decay to 5 % of lr: large early steps through the log-parameters, then settling.
    schedule = optax.cosine_decay_schedule(config.lr, config.steps, alpha=0.05)
    opt = optimizer or optax.chain(optax.clip_by_global_norm(config.clip_norm), optax.adam(schedule))
    params0 = problem.family.init(**config.init)
    state = {"params": params0, "opt_state": opt.init(params0), "step": 0, "n_rejected": 0, "lr_scale": 1.0,
             "history": []}
    if resume:
        if ckpt is None:
            raise CheckpointError("resume needs the run folder (out)")
        state = load_checkpoint(ckpt, config, state)

    train_key = jax.random.PRNGKey(config.seed)
    x_test, plants_test = problem.test_set()
    nan_steps = jnp.asarray(list(config.nan_steps) or [-1])

    @jax.jit
    def train_step(params, opt_state, lr_scale, step):
        key = jax.random.fold_in(train_key, step)
        x0 = problem.sample_x0(key, config.batch)
        plants = problem.sample_plants(jax.random.fold_in(key, 1), config.batch)
        loss, grads = jax.value_and_grad(problem.loss)(params, x0, plants)
        poison = jnp.any(nan_steps == step)
        grads = jax.tree.map(lambda g: jnp.where(poison, jnp.nan, g), grads)
        gnorm = optax.tree.norm(grads)
        ok = jnp.isfinite(loss) & jnp.isfinite(gnorm)
        updates, new_opt = opt.update(grads, opt_state, params)
        new_params = optax.apply_updates(params, jax.tree.map(lambda u: lr_scale * u, updates))
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)
        return keep(new_params, params), keep(new_opt, opt_state), loss, gnorm, ok

    def hard_eval(params):
        fam = problem.family
        return evaluate(problem, fam.build(params, False), fam.build(params, True), x_test, plants_test)

    bar = tqdm(total=config.steps, initial=state["step"], disable=not progress, desc=f"tune {config.family}",
               dynamic_ncols=True)
    last_test = None
    while state["step"] < config.steps:
        step = state["step"]
        params, opt_state, loss, gnorm, ok = train_step(state["params"], state["opt_state"], state["lr_scale"], step)
        ok = bool(ok)
        if not ok:
            state["n_rejected"] += 1
            state["lr_scale"] *= 0.5
        state.update(params=params, opt_state=opt_state, step=step + 1)
        record = {"step": step + 1, "loss": float(loss) if np.isfinite(loss) else None,
                  "grad_norm": float(gnorm) if np.isfinite(gnorm) else None, "accepted": ok}
        if (step + 1) % config.eval_every == 0 or step + 1 == config.steps:
            last_test = hard_eval(state["params"])
            record["test"] = last_test
        state["history"].append(record)
        bar.update(1)
        bar.set_postfix(loss=f"{float(loss):.4g}", gnorm=f"{float(gnorm):.2g}",
                        test=f"{last_test['objective_hard']:.4g}" if last_test else "-",
                        rejected=state["n_rejected"])
        if ckpt is not None and ((step + 1) % config.checkpoint_every == 0 or step + 1 == config.steps):
            save_checkpoint(ckpt, state, config)
            save_json(out / "history.json", state["history"])
        if stop_after is not None and step + 1 >= stop_after:
            break
    bar.close()
    params = state["params"]
    test = last_test if last_test is not None else hard_eval(params)
    return TuneResult(params=params, physical=problem.family.physical(params), history=state["history"], test=test,
                      n_rejected=state["n_rejected"], config=config)
