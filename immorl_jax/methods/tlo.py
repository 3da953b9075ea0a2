"""TLO as a method of Experiment 2 (Gabor et al. 1998; paper sections 3.1.2 and 5.1.2; SPEC
sections 6 and 7): the coverage set of TLO policies ``baselines.tlo.train`` learns at uniform
preferences, and at each test preference the set's policy with the highest ``w . value``,
frozen, acting by TLO's order at ``w`` (``tlo_test_rule``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from immorl_jax.baselines import tlo as tlo_algorithm
from immorl_jax.learners import budget
from immorl_jax.learners import tlo as tlo_learner
from immorl_jax.methods.base import BASELINE, NoNumbers, Trained, run_streams
from immorl_jax.methods.ols import CoverageSetMethod
from immorl_jax.settings import setting


@dataclasses.dataclass(frozen=True)
class Settings:
    """TLO's own config field (Gabor et al. 1998; SPEC 6), with its default."""

    tlo_preferences: int = setting(10, "TLO: uniform preferences sharing the training budget (SPEC 6)", positive=True)
    tlo_test_rule: str = setting(
        "linear", "TLO: how its tables act at a test preference: linear (w . Q, as every other method) or tlo "
        "(its own thresholded order at w)", choices=("linear", "tlo"))


@dataclasses.dataclass(frozen=True)
class Static:
    """TLO's shape-setting fields (``IMMORLConfig`` names; SPEC 6)."""

    tlo_preferences: int  # uniform preferences sharing the training budget
    tlo_test_rule: str  # how its tables act at a test preference: "tlo" or "linear"


class TLO(CoverageSetMethod):
    """Thresholded lexicographic ordering: vector Q-learning at uniform preferences (Gabor et al. 1998;
    SPEC 6)."""

    name = "tlo"
    takes_step_budget = True  # its S-QL segments split a step budget (Method.plan)
    label = "TLO"
    doc = "TLO (Gabor et al. 1998): vector Q-learning with thresholded lexicographic order"
    order = 1
    colour = "tab:orange"
    role = BASELINE
    Settings = Settings
    Static = Static
    Numbers = NoNumbers
    paper = {
        "sum_of_medians": {"stationary": {"sar": 124.7, "dst": 536.7, "rg": 17.5},
                           "non-stationary": {"sar": 56.7, "dst": 295.6, "rg": 11.8}},
        "hypervolume": {"stationary": {"sar": 0.67, "dst": 0.85, "rg": 0.58},
                        "non-stationary": {"sar": 0.57, "dst": 0.48, "rg": 0.38}},
    }

    def check_config(self, config) -> None:
        """The training budget splits evenly over the ``tlo_preferences`` preferences (SPEC 6)."""
        if config.n_episodes % config.tlo_preferences:
            raise ValueError(
                f"n_episodes ({config.n_episodes}) must be a multiple of tlo_preferences "
                f"({config.tlo_preferences}) for method={self.name!r}, so the training budget splits evenly"
            )
        budget.check_split(self.name, config.step_budget, config.tlo_preferences, "preferences")

    def train(self, key, env, clk, params, run, numbers) -> Trained:
        """A TLO policy at each of the uniform preferences (SPEC 6; paper section 3.1.2)."""
        layout, (_, _, k_method) = run_streams(env, key, params)
        cs, after, records = tlo_algorithm.train(
            k_method, env, clk, layout, numbers.sql, n_preferences=run.own.tlo_preferences,
            episodes=run.n_episodes // run.own.tlo_preferences, eval_episodes=run.eval_episodes,
            q_init=run.q_init,
            plan=self.plan(run, numbers, run.own.tlo_preferences, run.n_episodes // run.own.tlo_preferences),
        )
        return Trained(records=records, held=cs, params=after)

    def acting(self, env, run, params, w):
        """How TLO's tables act at a test preference (SPEC 6, 7): on w . Q (``tlo_test_rule=
        "linear"``, the default, as every other method), or by TLO's thresholded order at ``w``
        (``"tlo"``). Neither is the rule its start was chosen by: a slot's value was measured
        under TLO's order at the slot's own training preference, whose thresholds differ from
        w's. Measured on the committed runs (docs/decisions.md, the report's selection table):
        ``"tlo"`` widens the gap between the selected-on and the executed value and lowers
        TLO's zero-shot and adapted scores in every env, so ``"linear"`` stays."""
        if run.own.tlo_test_rule == "linear":
            return w
        return tlo_learner.preference(w, env.objective_bounds(params))

    def experience(self, run, train_records):
        # each of its preferences: its S-QL episodes, then the greedy rollouts that measure the
        # policy's value
        episodes = np.asarray(train_records.episodes)
        return {"learning": episodes.sum(axis=-1),
                "evaluation": np.full(episodes.shape[0], episodes.shape[1] * run.eval_episodes)}

    def env_steps(self, run, train_records):
        return {"learning": np.asarray(train_records.steps).sum(axis=-1),
                "evaluation": np.asarray(train_records.eval_steps).sum(axis=-1)}

    def table_kind(self, run) -> str:
        """Vector tables: TLO is vector Q-learning (SPEC 6)."""
        return "vector"  # TLO's tables are vector ones
