"""IM-MORL and RM-MORL (paper section 4 and Figure 8; SPEC sections 4, 5 and 7): the methods, and
their training run.

One run is a ``scan`` over proposals. Each proposal (SPEC 5):

1. the explorer proposes a preference ``w``: uniform on the simplex during the warm-up and,
   for RM-MORL, always; afterwards, for IM-MORL, the DDPG actor's action for the current region
   plus Ornstein-Uhlenbeck noise, mapped onto the simplex;
2. RFPB bootstraps S-QL's initial Q-table from the region bank (Algorithm 2, lines 1-9, 16-19);
3. S-QL runs ``episodes_per_proposal`` episodes (Algorithm 1; in the non-stationary condition
   the objects move every ``relocate_every`` episodes, ``learners.nonstationary``); the
   proposal's return is the mean scalarized episode return, its robustness beta (Eq. 4) that of
   the same episodes;
4. the policy is committed to the bank (Algorithm 2, lines 10-15);
5. the predictor's error on the new sample is recorded *before* it trains on it (Table 4), the
   sample joins the predictor's dataset, and the predictor trains (after the warm-up; at the
   warm-up's end it is fitted on the warm-up data);
6. the intrinsic reward (Eq. 11) is the predictor's accuracy on the explored region's earlier
   samples after training minus before (``intrinsic_samples``), and the explorer stores the
   transition (last region, action, reward, new region) and takes
   ``explorer_updates_per_proposal`` DDPG steps.

At test time (SPEC 7) the region bank bootstraps each test preference (explorer off), or with
``bank_start="gpi"`` GPI over all its policies does (``baselines.gpi``; vector tables), and it
keeps committing the policies S-QL learns from there: Algorithm 2 goes on.

``training_run`` is the training of one seed as a pure traced function; the runner
(``experiments.program``) ``vmap``s it over seeds, so all runs of an experiment are one
compiled program (``experiments.training`` compiles the training alone). S-QL inside it runs as
the batch-level loop of ``learners.sql`` (``sql.make_rollout``), not as a vmapped
``while_loop``.

Decision (SPEC 5 leaves the units open): prediction errors and accuracies are relative errors
of the *scaled* return: the predictor's own [0, 1] units, where 0 and 1 are the worst and best
scalarized returns the env's objective bounds allow under the proposal's ``w``
(``env.scalar_return_bounds``). A raw return of exactly 0, common in RG, cannot blow the error
up, and the targets of different preferences spread over [0, 1].
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Optional, Tuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import choices, metrics
from immorl_jax.baselines import gpi
from immorl_jax.envs.base import GridEnv
from immorl_jax.explorers import ddpg, predictor, replay
from immorl_jax.learners import budget, nonstationary, sql
from immorl_jax.methods.base import CONTROL, PROPOSED, Method, Trained, run_streams
from immorl_jax.preferences import uniform_preference
from immorl_jax.rfpb import bank as rfpb_bank
from immorl_jax.rfpb import membership
from immorl_jax.rfpb.membership import TABLE_1, FuzzySets
from immorl_jax.settings import setting

INTRINSIC_SAMPLES = ("earlier", "all")
# how a test preference starts (SPEC 7): Algorithm 2's bootstrap from the preference's fuzzy
# region ("region"), or GPI over every policy the bank holds ("gpi"; Barreto et al. 2017,
# baselines.gpi), which combines the regions' vector tables as MPMOQL-OLS and GPI-LS combine
# their sets'
BANK_STARTS = ("region", "gpi")
WARMUP_BUDGETS = ("inside", "outside")


def _fuzzy_sets(value):
    # a < b < c per set; stored as a tuple of float tuples so the config stays hashable
    try:
        return FuzzySets(value).abc
    except ValueError as err:
        raise ValueError(str(err).replace("sets.abc", "fuzzy_sets")) from None
    except TypeError:
        raise ValueError(f"fuzzy_sets must be 3 rows (low, medium, high) of (a, b, c) numbers, got {value!r}") from None


def _hidden(value):
    if not isinstance(value, tuple) or not value or not all(
        isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1 for h in value
    ):
        raise ValueError(f"explorer_hidden must be a non-empty tuple of positive ints, got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class Settings:
    """IM-MORL's and RM-MORL's own config fields (SPEC 4-5), with their defaults."""

    # Budget: a proposal's S-QL episodes, and the warm-up (section 4.2)
    episodes_per_proposal: int = setting(25, "S-QL episodes per proposed preference (paper 4.2: at most 100)",
                                         positive=True)
    warmup_proposals: int = setting(20, "uniform proposals before the reward predictor is fitted (SPEC 5; "
                                        "paper: 200)", positive=True)
    # the warm-up's episodes count "inside" the n_episodes budget, or come "outside" it, before
    # the training (paper 4.2: "before the beginning of the training process"; the run's clock,
    # and so the non-stationary moves, starts after it)
    warmup_budget: str = setting("inside", "the warm-up's episodes count inside the n_episodes budget, or come "
                                           "outside it, before training (paper 4.2)", choices=WARMUP_BUDGETS)
    # RFPB (Algorithm 2, Eq. 4)
    robustness: str = setting("mean/std", "the region bank's robustness metric (Eq. 4: mean/std; ablations "
                                          "mean-std, mean)", choices=rfpb_bank.ROBUSTNESS_METRICS)
    # beta on the episode returns "scaled" to [0, 1] by the preference's return bounds (SPEC 4),
    # or on the "raw" returns (the literal Eq. 4, an ablation)
    robustness_returns: str = setting("scaled", "beta on returns scaled to [0, 1] by the preference's bounds, or "
                                                "raw (literal Eq. 4; SPEC 4)", choices=rfpb_bank.RETURN_SCALES)
    # S-QL starts from the bank's policy for the proposal's region (Algorithm 2, lines 1-9), or
    # (False, the ablation) always from a fresh table; the bank keeps committing either way
    bootstrap: bool = setting(True, "start S-QL from the region bank's policy (Algorithm 2), or always from a "
                                    "fresh table")
    bank_start: str = setting("region", "a test preference starts from its region's policy (Algorithm 2) or from "
                                        "GPI over every stored policy (gpi; needs q_kind='vector')",
                              choices=BANK_STARTS)
    fuzzy_sets: Tuple[Tuple[float, float, float], ...] = setting(
        TABLE_1, "(a, b, c) corners of the low, medium, high fuzzy sets (Table 1)", check=_fuzzy_sets)
    # Reward predictor (Table 2)
    predictor_lr: float = setting(1e-3, "reward predictor learning rate, in (0, 1] (Table 2: 0.09)",
                                  low=0.0, high=1.0, low_open=True)
    predictor_dropout: float = setting(0.3, "reward predictor dropout, in [0, 1) (Table 2)",
                                       low=0.0, high=1.0, high_open=True)
    predictor_loss: str = setting("bce", "reward predictor loss: bce (binary cross-entropy) or mse (SPEC 5)",
                                  choices=predictor.LOSSES)
    predictor_fit_steps: int = setting(500, "full-batch Adam steps fitting the predictor at the end of the "
                                            "warm-up (SPEC 5)", positive=True)
    predictor_steps_per_sample: int = setting(20, "full-batch Adam steps after each new sample (SPEC 5)",
                                              positive=True)
    # Intrinsic reward (Eq. 11): accuracy gain on the region's "earlier" samples, or on "all"
    # of them including the new one (the ablation)
    intrinsic_samples: str = setting("earlier", "Eq. 11's accuracy gain on the region's earlier samples, or on "
                                                "all of them", choices=INTRINSIC_SAMPLES)
    # DDPG explorer (Table 3)
    tau: float = setting(0.001, "DDPG target-network soft-update rate, in (0, 1] (Table 3)",
                         low=0.0, high=1.0, low_open=True)
    explorer_gamma: float = setting(0.99, "DDPG discount, in [0, 1] (Table 3)", low=0.0, high=1.0)
    actor_lr: float = setting(1e-4, "DDPG actor learning rate, in (0, 1] (Table 3)", low=0.0, high=1.0, low_open=True)
    critic_lr: float = setting(1e-3, "DDPG critic learning rate, in (0, 1] (Table 3)", low=0.0, high=1.0,
                               low_open=True)
    ou_theta: float = setting(0.15, "Ornstein-Uhlenbeck noise mean reversion, in [0, 1] (Table 3)", low=0.0, high=1.0)
    ou_sigma: float = setting(0.2, "Ornstein-Uhlenbeck noise scale, >= 0 (Table 3)", low=0.0)
    explorer_hidden: Tuple[int, ...] = setting((32, 32), "DDPG hidden layer widths (SPEC 5)", check=_hidden)
    explorer_updates_per_proposal: int = setting(8, "DDPG updates after each proposal (SPEC 5)", positive=True)
    explorer_batch_size: int = setting(32, "DDPG replay batch size (SPEC 5)", positive=True)


@dataclasses.dataclass(frozen=True)
class Static:
    """IM-MORL's and RM-MORL's shape-setting fields (``IMMORLConfig`` names; SPEC 4-5)."""

    episodes_per_proposal: int  # S-QL episodes per proposed preference
    warmup_proposals: int  # uniform proposals before the predictor is fitted
    warmup_budget: str  # the warm-up "inside" the n_episodes budget, or "outside" (before it)
    robustness: str  # the bank's robustness metric (Eq. 4)
    robustness_returns: str  # beta on "scaled" or "raw" returns (SPEC 4)
    bootstrap: bool  # RFPB bootstraps S-QL (Algorithm 2), or always a fresh table
    bank_start: str  # a test preference starts from its "region"'s policy or from "gpi" over the bank
    fuzzy_sets: Tuple[Tuple[float, float, float], ...]  # Table 1's (a, b, c) per set
    predictor_loss: str  # "bce" or "mse"
    predictor_fit_steps: int  # Adam steps fitting the predictor at the warm-up's end
    predictor_steps_per_sample: int  # Adam steps after each later sample
    intrinsic_samples: str  # Eq. 11 on the region's "earlier" samples or "all"
    explorer_hidden: Tuple[int, ...]  # DDPG's hidden widths (RM-MORL carries the same state)
    explorer_updates_per_proposal: int  # DDPG updates after each proposal
    explorer_batch_size: int  # DDPG's replay minibatch


@struct.dataclass
class Numbers:
    """IM-MORL's and RM-MORL's traced numbers (Tables 2 and 3)."""

    predictor_lr: float
    predictor_dropout: float
    tau: float
    explorer_gamma: float
    actor_lr: float
    critic_lr: float
    ou_theta: float
    ou_sigma: float


@struct.dataclass
class RunState:
    """Everything a run carries from one proposal to the next (one seed; SPEC 5's proposal loop)."""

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
    """Per-proposal records (leading axis: proposals; with seeds in front from ``run_seeds``): SPEC 5's
    outcome of each proposal, and Table 4's prediction errors."""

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
    replaced: chex.Array  # (P,) bool: its commit displaced a stored policy (Algorithm 2, lines 11-12)
    warmup: chex.Array  # (P,) bool: a warm-up proposal (not counted in the prediction error)
    moved: chex.Array  # (P,) int32 objects moved during the proposal (non-stationary condition)
    steps: chex.Array  # (P,) int32 environment steps of the proposal's S-QL episodes
    episodes: chex.Array  # (P,) int32 of those episodes, those it finished (a step budget cuts the last short)


def _ddpg_hp(n: Numbers) -> ddpg.DDPGHyperparams:
    return ddpg.DDPGHyperparams(
        tau=n.tau, gamma=n.explorer_gamma, actor_lr=n.actor_lr, critic_lr=n.critic_lr,
        ou_theta=n.ou_theta, ou_sigma=n.ou_sigma,
    )


def training_run(key: chex.PRNGKey, env: GridEnv, params, run, numbers, intrinsic: bool,
                 clk: Optional[nonstationary.Clock] = None):
    """One seed's training run, traced: ``(RunState, ProposalRecords)`` (section 4.2 and Figure 8;
    the six steps of a proposal in the module docstring, SPEC 5).

    ``run`` / ``numbers`` are the ``experiments.config.RunStatic`` / ``RunNumbers`` of the
    config (this method's ``Static`` / ``Numbers`` as ``.own``); ``intrinsic`` picks
    IM-MORL's DDPG explorer (True) or RM-MORL's uniform proposals (False). ``clk``: the run's
    clock (``Method.train``'s); None: one made from ``key`` (Experiment 1's training alone).
    """
    static, own = run.own, numbers.own
    m = env.n_objectives
    bank_cfg = bank_config(m, static)
    n_regions = bank_cfg.n_regions
    n_warm = static.warmup_proposals
    # a warm-up outside the budget comes before the run's clock starts: its proposals play at
    # negative episode numbers, where no move is ever due (learners.nonstationary)
    n_before = n_warm if static.warmup_budget == "outside" else 0
    n_props = run.n_episodes // static.episodes_per_proposal + n_before
    spec = ddpg.DDPG(n_regions, m, tuple(static.explorer_hidden))
    ddpg_hp = _ddpg_hp(own)
    n_per = static.episodes_per_proposal
    plan = budget.plan(run, numbers, n_props, n_per)  # a step budget: the config has no warm-up outside it
    clk = nonstationary.clock(key, numbers.nonstationary, run) if clk is None else clk
    im = intrinsic

    layout, (k_pred, k_ddpg, k_loop) = run_streams(env, key, params)
    q_shape = sql.zero_q(env, run.q_kind).shape
    state = RunState(
        key=k_loop,
        params=layout,
        bank=rfpb_bank.empty_bank(n_regions, q_shape),
        predictor=predictor.init(k_pred, n_regions, own.predictor_lr),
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
            k, pstate, data, n_regions, n_steps, own.predictor_dropout, static.predictor_loss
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
        q_init, source = start_table(env, bank_cfg, run, state.params, state.bank, w)
        params, q, stats, moved = nonstationary.segment(
            env, clk, k_sql, state.params, w, q_init, plan.hp_of(p), (p - n_before) * n_per, plan.rows, plan.capped
        )
        ret = budget.mean_over_episodes(plan, stats, stats.scalar_return)
        beta = policy_beta(env, static, state.params, w, stats.scalar_return, budget.episode_mask(plan, stats))
        replaced = rfpb_bank.replaces(bank_cfg, state.bank, w, beta)
        bank = rfpb_bank.commit(bank_cfg, state.bank, w, q, beta)

        # 5. the predictor: error before training on the sample, then train
        lo, hi = env.scalar_return_bounds(w, state.params)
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
            vector_return=budget.mean_over_episodes(plan, stats, stats.vector_return), target=y, prediction=pred,
            error=100.0 * predictor.relative_error(pred, y), intrinsic_reward=r_int, beta=beta,
            replaced=replaced, warmup=warm, moved=moved, steps=jnp.sum(stats.length),
            episodes=budget.episodes_run(stats),
        )
        return new, rec

    return jax.lax.scan(proposal, state, jnp.arange(n_props))


def policy_beta(env: GridEnv, static: "Static", params, w, returns, mask=None) -> chex.Array:
    """The robustness beta (Eq. 4) of a policy from its scalarized episode ``returns`` under
    ``w``: on the returns scaled to [0, 1] by ``env.scalar_return_bounds(w, params)`` with the
    std floor ``rfpb.bank.SCALED_STD_FLOOR`` (SPEC 4), or on the raw returns
    (``robustness_returns="raw"``, the literal Eq. 4); over the episodes ``mask`` marks (all)."""
    mask = jnp.ones_like(returns, bool) if mask is None else mask
    raw = choices.is_(static.robustness_returns, rfpb_bank.RETURN_SCALES, "raw")
    if raw is True:
        return rfpb_bank.robustness(returns, mask, static.robustness)
    scaled = rfpb_bank.scale_returns(returns, env.scalar_return_bounds(w, params))
    if raw is False:
        return rfpb_bank.robustness(scaled, mask, static.robustness, rfpb_bank.SCALED_STD_FLOOR)
    # A traced choice: the returns and the floor are selected, and one beta computed from them.
    # (Two betas and a select of the results would round the scaled one differently, by an ulp:
    # XLA fuses its sums with the raw one's, unlike the static choice.)
    x = jnp.where(raw, returns, scaled)
    floor = jnp.where(raw, rfpb_bank.STD_FLOOR, rfpb_bank.SCALED_STD_FLOOR)
    return rfpb_bank.robustness(x, mask, static.robustness, floor)


def bank_config(n_objectives: int, static: "Static") -> rfpb_bank.RFPB:
    """The region bank's static config: the run's fuzzy sets (Table 1) and robustness (Eq. 4)."""
    return rfpb_bank.RFPB(n_objectives, sets=FuzzySets(static.fuzzy_sets), robustness=static.robustness)


def start_table(env: GridEnv, bank_cfg: rfpb_bank.RFPB, run, params, bank, w):
    """S-QL's first Q-table for preference ``w`` and the region it came from (-1: a fresh one).

    Algorithm 2, lines 1-9: the bank's policy for ``w``'s region (or a neighbour's); a fresh
    ``initial_q`` table when the bank has none, or always with ``bootstrap=False`` (ablation).
    """
    fresh = sql.initial_q(env, run.q_kind, w, run.q_init, params)
    if not run.own.bootstrap:
        return fresh, jnp.int32(-1)
    q, source = rfpb_bank.bootstrap(bank_cfg, bank, w)
    return jnp.where(source >= 0, q, fresh), source


class IMMORL(Method):
    """IM-MORL: DDPG proposes preferences, rewarded by the predictor's accuracy gain (Eq. 11);
    RFPB bootstraps S-QL and keeps the robust policies (Algorithm 2)."""

    name = "im-morl"
    takes_step_budget = True  # its S-QL segments split a step budget (Method.plan)
    label = "IM-MORL"
    doc = "IM-MORL: intrinsically motivated preference proposals (DDPG), the region bank"
    order = 2
    colour = "tab:green"
    role = PROPOSED
    predicts_rewards = True
    metric_labels = {"prediction_error": "prediction error (%)"}
    Settings = Settings
    Static = Static
    Numbers = Numbers
    traced_choices = ("robustness_returns",)  # two betas of the same episodes: one program
    intrinsic: ClassVar[bool] = True
    # SPEC 8: Table 4 (mean, std) and Tables 5-8 (means).
    paper = {
        "prediction_error": {"sar": (16.4, 3.7), "dst": (7.6, 2.9), "rg": (9.2, 5.3)},
        "sum_of_medians": {"stationary": {"sar": 123.9, "dst": 535.2, "rg": 16.9},
                           "non-stationary": {"sar": 95.4, "dst": 444.8, "rg": 15.3}},
        "hypervolume": {"stationary": {"sar": 0.65, "dst": 0.75, "rg": 0.48},
                        "non-stationary": {"sar": 0.81, "dst": 0.87, "rg": 0.65}},
    }

    def check_config(self, config) -> None:
        """The budget splits into whole proposals, and some come after the warm-up (SPEC 5)."""
        if config.n_episodes % config.episodes_per_proposal:
            raise ValueError(
                f"n_episodes ({config.n_episodes}) must be a multiple of episodes_per_proposal "
                f"({config.episodes_per_proposal})"
            )
        budget.check_split(self.name, config.step_budget, config.n_proposals, "proposals")
        if config.step_budget is not None and config.warmup_budget != "inside":
            raise ValueError(f"step_budget needs warmup_budget='inside', got {config.warmup_budget!r}: "
                             "a step budget splits over the run's proposals, the warm-up's included")
        if config.bank_start == "gpi" and (config.q_kind != "vector" or not config.bootstrap):
            raise ValueError(
                f"bank_start='gpi' needs q_kind='vector' and bootstrap=True (GPI combines the bank's "
                f"vector tables), got q_kind={config.q_kind!r}, bootstrap={config.bootstrap!r}"
            )
        if config.warmup_budget == "inside" and config.warmup_proposals >= config.n_proposals:
            raise ValueError(
                f"warmup_proposals ({config.warmup_proposals}) must be smaller than the run's "
                f"{config.n_proposals} proposals (n_episodes / episodes_per_proposal), so that "
                "some proposals come after the warm-up; or set warmup_budget='outside'"
            )

    def train(self, key, env, clk, params, run, numbers) -> Trained:
        """The proposals of section 4.2 (SPEC 5); what it holds is the region bank Pi (Algorithm 2)."""
        state, records = training_run(key, env, params, run, numbers, self.intrinsic, clk)
        return Trained(records=records, held=state.bank, params=state.params)

    def start(self, env, run, params, held, w):
        """RFPB's bootstrap at a test preference, explorer off (Algorithm 2, lines 1-9; SPEC 7),
        or with ``bank_start="gpi"`` GPI over every stored policy (``baselines.gpi.gpi_table``)
        once the bank holds one; ``source`` is the region Algorithm 2 would have started from
        either way (GPI follows a stored policy per state and action, not one)."""
        q, source = start_table(env, bank_config(env.n_objectives, run.own), run, params, held, w)
        if run.own.bank_start == "gpi":
            q = jnp.where(jnp.any(held.occupied), gpi.gpi_table(held.q, held.occupied, w), q)
        return q, source

    def finish(self, env, run, params, held, w, q, returns):
        """The bank keeps committing at test time (Algorithm 2, lines 10-15; paper section 5.1.2)."""
        beta = policy_beta(env, run.own, params, w, returns)
        return rfpb_bank.commit(bank_config(env.n_objectives, run.own), held, w, q, beta)

    def summarize(self, train_records):
        """Each seed's prediction error (Table 4; SPEC 5), and how often the bank replaced a policy."""
        error = np.asarray(train_records.error)
        per_seed = {"prediction_error": metrics.prediction_error(error, train_records.warmup).tolist()}
        # how often a commit displaced a stored policy (SPEC 4: the bank's ordering at work)
        replacements = np.asarray(train_records.replaced).sum(axis=-1)
        return per_seed, {"error_curve": error.mean(axis=0), "bank_replacements": replacements}

    def held_record(self, held):
        return {"beta": held.beta, "occupied": held.occupied}

    def experience(self, run, train_records):
        # every proposal's S-QL episodes, the warm-up's included
        episodes = np.asarray(train_records.episodes)
        return {"learning": episodes.sum(axis=-1), "evaluation": np.zeros(episodes.shape[0], int)}

    def env_steps(self, run, train_records):
        steps = np.asarray(train_records.steps)
        return {"learning": steps.sum(axis=-1), "evaluation": np.zeros(steps.shape[0], int)}


class RMMORL(IMMORL):
    """RM-MORL: IM-MORL's pipeline with uniform random proposals throughout (no DDPG; paper section
    5.1.1, SPEC 5)."""

    name = "rm-morl"
    label = "RM-MORL"
    doc = "RM-MORL: IM-MORL with uniform random preference proposals (no DDPG)"
    order = 3
    colour = "tab:red"
    role = CONTROL
    intrinsic = False
    paper = {"prediction_error": {"sar": (48.1, 4.2), "dst": (38.7, 5.1), "rg": (35.2, 6.3)}}
