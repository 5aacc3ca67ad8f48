"""Gradient estimators against the analytic gradient, and the schedule of a run."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from jax.flatten_util import ravel_pytree

import pendjax as pj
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
    step_gradient,
    tune,
)
from pendjax.tune.estimators import ClippedMean, Median, TrimmedMean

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


@functools.cache
@functools.lru_cache(maxsize=1)
def _separate_gradients():
    """The oracle's input: each trajectory's gradient from its own batch of one, ``(B, n_params)``.

    Computed without :meth:`BatchLoss.per_trajectory` (no vmap over the
    draw): the smooth loss of a one-trajectory batch is that trajectory's cost.
    """
    problem, batch, trainable = _batch()

    @jax.jit
    def one(t, x0, plants):
        return jax.grad(BatchLoss(problem, batch.static, x0, plants).smooth)(t)

    def plants_of(i):
        if batch.plants is None:
            return None
        return jax.tree.map(lambda a: a[i : i + 1] if jnp.ndim(a) else a, batch.plants)

    n = batch.x0.shape[0]
    return np.stack([_flat(one(trainable, batch.x0[i : i + 1], plants_of(i))) for i in range(n)])


def test_aggregations_match_numpy_over_separately_computed_gradients():
    problem, batch, trainable = _batch()
    G = _separate_gradients()
    _, per = batch.per_trajectory(trainable)
    np.testing.assert_allclose(
        np.stack([_flat(jax.tree.map(lambda a, i=i: a[i], per)) for i in range(8)]), G, rtol=1e-9
    )
    # B = 8: fraction 0.2 cuts one value from each end, 0.3 two (scipy's int(fraction * B), as ours).
    for fraction in (0.2, 0.3):
        expected = scipy.stats.trim_mean(G, fraction, axis=0)
        np.testing.assert_allclose(_flat(TrimmedMean(fraction)(per)), expected, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(_flat(Median()(per)), np.median(G, axis=0), rtol=1e-9, atol=1e-15)
    norms = np.linalg.norm(G, axis=1)
    limit = 1.1 * np.median(norms)
    expected = np.mean(G * np.minimum(1.0, limit / norms)[:, None], axis=0)
    np.testing.assert_allclose(_flat(ClippedMean(1.1)(per)), expected, rtol=1e-9, atol=1e-15)
    # The estimator applies its aggregation to the per-trajectory gradients; the loss is their mean cost.
    loss, g = RobustAggregate(TrimmedMean(0.3))(batch, trainable, None)
    np.testing.assert_allclose(_flat(g), scipy.stats.trim_mean(G, 0.3, axis=0), rtol=1e-9, atol=1e-15)
    assert float(loss) == pytest.approx(float(Analytic()(batch, trainable, None)[0]), rel=1e-12)
    # The older string spelling is parsed once into the same objects.
    assert RobustAggregate("trimmed", fraction=0.3).aggregation == TrimmedMean(0.3)
    assert RobustAggregate(method="median").aggregation == Median()
    assert RobustAggregate("clip", clip_factor=1.1).aggregation == ClippedMean(1.1)
    assert RobustAggregate().aggregation == TrimmedMean(0.1)
    with pytest.raises(ValueError, match=r"RobustAggregate: fraction cannot be given with an aggregation object"):
        RobustAggregate(TrimmedMean(0.2), fraction=0.1)
    with pytest.raises(ValueError, match=r"RobustAggregate\.aggregation must be an aggregation .* got 'mean'"):
        RobustAggregate("mean")
    with pytest.raises(ValueError, match=r"TrimmedMean\.fraction must be a number in \[0, 0\.5\)"):
        TrimmedMean(0.5)
    with pytest.raises(ValueError, match=r"ClippedMean\.factor must be a number > 0"):
        ClippedMean(0.0)


def _huber_mean(gradients, c=1.345):
    """A user's aggregation: one Huber reweighting from the coordinate-wise median, scale c × MAD."""

    def leaf(g):
        r = jnp.abs(g - jnp.median(g, axis=0))
        delta = c * jnp.median(r, axis=0)
        w = jnp.where(r <= delta, 1.0, delta / r)
        return jnp.sum(w * g, axis=0) / jnp.sum(w, axis=0)

    return jax.tree.map(leaf, gradients)


def test_a_users_aggregation_goes_through_the_same_door():
    problem, _, _ = _batch()
    G = _separate_gradients()
    # step_gradient runs the estimator under jit on the draw of step 0, the draw _batch holds.
    _, g = step_gradient(problem, 0, gradient=RobustAggregate(aggregation=_huber_mean))
    r = np.abs(G - np.median(G, axis=0))
    delta = 1.345 * np.median(r, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(r <= delta, 1.0, delta / r)
    np.testing.assert_allclose(_flat(g), np.sum(w * G, axis=0) / np.sum(w, axis=0), rtol=1e-9, atol=1e-15)


def test_another_fraction_or_factor_compiles_nothing():
    problem, _, _ = _batch()
    G = _separate_gradients()
    step_gradient(problem, 0, gradient=RobustAggregate(TrimmedMean(0.1)))
    step_gradient(problem, 0, gradient=RobustAggregate(ClippedMean(3.0)))
    with pj.count_compiles() as log:
        _, g_trim = step_gradient(problem, 0, gradient=RobustAggregate(TrimmedMean(0.3)))
        _, g_old = step_gradient(problem, 0, gradient=RobustAggregate("trimmed", fraction=0.2))
        _, g_clip = step_gradient(problem, 0, gradient=RobustAggregate(ClippedMean(1.1)))
    assert log.n == 0, log.names
    # The numbers were traced, not baked into the first program.
    np.testing.assert_allclose(_flat(g_trim), scipy.stats.trim_mean(G, 0.3, axis=0), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(_flat(g_old), scipy.stats.trim_mean(G, 0.2, axis=0), rtol=1e-9, atol=1e-15)
    norms = np.linalg.norm(G, axis=1)
    limit = 1.1 * np.median(norms)
    expected = np.mean(G * np.minimum(1.0, limit / norms)[:, None], axis=0)
    np.testing.assert_allclose(_flat(g_clip), expected, rtol=1e-9, atol=1e-15)
    # Another kind of aggregation is another program.
    with pj.count_compiles() as log:
        step_gradient(problem, 0, gradient=RobustAggregate(Median()))
    assert any("_value_and_grad" in name for name in log.names), log.names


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
