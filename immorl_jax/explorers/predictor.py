"""The reward predictor of the intrinsically motivated explorer (paper section 4.2, Table 2;
SPEC section 5).

A small feed-forward net maps a preference's fuzzy region (one-hot) to the return the current
coverage set achieves there. Layers as Table 2: Dense(3, sigmoid), Dense(32, relu),
Dense(16, relu), Dense(8, relu), Dense(1); dropout on the ReLU layers; Adam. Targets are
scalarized returns scaled to [0, 1] by the env's return bounds, so the output is a sigmoid and
the default loss is binary cross-entropy on it (the paper's "cross entropy"); ``"mse"`` on the
sigmoid output is the ablation.

The training set is a fixed-capacity, masked ``Dataset`` (one row per proposal), so a run's
shapes never change. Everything is written for one predictor; callers ``vmap`` over seeds.
"""

from __future__ import annotations

from typing import Tuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from immorl_jax.explorers import networks

LOSSES = ("bce", "mse")
HIDDEN = (32, 16, 8)  # Table 2's ReLU layers, after the Sigmoid(3) layer
REL_FLOOR = 1e-6  # SPEC 5: relative errors divide by max(|actual|, 1e-6)


class RewardPredictor(nn.Module):
    """Table 2's network; returns the logit of the scaled return (shape ``x.shape[:-1]``).

    Dropout is written out with a traced rate (``flax.linen.Dropout`` takes a Python float),
    so a sweep can ``vmap`` over it.
    """

    @nn.compact
    def __call__(self, x: chex.Array, dropout_rate: chex.Array = 0.0, key=None) -> chex.Array:
        x = nn.sigmoid(nn.Dense(3)(x))
        for i, width in enumerate(HIDDEN):
            x = nn.relu(nn.Dense(width)(x))
            if key is not None:  # training: inverted dropout, so evaluation needs no rescale
                keep = 1.0 - dropout_rate
                mask = jax.random.bernoulli(jax.random.fold_in(key, i), keep, x.shape)
                x = jnp.where(mask, x / keep, 0.0)
        return nn.Dense(1)(x)[..., 0]


@struct.dataclass
class Dataset:
    """Fixed-capacity training set of (region, scaled return) samples; rows >= ``count`` unused."""

    region: chex.Array  # (C,) int32
    target: chex.Array  # (C,) float32 in [0, 1]
    count: chex.Array  # () int32 rows filled

    @property
    def mask(self) -> chex.Array:
        return jnp.arange(self.region.shape[0]) < self.count


def empty_dataset(capacity: int) -> Dataset:
    return Dataset(
        region=jnp.zeros((capacity,), jnp.int32),
        target=jnp.zeros((capacity,), jnp.float32),
        count=jnp.int32(0),
    )


def add_sample(data: Dataset, region: chex.Array, target: chex.Array) -> Dataset:
    """Appends one sample (dropped, not wrapped, once the set is full)."""
    i = data.count
    return Dataset(
        region=data.region.at[i].set(region, mode="drop"),
        target=data.target.at[i].set(target, mode="drop"),
        count=jnp.minimum(i + 1, data.region.shape[0]),
    )


@struct.dataclass
class PredictorState:
    params: chex.ArrayTree
    opt_state: chex.ArrayTree


def optimizer() -> optax.GradientTransformation:
    # The learning rate lives in the optimizer state (traced), so runs can vmap over it.
    return optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)


def init(key: chex.PRNGKey, n_regions: int, learning_rate: chex.Array) -> PredictorState:
    """A freshly initialised predictor over ``n_regions`` one-hot inputs, Adam at ``learning_rate``."""
    params = networks.init_params(RewardPredictor(), key, jnp.zeros((n_regions,), jnp.float32))
    opt_state = optimizer().init(params)
    opt_state.hyperparams["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
    return PredictorState(params=params, opt_state=opt_state)


def predict(params: chex.ArrayTree, regions: chex.Array, n_regions: int) -> chex.Array:
    """Deterministic predictions (no dropout) in [0, 1] for int ``regions`` of any shape."""
    x = jax.nn.one_hot(regions, n_regions)
    return jax.nn.sigmoid(RewardPredictor().apply(params, x))


def loss(params, data: Dataset, n_regions: int, key, dropout_rate, kind: str = "bce") -> chex.Array:
    """Mean loss over the filled rows of ``data`` (dropout on, drawn from ``key``)."""
    logits = RewardPredictor().apply(params, jax.nn.one_hot(data.region, n_regions), dropout_rate, key)
    if kind == "bce":
        per = optax.sigmoid_binary_cross_entropy(logits, data.target)
    else:
        per = (jax.nn.sigmoid(logits) - data.target) ** 2
    m = data.mask.astype(jnp.float32)
    return jnp.sum(per * m) / jnp.maximum(jnp.sum(m), 1.0)


def fit(
    key: chex.PRNGKey,
    state: PredictorState,
    data: Dataset,
    n_regions: int,
    n_steps: int,
    dropout_rate: chex.Array,
    kind: str = "bce",
) -> Tuple[PredictorState, chex.Array]:
    """``n_steps`` full-batch Adam steps on ``data``; a fresh dropout key per step.

    Returns:
        ``(state, losses)`` with ``losses`` the (n_steps,) training losses.
    """
    opt = optimizer()

    def step(state: PredictorState, k):
        value, grads = jax.value_and_grad(loss)(state.params, data, n_regions, k, dropout_rate, kind)
        updates, opt_state = opt.update(grads, state.opt_state, state.params)
        return PredictorState(optax.apply_updates(state.params, updates), opt_state), value

    return jax.lax.scan(step, state, jax.random.split(key, n_steps))


def relative_error(prediction: chex.Array, actual: chex.Array) -> chex.Array:
    """|prediction - actual| / max(|actual|, 1e-6), as a fraction (SPEC 5)."""
    return jnp.abs(prediction - actual) / jnp.maximum(jnp.abs(actual), REL_FLOOR)


def region_accuracy(params, data: Dataset, region: chex.Array, n_regions: int) -> chex.Array:
    """1 - mean relative error of the predictions on ``region``'s samples (SPEC 5, Eq. 11's rho).

    0 when the region has no sample yet.
    """
    err = relative_error(predict(params, data.region, n_regions), data.target)
    m = (data.mask & (data.region == region)).astype(jnp.float32)
    n = jnp.sum(m)
    return jnp.where(n > 0, 1.0 - jnp.sum(err * m) / jnp.maximum(n, 1.0), 0.0)
