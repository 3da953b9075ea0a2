"""Multi-policy multi-objective Q-learning with OLS's weights, acting by GPI (MPMOQL-OLS) as a
method of Experiment 2: the tabular multi-policy method of today's literature beside the
paper's (Van Moffaert, Drugan & Nowé 2013 for the multi-policy scheme; Roijers et al. 2014 for
OLS; Alegre et al. 2022, section 4, for GPI over the set; morl-baselines'
``MPMOQLearning(weight_selection_algo="ols")``).

- **Training** (paper section 3.1.2's OLS loop, SPEC 6): at each of OLS's corner weights,
  vector Q-learning (S-QL with vector tables, SPEC 3) for ``episodes_per_weight`` episodes,
  started from the set's best table there (``mpmoql_transfer``, morl-baselines'
  ``transfer_q_table``, its default) or from a fresh one (``mpmoql_q_init``: zeros, as
  morl-baselines', whatever the shared ``q_init`` says); the policy's value measured by greedy
  rollouts joins the set as morl-baselines' ``LinearSupport.add_solution`` adds it
  (``baselines.ols.add_linear_support``: unless the set beats it at every weight solved so far;
  a member it ties or beats wherever that member was best leaves, so a longer-trained table of
  the same value replaces the older one). Where no corner is left to
  solve, a uniform random weight is (morl-baselines' fallback; ``baselines.ols.RANDOM``), so
  the whole budget is spent.
- **At a test preference** (SPEC 7): GPI over the set's vector tables
  (``baselines.gpi.gpi_table``), so the zero-shot policy is GPI's and adaptation continues from
  GPI's table. Where OLS starts from one policy of its set, this combines them all.

The set is frozen at test time, as OLS's. ``baselines.gpi`` holds the algorithm; GPI-LS
(``methods.gpi_ls``) is this method with GPI-LS's weight selection.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import jax.numpy as jnp
import numpy as np

from immorl_jax.baselines import coverage_set, gpi
from immorl_jax.baselines import ols as ols_algorithm
from immorl_jax.learners import sql
from immorl_jax.methods.base import PEER, Trained, run_streams
from immorl_jax.methods import ols as ols_method
from immorl_jax.methods.ols import CoverageSetMethod, check_budget_split, check_one_hot_weights
from immorl_jax.settings import setting


@dataclasses.dataclass(frozen=True)
class Settings(ols_method.SetSettings):
    """MPMOQL-OLS's config fields. The budget's split, the set's capacity and the threshold are
    OLS's (``methods.ols.SetSettings``, one name each, so a preset's budget sets them for every
    set-building method)."""

    # morl-baselines' transfer_q_table (its default: on): Q-learning at a new weight starts from
    # the set's best table there, not from a fresh one
    mpmoql_transfer: bool = setting(True, "MPMOQL-OLS, GPI-LS: Q-learning at a new weight starts from the set's "
                                          "best table there (morl-baselines' transfer_q_table)")
    # The peers' own fresh tables, not the shared q_init (SPEC 3's optimism, chosen for S-QL):
    # morl-baselines' tables start at zeros, and under GPI an optimistic entry that a member never
    # tried outbids every learned value (benchmarks/peers.py measures it; docs/decisions.md)
    mpmoql_q_init: str = setting("zeros", "MPMOQL-OLS, GPI-LS: a fresh vector table's entries, zeros (morl-baselines') "
                                          "or optimistic; the shared q_init does not apply to them",
                                 choices=sql.Q_INITS)


@dataclasses.dataclass(frozen=True)
class Static(ols_method.SetStatic):
    """MPMOQL-OLS's shape-setting fields (``IMMORLConfig`` names)."""

    mpmoql_transfer: bool  # Q-learning at a new weight starts from the set's best table there
    mpmoql_q_init: str  # a fresh table's entries: "zeros" or "optimistic"


class MPMOQL(CoverageSetMethod):
    """Multi-policy MO Q-learning at OLS's corner weights, acting by GPI over its set
    (Van Moffaert et al. 2013; Roijers et al. 2014; Alegre et al. 2022)."""

    name = "mpmoql-ols"
    takes_step_budget = True  # its S-QL segments split a step budget (Method.plan)
    label = "MPMOQL-OLS"
    doc = "multi-policy MO Q-learning at OLS's corner weights, acting by GPI over its set (morl-baselines' MPMOQL)"
    order = 5
    colour = "tab:purple"
    role = PEER
    Settings = Settings
    Static = Static
    Numbers = ols_method.Numbers  # OLS's threshold (SPEC 6)

    def check_config(self, config) -> None:
        """The training budget splits into ``episodes_per_weight`` chunks (SPEC 6)."""
        check_budget_split(self.name, config)

    def check(self, env, config) -> None:
        """The first M weights are the one-hot ones (SPEC 6): the set and the budget must hold them."""
        check_one_hot_weights(env, config)

    def table_kind(self, run) -> str:
        """Vector tables, whatever ``q_kind`` says: GPI combines vector values (Alegre et al. 2022)."""
        return "vector"

    def choose(self, env, run) -> Optional[Callable]:
        """The weight selection (``baselines.ols.ols``'s ``choose``): None, OLS's own."""
        return None

    def train(self, key, env, clk, params, run, numbers) -> Trained:
        """The set, vector Q-learning at each selected weight (SPEC 6's loop)."""
        layout, (_, _, k_method) = run_streams(env, key, params)
        own = run.own
        cs, after, records = ols_algorithm.train(
            k_method, env, clk, layout, numbers.sql, numbers.own.ols_epsilon,
            n_calls=run.n_episodes // own.episodes_per_weight, episodes_per_weight=own.episodes_per_weight,
            plan=self.plan(run, numbers, run.n_episodes // own.episodes_per_weight, own.episodes_per_weight),
            eval_episodes=run.eval_episodes, capacity=own.coverage_set_size, q_kind=self.table_kind(run),
            q_init=own.mpmoql_q_init, warm_start=own.mpmoql_transfer, remainder=ols_algorithm.RANDOM,
            choose=self.choose(env, run), add_rule=ols_algorithm.LINEAR_SUPPORT,
        )
        return Trained(records=records, held=cs, params=after)

    def start(self, env, run, params, held, w):
        """GPI over the set at ``w`` (``baselines.gpi.gpi_table``), or a fresh table for an empty
        set (SPEC 7). Its ``source`` is the set's best slot by ``w . value``: GPI follows a slot
        per state and action, not one."""
        _, slot = coverage_set.best(held, w)
        fresh = sql.initial_q(env, self.table_kind(run), w, run.own.mpmoql_q_init, params)
        return jnp.where(slot >= 0, gpi.gpi_table(held.q, held.mask, w), fresh), slot

    def summarize(self, train_records):
        # the corner weights it trained at, the random ones, and the GPI policies its selection
        # measured (GPI-LS)
        return {}, {"solver_calls": np.asarray(train_records.active).sum(axis=-1),
                    "random_calls": np.asarray(train_records.random).sum(axis=-1),
                    "selection_evaluated": np.asarray(train_records.evaluated).sum(axis=-1)}

    def experience(self, run, train_records):
        # each weight: its episodes of Q-learning and eval_episodes greedy rollouts of its
        # policy; GPI-LS's selection adds eval_episodes rollouts of GPI at each corner it measured
        used = np.asarray(train_records.active) | np.asarray(train_records.random)
        measured = np.asarray(train_records.evaluated).sum(axis=-1)
        return {"learning": (np.asarray(train_records.episodes) * used).sum(axis=-1),
                "evaluation": (used.sum(axis=-1) + measured) * run.eval_episodes}

    def env_steps(self, run, train_records):
        # the steps of those episodes and rollouts
        used = np.asarray(train_records.active) | np.asarray(train_records.random)
        return {"learning": (np.asarray(train_records.steps) * used).sum(axis=-1),
                "evaluation": (np.asarray(train_records.eval_steps) * used).sum(axis=-1)
                + np.asarray(train_records.select_steps).sum(axis=-1)}
