"""Gradient estimators against the analytic gradient, and the schedule of a run."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from pendjax._pytree import is_trainable, partition
from pendjax.tune import (
    DEFAULT_TUNE,
    Analytic,
    AntitheticSmoothing,
    BatchLoss,
    RobustAggregate,
    Schedule,
    TuneConfig,
    default_optimizer,
    tune,
)

# One worker for the file and one problem per horizon: the compiled loss and gradient are shared.
pytestmark = pytest.mark.xdist_group("estimators")


@functools.cache
def _batch(horizon_s=0.5):
    problem = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=8, horizon=horizon_s)).problem()
    trainable, static = partition(problem.start, is_trainable)
    return problem, BatchLoss(problem, static, *problem.train_batch(0)), trainable


def _flat(tree):
    return np.asarray(ravel_pytree(tree)[0])


def test_per_trajectory_gradients_average_to_the_batch_gradient():
    problem, batch, trainable = _batch()
    loss, g = Analytic()(batch, trainable, None)
    costs, per = batch.per_trajectory(trainable)
    assert float(jnp.mean(costs)) == pytest.approx(float(loss), rel=1e-12)
    mean = jax.tree.map(lambda a: jnp.mean(a, axis=0), per)
    np.testing.assert_allclose(_flat(mean), _flat(g), rtol=1e-9, atol=1e-15)
    # A trimmed mean with nothing trimmed and generous clipping are the plain mean.
    for est in (RobustAggregate("trimmed", fraction=0.0), RobustAggregate("clip", clip_factor=1e6)):
        _, gr = est(batch, trainable, None)
        np.testing.assert_allclose(_flat(gr), _flat(g), rtol=1e-9, atol=1e-15)


def test_clipping_bounds_the_pull_of_an_outlier_trajectory():
    problem, batch, trainable = _batch(horizon_s=1.5)
    x0 = batch.x0.at[0, 1].set(0.8)  # a start near the edge of what 0.45 N catches: a large gradient
    outlier = BatchLoss(problem, batch.static, x0, None)
    _, per = outlier.per_trajectory(trainable)
    G = np.stack([_flat(jax.tree.map(lambda a, i=i: a[i], per)) for i in range(8)])
    norms = np.linalg.norm(G, axis=1)
    assert norms[0] > 3 * np.median(norms)
    _, g_mean = Analytic()(outlier, trainable, None)
    _, g_clip = RobustAggregate("clip", clip_factor=2.0)(outlier, trainable, None)
    # The rule written out: each gradient scaled to at most 2 × the median norm, then the mean.
    limit = 2.0 * np.median(norms)
    expected = np.mean(G * np.minimum(1.0, limit / norms)[:, None], axis=0)
    np.testing.assert_allclose(_flat(g_clip), expected, rtol=1e-9)
    assert np.linalg.norm(_flat(g_clip)) <= limit + 1e-12
    assert np.linalg.norm(_flat(g_clip)) < np.linalg.norm(_flat(g_mean))


def test_zeroth_order_estimate_points_along_the_analytic_gradient():
    problem, batch, trainable = _batch()
    _, g = Analytic()(batch, trainable, None)
    _, g_zo = AntitheticSmoothing(sigma=1e-3, directions=64, hard=False)(batch, trainable, jax.random.PRNGKey(0))
    a, b = _flat(g), _flat(g_zo)
    assert a @ b / (np.linalg.norm(a) * np.linalg.norm(b)) > 0.9
    assert AntitheticSmoothing(directions=4).rollouts(8) == 64


def test_schedule_stages_and_the_history_records_them():
    s = Schedule(horizon=((0, 0.2), (3, 0.4)), sharpness=((0, 5.0), (4, 20.0)))
    assert s.at(0) == (0.2, 5.0) and s.at(3) == (0.4, 5.0) and s.at(9) == (0.4, 20.0)
    for bad in (dict(horizon=((1, 0.2),)), dict(horizon=((0, 0.2), (0, 0.4))), dict(sharpness=((0, -1.0),))):
        with pytest.raises(ValueError, match="Schedule"):
            Schedule(**bad)
    problem = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=8, test_batch=8, horizon=0.4)).problem()
    r = tune(problem, default_optimizer(6), steps=6, eval_every=6, progress=False, schedule=s)
    assert [(h["horizon"], h["sharpness"]) for h in r.history] == [(0.2, 5.0)] * 3 + [(0.4, 5.0)] + [(0.4, 20.0)] * 2
    assert r.history[-1]["rollouts"] == 6 * 8
