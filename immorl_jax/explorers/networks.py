"""Initialising the explorers' small flax networks with one random draw.

Flax's ``Module.init`` draws every kernel with its own ``jax.random`` call; inside a program
``vmap``-ed over seeds each such call adds its own compile time on XLA:CPU, and the predictor,
actor and critic together make a couple of dozen of them (the timings are in
``benchmarks/README.md``). Here the parameter tree's structure comes from ``jax.eval_shape`` (no
computation), and every kernel is cut from one truncated-normal draw, scaled as flax's default
``lecun_normal`` (variance 1 / fan_in); biases are zeros, as flax's default. Same distribution,
one draw.
"""

from __future__ import annotations

import math

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

# std of a standard normal truncated to [-2, 2], as jax.nn.initializers.variance_scaling uses
_TRUNCATED_STD = 0.87962566103423978


def init_params(module: nn.Module, key: chex.PRNGKey, *example_inputs) -> chex.ArrayTree:
    """``module.init(key, *example_inputs)``'s tree, drawn with one random call.

    Supports modules made of ``nn.Dense`` layers (kernels ``(fan_in, fan_out)``, biases).
    """
    shapes = jax.eval_shape(lambda k: module.init(k, *example_inputs), key)
    paths_leaves, treedef = jax.tree_util.tree_flatten_with_path(shapes)
    kernels = [(i, leaf) for i, (path, leaf) in enumerate(paths_leaves) if _name(path) == "kernel"]
    total = sum(math.prod(leaf.shape) for _, leaf in kernels)
    draw = jax.random.truncated_normal(key, -2.0, 2.0, (max(total, 1),), jnp.float32)
    leaves = [jnp.zeros(leaf.shape, leaf.dtype) for _, leaf in paths_leaves]
    start = 0
    for i, leaf in kernels:
        size = math.prod(leaf.shape)
        scale = math.sqrt(1.0 / leaf.shape[0]) / _TRUNCATED_STD
        leaves[i] = (draw[start : start + size] * scale).reshape(leaf.shape).astype(leaf.dtype)
        start += size
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _name(path) -> str:
    last = path[-1]
    return str(getattr(last, "key", getattr(last, "name", last)))
