"""The reward predictor of the intrinsically motivated explorer (paper section 4.2, Table 2;
SPEC section 5).

A small feed-forward net maps a preference's fuzzy region (one-hot) to the return the current
coverage set achieves there. Layers as Table 2: Dense(3, sigmoid), Dense(32, relu),
Dense(16, relu), Dense(8, relu), Dense(1); dropout on the ReLU layers; Adam. Targets are
scalarized returns scaled to [0, 1] by the return bounds of their preference
(``GridEnv.scalar_return_bounds``), so the output is a sigmoid and the default loss is binary
cross-entropy on it (the paper's "cross entropy"); ``"mse"`` on the sigmoid output is the
ablation. Full-batch training runs the net on the R distinct one-hot rows, with each row's loss
weighted by its sample count (the same value and gradient as over all samples).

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

from immorl_jax import validation
from immorl_jax.explorers import networks

LOSSES = ("bce", "mse")
HIDDEN = (32, 16, 8)  # Table 2's ReLU layers, after the Sigmoid(3) layer
REL_FLOOR = 1e-6  # SPEC 5: relative errors divide by max(|actual|, 1e-6)


class RewardPredictor(nn.Module):
    """Table 2's network; returns the logit of the scaled return (shape ``x.shape[:-1]``).

    ``masks`` (training only) are the dropout keep-masks of the ReLU layers, from
    ``dropout_masks``; ``None`` evaluates without dropout.
    """

    @nn.compact
    def __call__(self, x: chex.Array, dropout_rate: chex.Array = 0.0, masks=None) -> chex.Array:
        x = nn.sigmoid(nn.Dense(3)(x))
        for i, width in enumerate(HIDDEN):
            x = nn.relu(nn.Dense(width)(x))
            if masks is not None:  # inverted dropout, so evaluation needs no rescale
                x = jnp.where(masks[i], x / (1.0 - dropout_rate), 0.0)
        return nn.Dense(1)(x)[..., 0]


def dropout_masks(key: chex.PRNGKey, batch_shape, dropout_rate: chex.Array):
    """Keep-masks for the ReLU layers (each unit kept with probability 1 - ``dropout_rate``).

    All layers' masks come from one ``jax.random.bits`` draw, two 16-bit uniforms per word
    (the rate resolved to 2**-16): with per-layer ``bernoulli`` draws the random numbers took
    most of a training step's time on a CPU. Table 2's dropout (0.3 in the paper).
    """
    units = sum(HIDDEN)
    words = jax.random.bits(key, tuple(batch_shape) + ((units + 1) // 2,), jnp.uint32)
    halves = jnp.concatenate([words >> 16, words & 0xFFFF], axis=-1)[..., :units]
    keep = halves.astype(jnp.float32) >= dropout_rate * 65536.0
    cuts = [sum(HIDDEN[:i]) for i in range(len(HIDDEN) + 1)]
    return tuple(keep[..., a:b] for a, b in zip(cuts[:-1], cuts[1:]))


@struct.dataclass
class Dataset:
    """Fixed-capacity training set of (region, scaled return) samples (SPEC 5); rows >=
    ``count`` unused."""

    region: chex.Array  # (C,) int32
    target: chex.Array  # (C,) float32 in [0, 1]
    count: chex.Array  # () int32 rows filled

    @property
    def mask(self) -> chex.Array:
        return jnp.arange(self.region.shape[0]) < self.count


def empty_dataset(capacity: int) -> Dataset:
    """A dataset (SPEC 5: fixed capacity, masked) of ``capacity`` unused rows."""
    validation.check_positive_int("capacity", capacity)
    return Dataset(
        region=jnp.zeros((capacity,), jnp.int32),
        target=jnp.zeros((capacity,), jnp.float32),
        count=jnp.int32(0),
    )


def add_sample(data: Dataset, region: chex.Array, target: chex.Array) -> Dataset:
    """Appends one sample, a proposal's (region, scaled return) (paper section 4.2, SPEC 5);
    dropped, not wrapped, once the set is full."""
    i = data.count
    return Dataset(
        region=data.region.at[i].set(region, mode="drop"),
        target=data.target.at[i].set(target, mode="drop"),
        count=jnp.minimum(i + 1, data.region.shape[0]),
    )


@struct.dataclass
class PredictorState:
    """Table 2's network parameters and its Adam state."""

    params: chex.ArrayTree
    opt_state: chex.ArrayTree


def optimizer() -> optax.GradientTransformation:
    """Table 2's Adam; the learning rate is set in ``init`` (SPEC 5: the paper's 0.09 is the
    ``paper`` preset)."""
    # The learning rate lives in the optimizer state (traced), so runs can vmap over it.
    return optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)


def init(key: chex.PRNGKey, n_regions: int, learning_rate: chex.Array) -> PredictorState:
    """A freshly initialised predictor (Table 2) over ``n_regions`` one-hot inputs, Adam at
    ``learning_rate``."""
    validation.check_key("key", key)
    validation.check_positive_int("n_regions", n_regions)
    validation.check_number("learning_rate", learning_rate, low=0.0, high=1.0, low_open=True)
    params = networks.init_params(RewardPredictor(), key, jnp.zeros((n_regions,), jnp.float32))
    opt_state = optimizer().init(params)
    opt_state.hyperparams["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
    return PredictorState(params=params, opt_state=opt_state)


def predict(params: chex.ArrayTree, regions: chex.Array, n_regions: int) -> chex.Array:
    """Deterministic predictions (no dropout) in [0, 1] for int ``regions`` of any shape: the
    predicted scaled return of a region (paper section 4.2, SPEC 5)."""
    x = jax.nn.one_hot(regions, n_regions)
    return jax.nn.sigmoid(RewardPredictor().apply(params, x))


@struct.dataclass
class RegionStats:
    """The dataset summarised per region: all a full-batch loss needs (inputs are one-hot;
    SPEC 5's training)."""

    count: chex.Array  # (R,) samples of each region
    mean: chex.Array  # (R,) their mean target (0 where none)
    total: chex.Array  # () samples in all
    spread: chex.Array  # () sum over samples of (target - its region's mean)^2


def region_stats(data: Dataset, n_regions: int) -> RegionStats:
    """``data``'s filled rows summarised per region (``RegionStats``), for SPEC 5's training."""
    m = data.mask.astype(jnp.float32)
    count = jax.ops.segment_sum(m, data.region, n_regions)
    mean = jax.ops.segment_sum(m * data.target, data.region, n_regions) / jnp.maximum(count, 1.0)
    spread = jnp.sum(m * (data.target - mean[data.region]) ** 2)
    return RegionStats(count=count, mean=mean, total=jnp.sum(m), spread=spread)


def _loss_from_stats(params, stats: RegionStats, key, dropout_rate, kind: str) -> chex.Array:
    # The dataset has only R distinct inputs (one-hot regions), and both losses are, per
    # region, its sample count times the loss at the region's mean target (BCE is linear in
    # the target; MSE adds the within-region spread, a constant). So the net runs on R rows
    # instead of C, a step several times cheaper, with the same value and gradient. With
    # dropout, a region's samples share the step's mask.
    n_regions = stats.count.shape[0]
    masks = None if key is None else dropout_masks(key, (n_regions,), dropout_rate)
    logits = RewardPredictor().apply(params, jnp.eye(n_regions, dtype=jnp.float32), dropout_rate, masks)
    if kind == "bce":
        per = optax.sigmoid_binary_cross_entropy(logits, stats.mean)
        extra = 0.0
    else:
        per = (jax.nn.sigmoid(logits) - stats.mean) ** 2
        extra = stats.spread
    return (jnp.sum(stats.count * per) + extra) / jnp.maximum(stats.total, 1.0)


def loss(params, data: Dataset, n_regions: int, key, dropout_rate, kind: str = "bce") -> chex.Array:
    """Mean loss over the filled rows of ``data``: BCE on the sigmoid output (Table 2's "cross
    entropy", SPEC 5), or MSE on it.

    ``key`` draws the dropout masks (``None``: no dropout).
    """
    _check_fit(n_regions, dropout_rate, kind)
    return _loss_from_stats(params, region_stats(data, n_regions), key, dropout_rate, kind)


def _check_fit(n_regions, dropout_rate, kind) -> None:
    validation.check_positive_int("n_regions", n_regions)
    validation.check_number("dropout_rate", dropout_rate, low=0.0, high=1.0, high_open=True)
    validation.check_choice("kind", kind, LOSSES)


def _adam_step(state: PredictorState, stats: RegionStats, key, dropout_rate, kind: str):
    value, grads = jax.value_and_grad(_loss_from_stats)(state.params, stats, key, dropout_rate, kind)
    updates, opt_state = optimizer().update(grads, state.opt_state, state.params)
    return PredictorState(optax.apply_updates(state.params, updates), opt_state), value


def fit(
    key: chex.PRNGKey,
    state: PredictorState,
    data: Dataset,
    n_regions: int,
    n_steps: int,
    dropout_rate: chex.Array,
    kind: str = "bce",
) -> Tuple[PredictorState, chex.Array]:
    """``n_steps`` (static) full-batch Adam steps on ``data`` (SPEC 5); a fresh dropout key
    per step.

    Returns:
        ``(state, losses)`` with ``losses`` the (n_steps,) training losses.
    """
    validation.check_key("key", key)
    validation.check_positive_int("n_steps", n_steps)
    _check_fit(n_regions, dropout_rate, kind)

    stats = region_stats(data, n_regions)

    def step(state: PredictorState, k):
        return _adam_step(state, stats, k, dropout_rate, kind)

    return jax.lax.scan(step, state, jax.random.split(key, n_steps))


def fit_steps(
    key: chex.PRNGKey,
    state: PredictorState,
    data: Dataset,
    n_regions: int,
    n_steps: chex.Array,
    dropout_rate: chex.Array,
    kind: str = "bce",
) -> PredictorState:
    """``fit`` with a traced step count (0 allowed): one compiled loop serves every count.

    The training run trains for 0 steps during the warm-up, ``predictor_fit_steps`` at its end
    and ``predictor_steps_per_sample`` afterwards (SPEC 5); one loop instead of a branch per
    count compiles the training step once, not once per count. Step ``i`` draws its dropout
    from ``fold_in(key, i)``.
    """
    validation.check_key("key", key)
    if validation.is_concrete(n_steps):
        validation.check_number("n_steps", n_steps, low=0)
    _check_fit(n_regions, dropout_rate, kind)

    stats = region_stats(data, n_regions)

    def body(i, state):
        return _adam_step(state, stats, jax.random.fold_in(key, i), dropout_rate, kind)[0]

    return jax.lax.fori_loop(0, n_steps, body, state)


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
