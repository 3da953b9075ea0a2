"""The IM-MORL and RM-MORL training run (paper section 4 and Figure 8; SPEC sections 5 and 7).

One run is a ``scan`` over proposals. Each proposal (SPEC 5):

1. the explorer proposes a preference ``w``: uniform on the simplex during the warm-up and,
   for RM-MORL, always; afterwards, for IM-MORL, the DDPG actor's action for the current region
   plus Ornstein-Uhlenbeck noise, mapped onto the simplex;
2. RFPB bootstraps S-QL's initial Q-table from the region bank (Algorithm 2, lines 1-9, 16-19);
3. S-QL runs ``episodes_per_proposal`` episodes (Algorithm 1; in the non-stationary condition
   the objects move every ``relocate_every`` episodes, ``learners.nonstationary``); the proposal's return is the
   mean scalarized episode return, its robustness beta (Eq. 4) that of the same episodes;
4. the policy is committed to the bank (Algorithm 2, lines 10-15);
5. the predictor's error on the new sample is recorded *before* it trains on it (Table 4), the
   sample joins the predictor's dataset, and the predictor trains (after the warm-up; at the
   warm-up's end it is fitted on the warm-up data);
6. the intrinsic reward (Eq. 11) is the predictor's accuracy on the explored region's earlier
   samples after training minus before (``intrinsic_samples``), and the explorer stores the transition (last region, action, reward,
   new region) and takes ``explorer_updates_per_proposal`` DDPG steps.

``run`` is the whole run of one seed as a pure function of ``(key, env, params, config)``;
``run_seeds`` is ``jit(vmap(run))`` over seeds, sharded over the local devices, so all runs of
an experiment are one compiled program. S-QL inside it runs as the batch-level loop of
``learners.sql`` (``sql.make_rollout``), not as a vmapped ``while_loop``.

Decision (SPEC 5 leaves the units open): prediction errors and accuracies are relative errors
of the *scaled* return: the predictor's own [0, 1] units, where 0 and 1 are the worst and best
scalarized returns the env's objective bounds allow under the proposal's ``w``
(``env.scalar_return_bounds``). A raw return of exactly 0, common in RG, cannot blow the error
up, and the targets of different preferences spread over [0, 1].
"""

from __future__ import annotations

import functools
from typing import Tuple, Union

import chex
import jax
import jax.numpy as jnp
from flax import struct

from immorl_jax import _platform, parallel, validation
from immorl_jax.envs.base import GridEnv, check_inputs
from immorl_jax.envs.layouts import initial_layout
from immorl_jax.experiments.config import IMMORLConfig, Numbers, _Static
from immorl_jax.explorers import ddpg, predictor, replay
from immorl_jax.explorers.preferences import uniform_preference
from immorl_jax.learners import nonstationary, sql
from immorl_jax.rfpb import bank as rfpb_bank
from immorl_jax.rfpb import membership
from immorl_jax.rfpb.membership import FuzzySets


TRAINING_METHODS = ("im-morl", "rm-morl")


@struct.dataclass
class RunState:
    """Everything a run carries from one proposal to the next (one seed)."""

    key: chex.PRNGKey
    params: chex.ArrayTree  # the env params: this run's layout
    bank: rfpb_bank.RegionBank  # the policy repository Pi (Algorithm 2)
    predictor: predictor.PredictorState
    data: predictor.Dataset  # the predictor's training set, one row per proposal
    explorer: ddpg.DDPGState  # carried (unused) by RM-MORL too, so both share one structure
    replay: replay.ReplayBuffer
    region: chex.Array  # () int32 region of the last proposal: the explorer's state


@struct.dataclass
class ProposalRecords:
    """Per-proposal records (leading axis: proposals; with seeds in front from ``run_seeds``)."""

    preference: chex.Array  # (P, M) proposed preference w
    region: chex.Array  # (P,) int32 its fuzzy region
    source: chex.Array  # (P,) int32 region whose policy bootstrapped S-QL, -1 for zeros
    scalar_return: chex.Array  # (P,) mean scalarized return of the proposal's episodes
    vector_return: chex.Array  # (P, M) mean vector return of those episodes
    target: chex.Array  # (P,) scalar_return scaled to [0, 1] by env.scalar_return_bounds(w)
    prediction: chex.Array  # (P,) the predictor's output for the region, before training on it
    error: chex.Array  # (P,) |prediction - target| / max(|target|, 1e-6) x 100 (SPEC 5)
    intrinsic_reward: chex.Array  # (P,) Eq. 11 (0 during the warm-up)
    beta: chex.Array  # (P,) robustness of the proposal's policy (Eq. 4)
    warmup: chex.Array  # (P,) bool: a warm-up proposal (not counted in the prediction error)
    moved: chex.Array  # (P,) int32 objects moved during the proposal (non-stationary condition)


def _ddpg_hp(n: Numbers) -> ddpg.DDPGHyperparams:
    return ddpg.DDPGHyperparams(
        tau=n.tau, gamma=n.explorer_gamma, actor_lr=n.actor_lr, critic_lr=n.critic_lr,
        ou_theta=n.ou_theta, ou_sigma=n.ou_sigma,
    )


def _run(key: chex.PRNGKey, env: GridEnv, params, numbers: Numbers, static: _Static):
    """One seed's run, traced (``static`` and ``env`` are compile-time constants)."""
    m = env.n_objectives
    bank_cfg = bank_config(m, static)
    n_regions = bank_cfg.n_regions
    n_props, n_warm = static.n_proposals, static.warmup_proposals
    spec = ddpg.DDPG(n_regions, m, tuple(static.explorer_hidden))
    ddpg_hp = _ddpg_hp(numbers)
    sql_hp = sql.SQLHyperparams(alpha=numbers.alpha, epsilon=numbers.epsilon, gamma=numbers.gamma)
    n_per = static.episodes_per_proposal
    clk = nonstationary.clock(key, numbers.nonstationary, static)
    im = static.method == "im-morl"

    k_layout, k_pred, k_ddpg, k_loop = jax.random.split(key, 4)
    q_shape = sql.zero_q(env, static.q_kind).shape
    state = RunState(
        key=k_loop,
        params=initial_layout(env, k_layout, params),
        bank=rfpb_bank.empty_bank(n_regions, q_shape),
        predictor=predictor.init(k_pred, n_regions, numbers.predictor_lr),
        data=predictor.empty_dataset(n_props),
        explorer=ddpg.init(k_ddpg, spec, ddpg_hp),
        replay=replay.empty(n_props, n_regions, m),
        region=jnp.int32(0),
    )

    def train_predictor(k, pstate, data, p):
        # No training during the warm-up, a full fit at its end, a few steps after each sample.
        # p is the scan index, the same for every seed, so under vmap the loop's trip count
        # stays unbatched: warm-up proposals pay for no predictor step at all.
        n_steps = jnp.where(
            p < n_warm - 1, 0,
            jnp.where(p == n_warm - 1, static.predictor_fit_steps, static.predictor_steps_per_sample),
        )
        return predictor.fit_steps(
            k, pstate, data, n_regions, n_steps, numbers.predictor_dropout, static.predictor_loss
        )

    def train_explorer(k, explorer, buf):
        def one(ex, kk):
            return ddpg.update(spec, ex, replay.sample(kk, buf, static.explorer_batch_size), ddpg_hp)[0], None

        return jax.lax.scan(one, explorer, jax.random.split(k, static.explorer_updates_per_proposal))[0]

    def proposal(state: RunState, p):
        key, k_w, k_act, k_sql, k_fit, k_upd = jax.random.split(state.key, 6)
        warm = p < n_warm
        s = jax.nn.one_hot(state.region, n_regions)

        # 1. the proposal
        w_uniform = uniform_preference(k_w, m)
        if im:
            a_explore, explorer = ddpg.act(k_act, spec, state.explorer, s, ddpg_hp)
            action = jnp.where(warm, w_uniform, a_explore)  # to_simplex(w) == w on the simplex
            w = jnp.where(warm, w_uniform, ddpg.to_simplex(a_explore))
        else:
            action, explorer, w = w_uniform, state.explorer, w_uniform
        g = membership.region_of(w, bank_cfg.region_table, bank_cfg.sets)

        # 2-4. RFPB bootstrap, S-QL, commit
        q_init, source = start_table(env, bank_cfg, static, state.bank, w)
        params, q, stats, moved = nonstationary.segment(
            env, clk, k_sql, state.params, w, q_init, sql_hp, p * n_per, n_per
        )
        ret = jnp.mean(stats.scalar_return)
        beta = rfpb_bank.robustness(stats.scalar_return, jnp.ones_like(stats.scalar_return, bool), static.robustness)
        bank = rfpb_bank.commit(bank_cfg, state.bank, w, q, beta)

        # 5. the predictor: error before training on the sample, then train
        lo, hi = env.scalar_return_bounds(w)
        y = jnp.clip((ret - lo) / (hi - lo), 0.0, 1.0)
        pred = predictor.predict(state.predictor.params, g, n_regions)
        data = predictor.add_sample(state.data, g, y)
        # Eq. 11's accuracy is measured on the region's earlier samples (default), or on them
        # and the new one ("all"): with the new sample in, the gain mostly measures how
        # surprising that sample was, i.e. a prediction-error reward, which the paper (section
        # 3.2) rejects because it draws the explorer to unpredictable regions.
        scored = data if static.intrinsic_samples == "all" else state.data
        acc_before = predictor.region_accuracy(state.predictor.params, scored, g, n_regions)
        pstate = train_predictor(k_fit, state.predictor, data, p)
        acc_after = predictor.region_accuracy(pstate.params, scored, g, n_regions)
        r_int = jnp.where(warm, 0.0, acc_after - acc_before)

        # 6. the explorer learns from its intrinsic reward (IM-MORL, after the warm-up)
        buf = state.replay
        if im:
            def learn():
                b = replay.add(buf, replay.Transition(s, action, r_int, jax.nn.one_hot(g, n_regions)))
                return train_explorer(k_upd, explorer, b), b

            explorer, buf = jax.lax.cond(warm, lambda: (explorer, buf), learn)

        new = RunState(key=key, params=params, bank=bank, predictor=pstate, data=data,
                       explorer=explorer, replay=buf, region=g)
        rec = ProposalRecords(
            preference=w, region=g, source=source, scalar_return=ret,
            vector_return=jnp.mean(stats.vector_return, axis=0), target=y, prediction=pred,
            error=100.0 * predictor.relative_error(pred, y), intrinsic_reward=r_int, beta=beta,
            warmup=warm, moved=moved,
        )
        return new, rec

    return jax.lax.scan(proposal, state, jnp.arange(n_props))


def bank_config(n_objectives: int, static: _Static) -> rfpb_bank.RFPB:
    """The region bank's static config: the run's fuzzy sets (Table 1) and robustness (Eq. 4)."""
    return rfpb_bank.RFPB(n_objectives, sets=FuzzySets(static.fuzzy_sets), robustness=static.robustness)


def start_table(env: GridEnv, bank_cfg: rfpb_bank.RFPB, static: _Static, bank, w):
    """S-QL's first Q-table for preference ``w`` and the region it came from (-1: a fresh one).

    Algorithm 2, lines 1-9: the bank's policy for ``w``'s region (or a neighbour's); a fresh
    ``initial_q`` table when the bank has none, or always with ``bootstrap=False`` (ablation).
    """
    fresh = sql.initial_q(env, static.q_kind, w, static.q_init)
    if not static.bootstrap:
        return fresh, jnp.int32(-1)
    q, source = rfpb_bank.bootstrap(bank_cfg, bank, w)
    return jnp.where(source >= 0, q, fresh), source


def _as_numbers(config: IMMORLConfig) -> Numbers:
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), config.numbers)


def check_env_config(env: GridEnv, config: IMMORLConfig):
    """The checks every run makes before compiling: an env from ``make`` and its config agree."""
    check_inputs(env)
    if not isinstance(config, IMMORLConfig):
        raise ValueError(f"config must be an IMMORLConfig, got {type(config).__name__}")
    if env.layout != config.layout:
        raise ValueError(
            f"config.layout={config.layout!r} but the env was made with layout={env.layout!r}; "
            "build the env with immorl_jax.make(name, layout=config.layout)"
        )


def _check(env: GridEnv, config: IMMORLConfig):
    check_env_config(env, config)
    if config.method not in TRAINING_METHODS:
        raise ValueError(
            f"method={config.method!r}: this is the IM-MORL / RM-MORL training run "
            f"(methods {', '.join(TRAINING_METHODS)}); run the baselines through "
            "immorl_jax.experiments.experiment2 or experiments.methods.run_seeds"
        )


@functools.partial(jax.jit, static_argnames=("env", "static"))
def _run_jit(key, env, params, numbers, static):
    return _run(key, env, params, numbers, static)


def run(key: chex.PRNGKey, env: GridEnv, params, config: IMMORLConfig = IMMORLConfig()):
    """One IM-MORL or RM-MORL training run (one seed), compiled once per (env, static config).

    Args:
        key: the run's PRNG key (its layout, networks, proposals and S-QL all derive from it).
        env, params: from ``immorl_jax.make(name, layout=config.layout)``.
        config: the run's settings; ``config.method`` picks IM-MORL or RM-MORL.

    Returns:
        ``(state, records)``: the final ``RunState`` (bank, predictor, explorer, ...) and the
        per-proposal ``ProposalRecords``.
    """
    _check(env, config)
    validation.check_key("key", key)
    env.check_params(params)
    with _platform.rng_mode():  # the same random streams as run_seeds
        return _run_jit(key, env, params, _as_numbers(config), config.static)


@functools.lru_cache(maxsize=None)
def _program(env: GridEnv, static: _Static, n_devices: int):
    def one(key, params, numbers):
        return _run(key, env, params, numbers, static)

    return parallel.sharded_vmap(one, n_devices)


def program(env: GridEnv, config: IMMORLConfig, devices: Union[str, int] = "all"):
    """The compiled batch program ``f(keys, params, numbers)`` behind ``run_seeds``.

    Every argument has a leading seed axis; ``numbers`` is a ``Numbers`` of (n,) arrays, so
    one compilation also serves a sweep over any traced number (see ``config.Numbers``).
    """
    _check(env, config)
    return _program(env, config.static, len(parallel.resolve_devices(devices)))


def run_seeds(
    keys: Union[int, chex.PRNGKey],
    env: GridEnv,
    params,
    config: IMMORLConfig = IMMORLConfig(),
    devices: Union[str, int] = "all",
) -> Tuple[RunState, ProposalRecords]:
    """``run`` for many seeds in one compiled program, sharded over ``devices``.

    Args:
        keys: (n,) typed PRNG keys, one per seed.
        env, params: from ``immorl_jax.make`` (one shared layout; with ``layout="random"`` each
            seed draws its own from its key).
        config: shared by every seed.
        devices: ``"all"`` local devices or a count (results do not depend on it).

    Returns:
        ``(state, records)`` with a leading seed axis.
    """
    fn = program(env, config, devices)
    env.check_params(params)  # one layout, shared by every seed
    return call_seeds(fn, keys, params, config)


def call_seeds(fn, keys, params, config: IMMORLConfig):
    """Calls a batch program ``fn(keys, params, numbers)`` (``program``, ``methods.program``)
    with ``params`` and ``config``'s traced numbers broadcast to one row per key."""
    validation.check_key("keys", keys, batch=True)
    n = keys.shape[0]
    lead = lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x))  # noqa: E731
    return fn(keys, jax.tree_util.tree_map(lead, params), jax.tree_util.tree_map(lead, _as_numbers(config)))
