"""OLS as a method of Experiment 2 (Roijers et al. 2014; paper sections 3.1.2 and 5.1.2; SPEC
sections 6 and 7): the coverage set ``baselines.ols.train`` builds with S-QL, and at each test
preference the set's policy with the highest ``w . value``, frozen (the set is not revised at
test time).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax.baselines import coverage_set
from immorl_jax.baselines import ols as ols_algorithm
from immorl_jax.envs.layouts import initial_layout
from immorl_jax.learners import sql
from immorl_jax.methods.base import BASELINE, Method, Trained


@dataclasses.dataclass(frozen=True)
class Static:
    """OLS's shape-setting fields (``IMMORLConfig`` names; SPEC 6)."""

    episodes_per_weight: int  # S-QL episodes per popped corner weight
    coverage_set_size: int  # the coverage set's fixed capacity
    ols_warm_start: bool  # S-QL at a corner starts from the set's best policy there
    eval_episodes: int  # greedy rollouts measuring a policy's vector value


@struct.dataclass
class Numbers:
    """OLS's traced number."""

    ols_epsilon: float  # a policy joins the set if it improves its weight's value by more


def coverage_set_start(env, run, params, cs, w, q_kind: str):
    """The starting policy at test preference ``w`` of a method that holds a coverage set
    (SPEC 7): the slot with the highest ``w . value``, or a fresh table for an empty set."""
    q, slot = coverage_set.best(cs, w)
    return jnp.where(slot >= 0, q, sql.initial_q(env, q_kind, w, run.q_init, params)), slot


class OLS(Method):
    """Optimistic Linear Support with S-QL as its single-objective solver."""

    name = "ols"
    label = "OLS"
    doc = "OLS (Roijers et al. 2014): a coverage set from S-QL at the corner weights"
    order = 0
    colour = "tab:blue"
    role = BASELINE
    Static = Static
    Numbers = Numbers
    paper = {
        "sum_of_medians": {"stationary": {"sar": 125.3, "dst": 539.4, "rg": 18.1},
                           "non-stationary": {"sar": 60.1, "dst": 314.2, "rg": 12.2}},
        "hypervolume": {"stationary": {"sar": 0.73, "dst": 0.82, "rg": 0.55},
                        "non-stationary": {"sar": 0.52, "dst": 0.53, "rg": 0.31}},
    }

    def check_config(self, config) -> None:
        if config.n_episodes % config.episodes_per_weight:
            raise ValueError(
                f"n_episodes ({config.n_episodes}) must be a multiple of episodes_per_weight "
                f"({config.episodes_per_weight}) for method={self.name!r}, so the training budget splits evenly"
            )

    def check(self, env, config) -> None:
        m = env.n_objectives
        if config.coverage_set_size < m:
            raise ValueError(
                f"coverage_set_size ({config.coverage_set_size}) must be at least the number of "
                f"objectives ({m} for {env.name!r}): OLS first solves the {m} one-hot weights"
            )
        if config.n_episodes // config.episodes_per_weight < m:
            raise ValueError(
                f"n_episodes / episodes_per_weight = {config.n_episodes // config.episodes_per_weight} "
                f"solver calls, fewer than the {m} one-hot weights OLS must solve first; "
                "lower episodes_per_weight"
            )

    def train(self, key, env, clk, params, run, numbers) -> Trained:
        # The layout from the key's first split, as every method draws it (methods.immorl).
        k_layout, _, _, k_method = jax.random.split(key, 4)
        layout = initial_layout(env, k_layout, params)
        hp = sql.SQLHyperparams(alpha=numbers.alpha, epsilon=numbers.epsilon, gamma=numbers.gamma)
        own = run.own
        cs, after, records = ols_algorithm.train(
            k_method, env, clk, layout, hp, numbers.own.ols_epsilon,
            n_calls=run.n_episodes // own.episodes_per_weight, episodes_per_weight=own.episodes_per_weight,
            eval_episodes=own.eval_episodes, capacity=own.coverage_set_size, q_kind=run.q_kind,
            q_init=run.q_init, warm_start=own.ols_warm_start,
        )
        return Trained(records=records, held=cs, params=after)

    def start(self, env, run, params, held, w):
        return coverage_set_start(env, run, params, held, w, run.q_kind)

    def summarize(self, train_records):
        # OLS stops when its queue empties: how much of the budget it used
        return {}, {"solver_calls": np.asarray(train_records.active).sum(axis=-1)}

    def held_record(self, held):
        return {"value": held.value, "weight": held.weight, "mask": held.mask}
