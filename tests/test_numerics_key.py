"""pendjax's programs are keyed on the fastmath switches: switching them never reuses a program traced with the others."""

import jax.numpy as jnp
import numpy as np

import pendjax as pj
from pendjax import fastmath
from pendjax._pytree import filter_jit


def test_a_filter_jit_program_follows_the_fastmath_switches():
    f = filter_jit(lambda x: fastmath.sincos(x)[0])
    x = jnp.linspace(0.0, 100.0, 1001)
    with fastmath.fast_trig(True):
        fast = f(x)
    with fastmath.fast_trig(False):
        with pj.count_compiles() as log:
            reference = f(x)
        assert log.n + log.cache_hits >= 1  # a program of its own (compiled, or fetched from the disk cache)
        # The oracle: numpy's sine; the reference path is XLA's, the fast path our kernel (within a few ulp).
        np.testing.assert_array_equal(np.asarray(reference), np.asarray(jnp.sin(x)))
    np.testing.assert_allclose(np.asarray(fast), np.sin(np.asarray(x)), rtol=0, atol=4e-14)
    with fastmath.fast_trig(True):
        with pj.count_compiles() as log:
            again = f(x)
        assert log.n + log.cache_hits == 0
    np.testing.assert_array_equal(np.asarray(again), np.asarray(fast))
