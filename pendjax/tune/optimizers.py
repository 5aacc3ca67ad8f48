"""The default optimiser of a tuning run.

Any optax transformation tunes; this is the one pendjax picks when none is
given. Its hyperparameters are part of the optimiser state, not of the
program, so that tuning runs differing only in them share one compiled step.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import optax

from ..validation import positive_int

__all__ = ["default_optimizer"]


def _clipped_cosine_adam(learning_rate, steps, clip_norm, alpha=0.05):
    def schedule(count):
        # optax.cosine_decay_schedule's formula; written here so that steps may be a traced hyperparameter.
        frac = jnp.minimum(count, steps) / steps
        return learning_rate * ((1 - alpha) * 0.5 * (1 + jnp.cos(jnp.pi * frac)) + alpha)

    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(schedule))


# One transformation for every default optimiser: its hyperparameters live in the optimiser state, so runs with
# other step counts or step sizes share its update function and with it the compiled training step.
_DEFAULT = optax.inject_hyperparams(_clipped_cosine_adam)(learning_rate=0.2, steps=150, clip_norm=1.0)


def default_optimizer(steps: int, lr: float = 0.2, clip_norm: float = 1.0) -> optax.GradientTransformationExtraArgs:
    """Adam with global-norm clipping and a step size decaying from ``lr`` to ``0.05 lr`` along a cosine.

    Large early steps through the log-parameters of pendjax's families, then
    settling. The hyperparameters are held in the optimiser state
    (``optax.inject_hyperparams``): every default optimiser shares one
    ``update``, so tuning runs that differ in them compile nothing new.
    """
    steps = positive_int(steps, "steps")
    for name, v in (("lr", lr), ("clip_norm", clip_norm)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    hyper = {"learning_rate": float(lr), "steps": steps, "clip_norm": float(clip_norm), "alpha": 0.05}

    def init(params):
        state = _DEFAULT.init(params)
        return state._replace(
            hyperparams={k: jnp.asarray(hyper[k], dtype=jnp.asarray(v).dtype) for k, v in state.hyperparams.items()}
        )

    return optax.GradientTransformationExtraArgs(init, _DEFAULT.update)
