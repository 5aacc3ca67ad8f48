"""The option objects as a user meets them: their own limit, law and family get the same hard/smooth treatment."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import pytest

import pendjax as pj
from pendjax.actuators import Clip, Hard, Saturation, Smooth, SoftplusClip, harden, sharpness_of, with_sharpness
from pendjax.controllers import BangBang, SlidingMode
from pendjax.plants import cartpole_002
from pendjax.tune import with_sharpness as family_with_sharpness


def test_a_users_own_hard_limit_is_kept_by_harden():
    @pj._pytree.pytree_dataclass
    class AsymmetricClip(Saturation):
        """A rig whose drive pushes harder one way: -u_min ≤ u ≤ u_max."""

        u_min: float = 0.2

        def clip(self, u, u_max):
            return jnp.clip(u, -self.u_min, u_max)

    limit = AsymmetricClip(0.45, 0.2)
    assert harden(limit) is limit  # hard already: not replaced by a symmetric Clip
    assert harden(SoftplusClip(0.45)) == Clip(0.45)
    assert float(harden({"limit": limit})["limit"](-1.0)) == -0.2


def test_harden_and_sharpness_reach_into_a_users_unregistered_dataclass():
    @dataclasses.dataclass(frozen=True)
    class MyLaw:  # not a registered pytree: JAX sees it as one leaf
        K: tuple
        limit: Saturation
        smoothing: object

        def output(self, t, x, z):
            return self.limit(jnp.reshape(-jnp.dot(jnp.asarray(self.K), x), (1,)))

    law = MyLaw((1.0, 2.0, 3.0, 4.0), SoftplusClip(0.45, 20.0), Smooth(30.0))
    hard = harden(law)
    assert isinstance(hard, MyLaw) and hard.limit == Clip(0.45) and hard.smoothing == Hard()
    x = jnp.array([0.3, 0.2, 0.1, 0.4])
    assert float(hard.output(0.0, x, ())[0]) == float(jnp.clip(-jnp.dot(jnp.array(law.K), x), -0.45, 0.45))
    assert sharpness_of(law) == 20.0
    sharp = with_sharpness(law, 5.0)
    assert sharp.limit.sharpness == 5.0 and sharp.smoothing.sharpness == 5.0


def test_a_bad_sharpness_and_a_bad_smooth_limit_are_refused():
    with pytest.raises(ValueError, match=r"Smooth\.sharpness"):
        BangBang(0.45, smoothing=Smooth(-20.0)).check()
    with pytest.raises(ValueError, match=r"Smooth\.limit must be a smooth Saturation class"):
        Smooth(20.0, limit=Clip)


def test_a_sliding_mode_with_a_plain_function_switch_survives_tree_operations():
    law = SlidingMode(model=cartpole_002(), switching=lambda s, eps: jnp.tanh(s / eps))
    skeleton = jax.tree.map(lambda _: None, law)  # what optax masks and vmap axis trees do
    assert skeleton.switching is None
    with pytest.raises(ValueError, match=r"SlidingMode\.switching must be a switching function"):
        SlidingMode(model=cartpole_002(), switching=3.0).check()
    with pytest.raises(ValueError, match=r"SlidingMode\.switching must be a switching function"):
        SlidingMode(model=cartpole_002(), switching="sat")


def test_a_schedule_sharpens_both_a_users_sharpness_field_and_the_limit():
    @dataclasses.dataclass(frozen=True)
    class HalfMigrated:  # its own sharpness for its own tanh, and pendjax's limit
        sharpness: float
        limit: Saturation

        def build(self, params, smooth):
            return params

    fam = family_with_sharpness(HalfMigrated(20.0, SoftplusClip(0.45, 20.0)), 50.0)
    assert fam.sharpness == 50.0 and fam.limit.sharpness == 50.0


@pytest.mark.slow
def test_a_tuning_step_sharded_over_two_devices_compiles_once(tmp_path):
    """At a batch laid over two host devices the step's outputs come back replicated; tune() compiled the
    training program a second time for them before it fed them back as the first step's inputs were."""
    script = textwrap.dedent(
        """
        import jax
        jax.config.update("jax_enable_x64", True)
        import pendjax as pj
        from pendjax.tune import DEFAULT_TUNE, TuneConfig, tune
        assert len(jax.local_devices()) == 2
        cfg = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=512, test_batch=64, horizon=0.1))
        problem = cfg.problem()
        with pj.count_compiles() as log:
            tune(problem, cfg.optimizer(), steps=4, eval_every=4, progress=False)
        print(sum(name == "jit(_train_step)" for name in log.names))
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", PENDJAX_COMPILATION_CACHE="0")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "1"
