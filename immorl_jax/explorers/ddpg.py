"""DDPG, the preference explorer's learner (paper section 4.2, Table 3, Eq. 6-10; Lillicrap et
al. 2016).

The actor maps a state (the one-hot fuzzy region of the last proposal) to an action in
[0, 1]^M, which ``to_simplex`` turns into a preference; the critic scores (state, action) pairs.
Target networks follow by soft updates (Eq. 8-9, ``optax.incremental_update``); exploration adds
Ornstein-Uhlenbeck noise (Eq. 10, dt = 1, mu = 0) to the action before the simplex map.
Table 3 gives the numbers (tau 0.001, gamma 0.99, actor lr 1e-4, critic lr 1e-3, Adam, OU
theta 0.15 sigma 0.2); the paper does not give the hidden layers, we use two of 32 (a config
field): the state is a one-hot of at most 16 regions and the action 2-3 numbers, so two
layers of 32 are ample, and wider ones only make every update dearer on a CPU
(``benchmarks/README.md``). All numbers are traced (``DDPGHyperparams``), the widths static.
"""

from __future__ import annotations

from typing import Sequence, Tuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from immorl_jax import validation
from immorl_jax.explorers import networks
from immorl_jax.explorers.replay import Transition

SIMPLEX_FLOOR = 1e-6  # an all-zero action maps to the uniform preference


class Actor(nn.Module):
    """The actor mu(s) of paper section 4.2 (Eq. 7): hidden ReLU layers, then a sigmoid so
    actions lie in [0, 1]^M."""

    hidden: Sequence[int]
    action_dim: int

    @nn.compact
    def __call__(self, s: chex.Array) -> chex.Array:
        x = s
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.sigmoid(nn.Dense(self.action_dim)(x))


class Critic(nn.Module):
    """The critic Q(s, a) of paper section 4.2 (Eq. 6): the state and action concatenated,
    hidden ReLU layers, one linear output."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, s: chex.Array, a: chex.Array) -> chex.Array:
        x = jnp.concatenate([s, a], axis=-1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(1)(x)[..., 0]


@struct.dataclass
class DDPGHyperparams:
    """Traced DDPG numbers; defaults from the paper's Table 3."""

    tau: chex.Array = 0.001
    gamma: chex.Array = 0.99
    actor_lr: chex.Array = 1e-4
    critic_lr: chex.Array = 1e-3
    ou_theta: chex.Array = 0.15
    ou_sigma: chex.Array = 0.2


@struct.dataclass
class DDPGState:
    """The explorer's networks, their target copies (Eq. 8-9), their Adam states (Table 3) and
    the OU noise (Eq. 10)."""

    actor: chex.ArrayTree
    critic: chex.ArrayTree
    actor_target: chex.ArrayTree
    critic_target: chex.ArrayTree
    actor_opt: chex.ArrayTree
    critic_opt: chex.ArrayTree
    noise: chex.Array  # (M,) the Ornstein-Uhlenbeck process's current value


@struct.dataclass
class DDPG:
    """Static shape of the explorer (SPEC 5: one-hot region in, M numbers out; hashable, pass
    as a static argument or close over it)."""

    state_dim: int = struct.field(pytree_node=False)
    action_dim: int = struct.field(pytree_node=False)
    hidden: Tuple[int, ...] = struct.field(pytree_node=False, default=(32, 32))

    @property
    def actor(self) -> Actor:
        return Actor(tuple(self.hidden), self.action_dim)

    @property
    def critic(self) -> Critic:
        return Critic(tuple(self.hidden))


def _adam() -> optax.GradientTransformation:
    return optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)


def check(spec: DDPG, hp: DDPGHyperparams) -> None:
    """The explorer's sizes are positive integers and its numbers in range (Table 3): tau and
    the learning rates in (0, 1], gamma and theta in [0, 1], sigma >= 0. Tracers pass."""
    if not isinstance(spec, DDPG):
        raise ValueError(f"spec must be a DDPG, got {type(spec).__name__}")
    validation.check_positive_int("state_dim", spec.state_dim)
    validation.check_positive_int("action_dim", spec.action_dim)
    if not isinstance(spec.hidden, tuple) or not spec.hidden:
        raise ValueError(f"hidden must be a non-empty tuple of layer widths, got {spec.hidden!r}")
    for width in spec.hidden:
        validation.check_positive_int("hidden widths", width)
    if not isinstance(hp, DDPGHyperparams):
        raise ValueError(f"hp must be a DDPGHyperparams, got {type(hp).__name__}")
    for name in ("tau", "actor_lr", "critic_lr"):
        validation.check_number(name, getattr(hp, name), low=0.0, high=1.0, low_open=True)
    for name in ("gamma", "ou_theta"):
        validation.check_number(name, getattr(hp, name), low=0.0, high=1.0)
    validation.check_number("ou_sigma", hp.ou_sigma, low=0.0)


def init(key: chex.PRNGKey, spec: DDPG, hp: DDPGHyperparams) -> DDPGState:
    """Fresh actor and critic, targets equal to them (paper section 4.2, Table 3; Lillicrap et
    al. 2016, Algorithm 1)."""
    validation.check_key("key", key)
    check(spec, hp)
    k_actor, k_critic = jax.random.split(key)
    s = jnp.zeros((spec.state_dim,), jnp.float32)
    a = jnp.zeros((spec.action_dim,), jnp.float32)
    actor = networks.init_params(spec.actor, k_actor, s)
    critic = networks.init_params(spec.critic, k_critic, s, a)
    actor_opt, critic_opt = _adam().init(actor), _adam().init(critic)
    actor_opt.hyperparams["learning_rate"] = jnp.asarray(hp.actor_lr, jnp.float32)
    critic_opt.hyperparams["learning_rate"] = jnp.asarray(hp.critic_lr, jnp.float32)
    return DDPGState(actor, critic, actor, critic, actor_opt, critic_opt, jnp.zeros((spec.action_dim,), jnp.float32))


def ou_step(key: chex.PRNGKey, x: chex.Array, theta: chex.Array, sigma: chex.Array) -> chex.Array:
    """One Euler step (dt = 1) of Eq. 10 with mu = 0: x + theta (0 - x) + sigma N(0, I)."""
    return x - theta * x + sigma * jax.random.normal(key, x.shape)


def to_simplex(a: chex.Array) -> chex.Array:
    """Maps an action in [0, 1]^M (clipped first) onto the simplex by normalising its sum
    (SPEC 5: M numbers mapped onto the simplex).

    Every preference is reachable (``to_simplex(w) == w`` for ``w`` on the simplex), and an
    all-zero action gives the uniform preference.
    """
    x = jnp.clip(a, 0.0, 1.0)
    total = jnp.sum(x)
    uniform = jnp.full_like(x, 1.0 / x.shape[-1])
    return jnp.where(total > SIMPLEX_FLOOR, x / jnp.maximum(total, SIMPLEX_FLOOR), uniform)


def act(key: chex.PRNGKey, spec: DDPG, state: DDPGState, s: chex.Array, hp: DDPGHyperparams):
    """The exploring action: ``mu(s)`` plus the advanced OU noise (Eq. 10), folded into
    [0, 1]^M (SPEC 5: the noise is added before the simplex map).

    Returns:
        ``(action, state)`` with the noise process advanced.
    """
    noise = ou_step(key, state.noise, hp.ou_theta, hp.ou_sigma)
    a = reflect(spec.actor.apply(state.actor, s) + noise)
    return a, state.replace(noise=noise)


def reflect(x: chex.Array) -> chex.Array:
    """Folds ``x`` into [0, 1] by reflecting at both ends (period 2), for ``act``'s noisy
    action (SPEC 5).

    Clipping the noisy action instead would put a point mass on the bounds, and through
    ``to_simplex`` on the simplex's faces and corners: with Table 3's noise a sizeable share of
    the proposals would land exactly on a one-objective corner. The noise is still added before
    the simplex map (SPEC 5).
    """
    y = jnp.mod(x, 2.0)
    return jnp.where(y > 1.0, 2.0 - y, y)


def update(spec: DDPG, state: DDPGState, batch: Transition, hp: DDPGHyperparams) -> Tuple[DDPGState, dict]:
    """One DDPG update on a minibatch: critic (Eq. 6), actor (Eq. 7), soft targets (Eq. 8-9).

    The explorer's task never terminates, so every target bootstraps.
    """
    actor_net, critic_net = spec.actor, spec.critic
    a_next = actor_net.apply(state.actor_target, batch.next_state)
    y = batch.reward + hp.gamma * critic_net.apply(state.critic_target, batch.next_state, a_next)
    y = jax.lax.stop_gradient(y)

    def critic_loss(p):
        return jnp.mean((y - critic_net.apply(p, batch.state, batch.action)) ** 2)

    c_loss, c_grad = jax.value_and_grad(critic_loss)(state.critic)
    c_upd, critic_opt = _adam().update(c_grad, state.critic_opt, state.critic)
    critic = optax.apply_updates(state.critic, c_upd)

    def actor_loss(p):  # ascend Q(s, mu(s)) through the updated critic
        return -jnp.mean(critic_net.apply(critic, batch.state, actor_net.apply(p, batch.state)))

    a_loss, a_grad = jax.value_and_grad(actor_loss)(state.actor)
    a_upd, actor_opt = _adam().update(a_grad, state.actor_opt, state.actor)
    actor = optax.apply_updates(state.actor, a_upd)

    new = state.replace(
        actor=actor,
        critic=critic,
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        actor_target=optax.incremental_update(actor, state.actor_target, hp.tau),
        critic_target=optax.incremental_update(critic, state.critic_target, hp.tau),
    )
    return new, {"critic_loss": c_loss, "actor_loss": a_loss}
