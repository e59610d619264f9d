"""Comparing two implementations of one function: values and reverse-mode pullbacks."""

import jax
import jax.numpy as jnp
import numpy as np


def values_and_pullbacks(f, g, *args, seed=0):
    """``f`` and ``g`` at ``args`` and their pullbacks of one random cotangent.

    Returns ``((f(args), g(args)), [(df/da, dg/da) for each argument a])``. Jitted: one
    compile per case instead of an op-by-op dispatch of every slice and phase."""
    shape = jax.eval_shape(f, *args).shape
    ct = jnp.asarray(np.random.default_rng(seed).normal(size=shape))

    @jax.jit
    def both(*args):
        (yf, vf), (yg, vg) = jax.vjp(f, *args), jax.vjp(g, *args)
        return (yf, yg), list(zip(vf(ct), vg(ct)))

    return both(*args)
