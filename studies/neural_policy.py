"""000: a neural policy trained through ``tune``, against the tuned LQR, under the 0.45 N limit.

The policy is written as a user would write it, in plain JAX (no neural
network library): a multilayer perceptron ``u = W x + MLP(x / s)`` with
two tanh layers of 16 and a linear skip path, its parameters a nested dict
of arrays. The skip path starts at the LQR gain for Q = I, R = 1 (the main
job's classical start) and the last layer at zero, so training starts from
a design that already holds the rod: an MLP trained from scratch through
2 s rollouts of this fast unstable plant never learned to hold it in our
trials (the gradient of falling trajectories does not lead to
stabilisation; issue 13's horizon curriculum is the remedy to try).

Both designs are trained on the same problem (000 cart-rod, θ0 uniform in
±30°, softplus saturation, batch 128, 150 adam steps, ITAE of √(x² + θ²))
and judged on the same 256 held-out states under the hard 0.45 N limit,
beside the document's poles at -10.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import jax
    from jax.typing import ArrayLike

    import pendjax as pj

U_MAX = 0.45
WIDTH = 16
#: Input scaling of the MLP: typical magnitudes of x, θ, ẋ, θ̇ in this problem.
SCALE = (0.1, 0.5, 1.0, 5.0)


def mlp_init(key: jax.Array, K0: ArrayLike, width: int = WIDTH) -> dict:
    """Parameters: the skip gain ``-K0`` and two tanh layers; the output layer starts at zero."""
    import jax
    import jax.numpy as jnp

    k1, k2 = jax.random.split(key)
    return {
        "skip": -jnp.asarray(K0),
        "hidden": [
            {"w": jax.random.normal(k1, (width, 4)) / 2.0, "b": jnp.zeros(width)},
            {"w": jax.random.normal(k2, (width, width)) / jnp.sqrt(width), "b": jnp.zeros(width)},
        ],
        "out": {"w": jnp.zeros((1, width)), "b": jnp.zeros(1)},
    }


def mlp(params: dict, x: jax.Array) -> jax.Array:
    import jax.numpy as jnp

    h = x / jnp.asarray(SCALE)
    for layer in params["hidden"]:
        h = jnp.tanh(layer["w"] @ h + layer["b"])
    return params["skip"] @ x + params["out"]["w"] @ h + params["out"]["b"]


def policy(params: dict, smooth: bool, limit: type[pj.Saturation] | None = None) -> pj.Policy:
    """The family, as a plain function: parameters -> controller (softplus limit when smooth, clip when hard).

    ``limit``: another smooth limit's class than :class:`~pendjax.actuators.SoftplusClip` (``--saturation``).
    """
    import pendjax as pj

    smooth_limit = pj.SoftplusClip if limit is None else limit
    saturation = smooth_limit(U_MAX, 20.0) if smooth else pj.Clip(U_MAX)
    return pj.Policy(mlp, params, saturation=saturation)


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    import dataclasses
    import functools

    import jax
    import optax

    from pendjax.studies.common import smooth_limit
    from pendjax.tune import DEFAULT_TUNE, TuneConfig, tune
    from pendjax.tune.report import compare

    start = time.perf_counter()
    settings = dict(batch=16, test_batch=64, steps=20, eval_every=10) if quick else {}
    config = TuneConfig.from_dict({**DEFAULT_TUNE, **settings, "saturation": saturation})
    lqr_problem = config.problem()
    t0 = time.perf_counter()
    lqr = tune(config, progress=progress)
    t_lqr = time.perf_counter() - t0
    K0 = lqr_problem.family.gain(lqr_problem.start)
    family = policy if saturation == "softplus" else functools.partial(policy, limit=smooth_limit(saturation))
    nn_problem = dataclasses.replace(
        lqr_problem, family=family, start=mlp_init(jax.random.PRNGKey(0), K0), name="MLP policy on plant 000"
    )
    steps = config.steps
    # The MLP's weights are not log-parameters: a smaller step than the LQR's 0.2 (0.03; 0.01 converged slower).
    opt = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(optax.cosine_decay_schedule(0.03, steps, 0.05)))
    t0 = time.perf_counter()
    nn = tune(nn_problem, opt, steps=steps, eval_every=config.eval_every, progress=progress)
    t_nn = time.perf_counter() - t0
    rows = compare(lqr)
    metrics = {
        "MLP policy": nn.test,
        "LQR tuned": rows["tuned"]["metrics"],
        "LQR Q = I (both starts)": rows["classical (start)"]["metrics"],
        "document poles at -10": rows["document poles at -10"]["metrics"],
    }
    n_params = sum(int(np.size(a)) for a in jax.tree.leaves(nn.params))
    return {
        "metrics": metrics,
        "lqr": lqr,
        "nn": nn,
        "config": config,
        "n_params": n_params,
        "train_s": {"LQR tuned": t_lqr, "MLP policy": t_nn},
        "elapsed_s": time.perf_counter() - start,
    }


def findings(r: dict) -> list[str]:
    from pendjax.studies.common import verdicts

    m = r["metrics"]
    out = verdicts({k: v for k, v in m.items() if k != "LQR Q = I (both starts)"}, tuned="MLP policy")
    out.append(
        f"The MLP has {r['n_params']} parameters against the LQR family's 5, and its training took "
        f"{r['train_s']['MLP policy']:.0f} s against {r['train_s']['LQR tuned']:.0f} s for the same number of "
        "steps on the same batches."
    )
    return out


def figures(r: dict, out: Path, quick: bool) -> None:
    import jax.numpy as jnp

    import pendjax as pj
    from pendjax import plots
    from pendjax.studies.common import animation

    problem = r["lqr"].problem
    designs = {"MLP policy": r["nn"].controller(False), "LQR tuned": r["lqr"].controller(False)}
    x0 = jnp.array([0.0, np.deg2rad(28.0), 0.0, 0.0])
    trajs = [pj.simulate(problem.plant, c, x0, duration=2.0) for c in designs.values()]
    fig = plots.plot_rollouts(
        pj.stack(trajs),
        problem.plant,
        list(designs),
        input_label="F [N]",
        input_limit=U_MAX,
        title="000 from 28°, |F| ≤ 0.45 N: MLP policy and tuned LQR",
    )
    plots.save_figure(fig, out / "neural_vs_lqr.png")
    fig = plots._figure(1, 1, (6.5, 3.6))[0]
    ax = fig.axes[0]
    for label, res in (("MLP policy", r["nn"]), ("LQR tuned", r["lqr"])):
        ev = [h for h in res.history if "test" in h]
        ax.semilogy(
            [h["step"] for h in res.history],
            [h["loss"] for h in res.history],
            lw=1,
            alpha=0.6,
            label=f"{label}: training (smooth)",
        )
        ax.semilogy(
            [h["step"] for h in ev], [h["test"]["objective_hard"] for h in ev], "o-", label=f"{label}: held out (hard)"
        )
    ax.set_xlabel("step")
    ax.set_ylabel("ITAE of √(x² + θ²)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    plots.save_figure(fig, out / "loss.png")
    animation(
        out,
        "classical_vs_tuned.gif",
        trajs,
        problem.plant,
        list(designs),
        quick=quick,
        title="000 from 28°, |F| ≤ 0.45 N",
        input_label="F [N]",
        duration=0.5 if quick else 2.0,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, metrics_table, write_outputs

    args = begin("neural_policy", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    found = findings(r)
    text = (
        "# 000: an MLP policy against the tuned LQR (held out, hard 0.45 N)\n\n"
        + metrics_table(r["metrics"])
        + "\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    write_outputs(
        out,
        "neural_policy",
        config={"tune": r["config"].to_dict(), "width": WIDTH, "scale": list(SCALE)},
        text=text,
        quick=args.quick,
        summary={
            "metrics": r["metrics"],
            "n_params": r["n_params"],
            "train_s": r["train_s"],
            "lqr": r["lqr"].physical,
            "findings": found,
            "elapsed_s": r["elapsed_s"],
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, neural_vs_lqr.png, loss.png and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
