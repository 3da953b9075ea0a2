"""OLS as a method of Experiment 2 (Roijers et al. 2014; paper sections 3.1.2 and 5.1.2; SPEC
sections 6 and 7): the coverage set ``baselines.ols.train`` builds with S-QL, and at each test
preference the set's policy with the highest ``w . value``, frozen (the set is not revised at
test time).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax.baselines import coverage_set
from immorl_jax.baselines import ols as ols_algorithm
from immorl_jax.learners import budget, sql
from immorl_jax.methods.base import BASELINE, Method, Trained, run_streams
from immorl_jax.settings import setting


@dataclasses.dataclass(frozen=True)
class SetSettings:
    """The fields of every method that builds a set at OLS's corner weights (OLS, MPMOQL-OLS,
    GPI-LS; SPEC 6): declared once, so a preset's budget sets them for all of them."""

    episodes_per_weight: int = setting(250, "OLS: S-QL episodes per popped corner weight (SPEC 6)", positive=True)
    coverage_set_size: int = setting(10, "OLS: capacity of the coverage set (>= objectives; SPEC 6)", positive=True)
    # a policy joins the set if it improves its weight's value by more
    ols_epsilon: float = setting(0.01, "OLS: a policy joins the set if it improves its weight's value by more, "
                                       ">= 0 (SPEC 6)", low=0.0)


@dataclasses.dataclass(frozen=True)
class Settings(SetSettings):
    """OLS's own config fields (Roijers et al. 2014; SPEC 6), with their defaults."""

    # S-QL at a corner starts from a fresh table (Roijers et al. 2014), or (True) from the
    # set's best policy there: reuse of a scalar table that was learned for another weight
    ols_warm_start: bool = setting(False, "OLS: S-QL at a corner starts from the set's best policy instead of a "
                                          "fresh table")
    # once OLS's queue empties, the rest of its budget is left unused ("stop", Roijers et al.
    # 2014), or spent re-solving the set's corner weights in turn, warm-started from the set's
    # policy there ("refine"; the result joins the set by OLS's own rule)
    # (with a step_budget the default is "refine": Method.whole_budget, so the budget is spent)
    ols_remainder: str = setting("stop", "OLS: once its queue empties, stop (the rest of the budget unused) or "
                                         "refine the set's corners; with a step_budget the default is refine, so "
                                         "the budget is spent", choices=ols_algorithm.REMAINDERS)


@dataclasses.dataclass(frozen=True)
class SetStatic:
    """The shape-setting fields ``SetSettings`` holds (``IMMORLConfig`` names; SPEC 6)."""

    episodes_per_weight: int  # S-QL episodes per popped corner weight
    coverage_set_size: int  # the coverage set's fixed capacity


@dataclasses.dataclass(frozen=True)
class Static(SetStatic):
    """OLS's shape-setting fields (``IMMORLConfig`` names; SPEC 6)."""

    ols_warm_start: bool  # S-QL at a corner starts from the set's best policy there
    ols_remainder: str  # what the calls left once the queue empties do: "stop" or "refine"


@struct.dataclass
class Numbers:
    """OLS's traced number (SPEC 6's epsilon), MPMOQL-OLS's and GPI-LS's too."""

    ols_epsilon: float  # a policy joins the set if it improves its weight's value by more


def check_budget_split(method: str, config) -> None:
    """The training budget splits into ``episodes_per_weight`` solver calls (SPEC 6), and a step
    budget gives each call a step or more: the check of every method whose weights are OLS's
    corners (OLS, MPMOQL-OLS, GPI-LS)."""
    if config.n_episodes % config.episodes_per_weight:
        raise ValueError(
            f"n_episodes ({config.n_episodes}) must be a multiple of episodes_per_weight "
            f"({config.episodes_per_weight}) for method={method!r}, so the training budget splits evenly"
        )
    budget.check_split(method, config.step_budget, config.n_episodes // config.episodes_per_weight, "solver calls")


def check_one_hot_weights(env, config) -> None:
    """The first M solver calls are the one-hot weights (SPEC 6): the set and the budget must
    hold them."""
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


class CoverageSetMethod(Method):
    """A method that holds a coverage set (OLS, TLO): at each test preference it starts from the
    set's policy with the highest ``w . value`` (SPEC 7), a fresh table for an empty set, and
    keeps the set frozen."""

    def table_kind(self, run) -> str:
        """The kind of the set's tables (``sql.Q_KINDS``; SPEC 3)."""
        return run.q_kind

    def start(self, env, run, params, held, w):
        """The set's policy with the highest ``w . value``, or a fresh table for an empty set (SPEC 7)."""
        q, slot = coverage_set.best(held, w)
        fresh = sql.initial_q(env, self.table_kind(run), w, run.q_init, params)
        return jnp.where(slot >= 0, q, fresh), slot

    def held_record(self, held):
        return {"value": held.value, "weight": held.weight, "mask": held.mask}


class OLS(CoverageSetMethod):
    """Optimistic Linear Support with S-QL as its single-objective solver (Roijers et al. 2014; SPEC 6)."""

    name = "ols"
    takes_step_budget = True  # its S-QL segments split a step budget (Method.plan)
    whole_budget = {"ols_remainder": "refine"}  # the calls its queue leaves re-solve its corners
    label = "OLS"
    doc = "OLS (Roijers et al. 2014): a coverage set from S-QL at the corner weights"
    order = 0
    colour = "tab:blue"
    role = BASELINE
    Settings = Settings
    Static = Static
    Numbers = Numbers
    traced_choices = ("ols_remainder",)  # the same calls either way: one program
    paper = {
        "sum_of_medians": {"stationary": {"sar": 125.3, "dst": 539.4, "rg": 18.1},
                           "non-stationary": {"sar": 60.1, "dst": 314.2, "rg": 12.2}},
        "hypervolume": {"stationary": {"sar": 0.73, "dst": 0.82, "rg": 0.55},
                        "non-stationary": {"sar": 0.52, "dst": 0.53, "rg": 0.31}},
    }

    def check_config(self, config) -> None:
        """The training budget splits into ``episodes_per_weight`` chunks (SPEC 6)."""
        check_budget_split(self.name, config)

    def check(self, env, config) -> None:
        """OLS first solves the M one-hot weights (SPEC 6): the set and the budget must hold them."""
        check_one_hot_weights(env, config)

    def train(self, key, env, clk, params, run, numbers) -> Trained:
        """OLS's coverage set, S-QL at each popped corner weight (SPEC 6; paper section 3.1.2)."""
        layout, (_, _, k_method) = run_streams(env, key, params)
        own = run.own
        cs, after, records = ols_algorithm.train(
            k_method, env, clk, layout, numbers.sql, numbers.own.ols_epsilon,
            n_calls=run.n_episodes // own.episodes_per_weight, episodes_per_weight=own.episodes_per_weight,
            plan=self.plan(run, numbers, run.n_episodes // own.episodes_per_weight, own.episodes_per_weight),
            eval_episodes=run.eval_episodes, capacity=own.coverage_set_size, q_kind=run.q_kind,
            q_init=run.q_init, warm_start=own.ols_warm_start, remainder=own.ols_remainder,
        )
        return Trained(records=records, held=cs, params=after)

    def summarize(self, train_records):
        # OLS stops when its queue empties: how many calls it made, and how many refined
        return {}, {"solver_calls": np.asarray(train_records.active).sum(axis=-1),
                    "refine_calls": np.asarray(train_records.refine).sum(axis=-1)}

    def experience(self, run, train_records):
        # the calls whose policy the set could keep: OLS's own and the refine calls; each ran
        # its S-QL episodes and eval_episodes greedy rollouts
        used = np.asarray(train_records.active) | np.asarray(train_records.refine)
        return {"learning": (np.asarray(train_records.episodes) * used).sum(axis=-1),
                "evaluation": used.sum(axis=-1) * run.eval_episodes}

    def env_steps(self, run, train_records):
        # the steps of the calls experience counts
        used = np.asarray(train_records.active) | np.asarray(train_records.refine)
        return {"learning": (np.asarray(train_records.steps) * used).sum(axis=-1),
                "evaluation": (np.asarray(train_records.eval_steps) * used).sum(axis=-1)}
