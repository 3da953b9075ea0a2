"""The shared part of every run's config (SPEC 2, 3 and 7): the budget, S-QL, the test protocol
and the condition, the same for every method, with their defaults, help lines and checks.

A method's own fields live in its module (``Method.Settings``); ``experiments.IMMORLConfig``
joins the two. This module sits below both, so the method registry can refuse a method whose
own setting reuses a shared name without importing the config.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from immorl_jax import settings
from immorl_jax.learners.budget import MAX_STEP_BUDGET
from immorl_jax.learners.sql import Q_INITS, Q_KINDS
from immorl_jax.settings import setting

LAYOUTS = ("canonical", "random")
CONDITIONS = ("stationary", "non-stationary")
TEST_PREFERENCE_DRAWS = ("fixed", "per-run")


def _optional_steps(field):
    def check(value):
        if value is None:
            return None
        # float32 traced numbers hold every integer up to MAX_STEP_BUDGET exactly
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_STEP_BUDGET:
            raise ValueError(f"{field} must be None (off) or an integer in [1, {MAX_STEP_BUDGET}], got {value!r}")
        return int(value)

    return check


def _key_seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise ValueError(f"test_preference_seed must be an integer in [0, 2**32), got {seed!r}")
    return seed


@dataclasses.dataclass(frozen=True)
class SharedSettings:
    """The fields every method shares (SPEC 2, 3 and 7), with their defaults."""

    # Budget (paper 5.1.1: 2,500 episodes per run)
    n_episodes: int = setting(2500, "training episodes per run (paper 5.1.1: 2500)", positive=True)
    # or a budget in environment steps (SPEC 7; morl-baselines' total_timesteps): the same
    # segments (proposals, solver calls, preferences) share N steps, the last episode of each
    # cut short; None keeps the episode budget
    step_budget: int = setting(None, "training environment steps per run instead of n_episodes' episodes, split "
                                     "evenly over the method's segments (SPEC 7); None: the episode budget",
                               check=_optional_steps("step_budget"))
    # a "random" layout per run (SPEC 2, 7: the paper's runs "differ in the distribution of
    # objects"), or the "canonical" map for every run
    layout: str = setting("random", "canonical map for every run, or a random layout per run (SPEC 2)",
                          choices=LAYOUTS)
    # S-QL (Algorithm 1, SPEC 3)
    alpha: float = setting(0.1, "S-QL learning rate, in [0, 1] (Algorithm 1)", low=0.0, high=1.0)
    epsilon: float = setting(0.1, "S-QL exploration rate, in [0, 1] (Algorithm 1)", low=0.0, high=1.0)
    gamma: float = setting(0.99, "S-QL discount, in [0, 1] (SPEC 3)", low=0.0, high=1.0)
    # morl-baselines' schedule: epsilon decays linearly from initial_epsilon to epsilon over
    # the run's first epsilon_decay_steps training steps (None: constant epsilon, the paper's)
    initial_epsilon: float = setting(1.0, "S-QL's exploration rate at the run's first step when epsilon decays, "
                                          "in [0, 1] (morl-baselines' initial_epsilon)", low=0.0, high=1.0)
    epsilon_decay_steps: int = setting(None, "training steps over which epsilon decays linearly from "
                                             "initial_epsilon to epsilon (needs step_budget); None: constant "
                                             "epsilon (morl-baselines' epsilon_decay_steps)",
                                       check=_optional_steps("epsilon_decay_steps"))
    q_kind: str = setting("scalar", "Q-table kind: scalar (w . r learned directly) or vector (one value per "
                                    "objective; SPEC 3)", choices=Q_KINDS)
    # a fresh table's entries (sql.initial_q): "optimistic" (SPEC 3: from zeros epsilon-greedy
    # S-QL never leaves DST's nearest treasure), or "zeros"
    q_init: str = setting("optimistic", "a fresh Q-table's entries: zeros, or optimistic (the best return the "
                                        "bounds allow; SPEC 3)", choices=Q_INITS)
    # Experiment 2's protocol (paper 5.1.2, SPEC 7). The condition is traced, not static: the
    # stationary and non-stationary runs of one (env, method) share one compiled program.
    condition: str = setting("stationary", "stationary, or non-stationary (objects move during training and "
                                           "test; paper 5.1.2)", choices=CONDITIONS)
    relocate_every: int = setting(100, "episodes between moves in the non-stationary condition (SPEC 2)",
                                  positive=True)
    relocate_fraction: float = setting(0.25, "share of the objects that move, in (0, 1] (rounded up; SPEC 2)",
                                       low=0.0, high=1.0, low_open=True)
    test_preferences: int = setting(10, "uniform test preferences per run, the same for every method "
                                        "(paper 5.1.2)", positive=True)
    test_episodes_per_preference: int = setting(250, "test episodes held at each test preference (paper 5.1.2)",
                                                positive=True)
    # one "fixed" set of test preferences for every run and method, drawn once from
    # test_preference_seed (SPEC 7; the paper's DST spread of +-2.8 needs one set), or drawn
    # "per-run" from each run's key
    test_preference_draw: str = setting("fixed", "one fixed set of test preferences for every run, or a set per "
                                                 "run (SPEC 7)", choices=TEST_PREFERENCE_DRAWS)
    test_preference_seed: int = setting(2018, "the key the fixed set of test preferences is drawn from (SPEC 7)",
                                        check=_key_seed)
    eval_episodes: int = setting(10, "greedy rollouts measuring a policy's value (zero-shot score; OLS's and "
                                     "TLO's sets; SPEC 6-7)", positive=True)


SHARED_SETTINGS = settings.names(SharedSettings)
SHARED_FIELDS = ("method",) + SHARED_SETTINGS  # the method is shared too: every config names one
