"""One process of tests/test_distributed.py: the same small evaluations and tuning, written to a JSON file.

Run as ``python tests/distributed_worker.py OUT.json RUN_DIR [PROCESS_ID NUM_PROCESSES PORT]``: without the last three
it is the one-process reference (pendjax.distributed never called); with them it joins a local multi-process
run on CPU (coordinator 127.0.0.1:PORT). Every process writes its own file, so the test can check that every
process holds the whole result.
"""

import json
import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")


def main(argv):
    out = argv[0]
    if len(argv) > 2:
        from pendjax import distributed

        pid, n, port = (int(a) for a in argv[2:5])
        distributed.initialize(f"127.0.0.1:{port}", n, pid, timeout_s=60)
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from pendjax import robust
    from pendjax.controllers import presets
    from pendjax.plants import cartpole_000
    from pendjax.tune import TuneConfig, step_gradient, tune

    plant, ctrl = cartpole_000(), presets.pole_placement_000(-10.0)
    kw = dict(duration=0.3, chunk_size=3)
    # Odd batch sizes and a chunk smaller than a span: uneven spans, several chunks per process.
    mc = robust.monte_carlo(plant, ctrl, np.array([0.0, 0.5, 0.0, 0.0]), spreads={"m": 0.3, "l": 0.3}, n=7, **kw)
    bas = robust.basin(plant, ctrl, theta_range=(-1.2, 1.2), theta_dot_range=(-10, 10), resolution=(3, 3), **kw)
    # A user's plant and controller (tests/user_rig.py, not pendjax's): the same path, nothing of their own.
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import user_rig

    family = user_rig.PDFamily(0.4)
    user = robust.evaluate_batch(
        user_rig.MotorPendulum(),
        family.build(family.init(kp=2.0, kd=0.1), False),
        np.linspace([-1.2, 0.0], [1.2, 0.0], 5),
        x0_axis=0,
        duration=1.0,
        chunk_size=2,
    )
    problem = TuneConfig(
        family="poles",
        init={"poles": [-10.0, -10.002, -10.004, -10.006]},
        horizon=0.3,
        batch=5,
        test_batch=4,
        plant_spreads={"m": 0.2},
    ).problem()
    loss, grad = step_gradient(problem, 0)
    res = tune(problem, steps=2, eval_every=2, checkpoint_every=1, progress=False, out=argv[1])
    leaves = lambda tree: [np.asarray(v).tolist() for v in jax.tree.leaves(tree)]  # noqa: E731
    result = {
        "process_count": jax.process_count(),
        "mc": {
            "success": mc.outcome.success.tolist(),
            "itae": mc.outcome.angle_itae.tolist(),
            "final_state": mc.outcome.final_state.tolist(),
            "success_rate": mc.success_rate,
        },
        "basin": bas.success.tolist(),
        "user": {"success": user.success.tolist(), "itae": user.angle_itae.tolist()},
        "loss": float(loss),
        "grad": leaves(grad),
        "tuned": leaves(res.params),
        "history": [[h["loss"], h["grad_norm"]] for h in res.history],
        "test": res.test["objective_hard"],
    }
    with open(out, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main(sys.argv[1:])
