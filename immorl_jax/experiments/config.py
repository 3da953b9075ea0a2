"""The run config and its presets (paper sections 4-5.1; SPEC sections 3-7).

``IMMORLConfig`` is the one namespace of settings a run has (the CLI's options, the presets,
``replace``): an ablation is a changed field (``config.replace(warmup_proposals=40)``), never
a code edit. What a run's *program* depends on is narrower:

- the shared part, the same for every method: the budget, S-QL, the test protocol and the
  condition (``RunStatic`` for what sets shapes and loop lengths, ``RunNumbers`` for the
  traced numbers alpha, epsilon, gamma and the condition flag);
- the method's own part, its ``Static`` and ``Numbers`` (``immorl_jax.methods``): each method
  names the fields it reads, so changing an OLS field (``coverage_set_size``) does not make an
  IM-MORL run trace again, and two configs that differ only in fields their method does not
  read are the same run (same program, same results-file hash).

Numbers are traced, so a sweep over them ``vmap``s in one compiled program; the condition is
traced too (``RunNumbers.nonstationary``): both conditions of an (env, method) share a program.

Presets: ``"default"`` (SPEC's choices), ``"quick"`` (a tenth of every budget), ``"paper"`` (the
paper's literal values where they differ and fit a 2,500-episode budget: predictor learning
rate 0.09, 100 episodes per proposal, Eq. 4's robustness on the raw returns) and
``"paper-budget"`` (the paper's literal budget too).
The paper's 200-sample warm-up cannot fit inside its own budget (200 proposals x up to 100
episodes > 2,500 episodes), so ``paper`` keeps the warm-up at a fifth of its 25 proposals;
``paper-budget`` runs all 200 *before* the 2,500 training episodes (section 4.2: "before the
beginning of the training process"; ``warmup_budget="outside"``), so IM-MORL and RM-MORL see
22,500 episodes to the baselines' 2,500, and OLS spends the budget its queue leaves unused
(``ols_remainder="refine"``). Every result records the episodes each method used
(``result["episodes"]``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, Tuple

import numpy as np
from flax import struct

from immorl_jax import methods as method_registry
from immorl_jax import validation
from immorl_jax.choices import TRACED
from immorl_jax.choices import index as choice_index
from immorl_jax.baselines.ols import REMAINDERS as OLS_REMAINDERS
from immorl_jax.rfpb.bank import RETURN_SCALES, ROBUSTNESS_METRICS
from immorl_jax.rfpb.membership import TABLE_1, FuzzySets
from immorl_jax.explorers.predictor import LOSSES
from immorl_jax.learners.sql import Q_INITS, Q_KINDS, SQLHyperparams

LAYOUTS = ("canonical", "random")
CONDITIONS = ("stationary", "non-stationary")
INTRINSIC_SAMPLES = ("earlier", "all")
WARMUP_BUDGETS = ("inside", "outside")
TEST_PREFERENCE_DRAWS = ("fixed", "per-run")


@dataclasses.dataclass(frozen=True)
class RunStatic:
    """The shape-setting part of a run's config: the hashable key of one compilation (a
    ``jit`` static argument). The shared fields, then the method's own ``Static`` (``own``).

    The layout is part of the env (and so of its hash); the condition is traced
    (``RunNumbers.nonstationary``).
    """

    method: str  # a name of immorl_jax.methods.names()
    n_episodes: int  # training episodes of the run (paper 5.1.1: 2,500)
    q_kind: str  # S-QL's table: "scalar" or "vector" (SPEC 3)
    q_init: str  # a fresh table's entries: "zeros" or "optimistic"
    relocate_every: int  # episodes between moves in the non-stationary condition
    relocate_fraction: float  # share of the objects that move (rounded up)
    test_preferences: int  # test preferences per run (paper 5.1.2: 10)
    test_episodes_per_preference: int  # test episodes held at each (paper: 250)
    test_preference_draw: str  # "fixed": one set for every run (SPEC 7); "per-run": from each run's key
    test_preference_seed: int  # the key of the fixed set
    eval_episodes: int  # greedy rollouts measuring a policy's value (zero-shot; OLS's, TLO's set)
    own: Any  # the method's Static (a frozen dataclass)

    def traced(self, choices) -> "RunStatic":
        """This config inside a compiled run: its traced choices (``TRACED_CHOICES`` and the
        method's ``traced_choices``; ``immorl_jax.choices``) replaced by their traced indices
        from ``RunNumbers.choices``, so the code that acts on them selects, not branches."""
        shared = {f: v for f, v in choices.items() if f in TRACED_CHOICES}
        own = {f: v for f, v in choices.items() if f not in TRACED_CHOICES}
        return dataclasses.replace(self, **shared, own=dataclasses.replace(self.own, **own) if own else self.own)


@struct.dataclass
class RunNumbers:
    """The traced part of a run's config: float32 scalars (or stacked arrays for a vmapped
    sweep). The shared numbers, then the method's own ``Numbers`` (``own``)."""

    alpha: Any  # S-QL learning rate
    epsilon: Any  # S-QL exploration rate
    gamma: Any  # S-QL discount
    nonstationary: Any  # 1.0 for condition="non-stationary", else 0.0: one program serves both
    own: Any  # the method's Numbers (a flax struct)
    # the traced choices, {field: index of the value in CHOICES[field]} (immorl_jax.choices):
    # TRACED_CHOICES and the method's own traced_choices
    choices: Any = None

    @property
    def sql(self) -> SQLHyperparams:
        """S-QL's hyperparameters (Algorithm 1): alpha, epsilon, gamma."""
        return SQLHyperparams(alpha=self.alpha, epsilon=self.epsilon, gamma=self.gamma)


# The fields every method shares: those of RunStatic and RunNumbers, the layout (part of the
# env) and the condition (traced as RunNumbers.nonstationary).
SHARED_STATIC_FIELDS = tuple(f.name for f in dataclasses.fields(RunStatic) if f.name != "own")
# Shared choices between computations of the same shapes: traced (immorl_jax.choices), so a
# setting of one is not a program of its own.
TRACED_CHOICES = ("q_init", "test_preference_draw")
SHARED_NUMBER_FIELDS = ("alpha", "epsilon", "gamma")
SHARED_FIELDS = SHARED_STATIC_FIELDS + SHARED_NUMBER_FIELDS + ("layout", "condition")

# (low, high, low open, high open) of every number field; None is unbounded. Rates and
# discounts lie in [0, 1], learning rates and tau in (0, 1] (0 would freeze a learner), the
# dropout rate in [0, 1) (1 would drop every unit), noise scales and thresholds are >= 0.
NUMBER_RANGES = {
    "alpha": (0.0, 1.0, False, False),
    "epsilon": (0.0, 1.0, False, False),
    "gamma": (0.0, 1.0, False, False),
    "predictor_lr": (0.0, 1.0, True, False),
    "predictor_dropout": (0.0, 1.0, False, True),
    "tau": (0.0, 1.0, True, False),
    "explorer_gamma": (0.0, 1.0, False, False),
    "actor_lr": (0.0, 1.0, True, False),
    "critic_lr": (0.0, 1.0, True, False),
    "ou_theta": (0.0, 1.0, False, False),
    "ou_sigma": (0.0, None, False, False),
    "ols_epsilon": (0.0, None, False, False),
    "relocate_fraction": (0.0, 1.0, True, False),
}
POSITIVE_INT_FIELDS = (
    "n_episodes", "episodes_per_proposal", "warmup_proposals", "predictor_fit_steps",
    "predictor_steps_per_sample", "explorer_updates_per_proposal", "explorer_batch_size",
    "relocate_every", "test_preferences", "test_episodes_per_preference", "eval_episodes",
    "episodes_per_weight", "coverage_set_size", "tlo_preferences",
)


@dataclasses.dataclass(frozen=True)
class IMMORLConfig:
    """Everything one run needs, defaults from SPEC 3-7: the shared budget, S-QL, test protocol
    and condition, and the fields of the built-in methods (each method's ``Static`` and
    ``Numbers`` in ``immorl_jax.methods`` say which of them it reads)."""

    # a registered method (immorl_jax.methods.names()); by default the paper's (methods.DEFAULT)
    method: str = method_registry.DEFAULT
    # Budgets (paper 5.1.1: 2,500 episodes per run)
    n_episodes: int = 2500
    episodes_per_proposal: int = 25  # S-QL episodes per proposed preference (paper: "max 100")
    warmup_proposals: int = 20  # uniform proposals before the predictor is fitted (paper: 200)
    # the warm-up's episodes count "inside" the n_episodes budget, or come "outside" it, before
    # the training (paper 4.2: "before the beginning of the training process"; the run's clock,
    # and so the non-stationary moves, starts after it)
    warmup_budget: str = "inside"
    # a "random" layout per run (SPEC 2, 7: the paper's runs "differ in the distribution of
    # objects"), or the "canonical" map for every run
    layout: str = "random"
    # S-QL (Algorithm 1, SPEC 3)
    alpha: float = 0.1
    epsilon: float = 0.1
    gamma: float = 0.99
    q_kind: str = "scalar"
    # a fresh table's entries (sql.initial_q): "optimistic" (SPEC 3: from zeros epsilon-greedy
    # S-QL never leaves DST's nearest treasure), or "zeros"
    q_init: str = "optimistic"
    # RFPB (Algorithm 2, Eq. 4)
    robustness: str = "mean/std"
    # beta on the episode returns "scaled" to [0, 1] by the preference's return bounds (SPEC 4),
    # or on the "raw" returns (the literal Eq. 4, an ablation)
    robustness_returns: str = "scaled"
    # S-QL starts from the bank's policy for the proposal's region (Algorithm 2, lines 1-9), or
    # (False, the ablation) always from a fresh table; the bank keeps committing either way
    bootstrap: bool = True
    # The (a, b, c) corners of the low / medium / high fuzzy sets (Table 1; "fuzzy-sets" ablation)
    fuzzy_sets: Tuple[Tuple[float, float, float], ...] = TABLE_1
    # Reward predictor (Table 2)
    predictor_lr: float = 1e-3  # paper: 0.09 (the "paper" preset)
    predictor_dropout: float = 0.3
    predictor_loss: str = "bce"  # binary cross-entropy on the sigmoid output, or "mse"
    predictor_fit_steps: int = 500  # full-batch Adam steps on the warm-up data
    predictor_steps_per_sample: int = 20  # full-batch Adam steps after each new sample
    # Intrinsic reward (Eq. 11): accuracy gain on the region's "earlier" samples, or on "all"
    # of them including the new one (the ablation)
    intrinsic_samples: str = "earlier"
    # DDPG explorer (Table 3)
    tau: float = 0.001
    explorer_gamma: float = 0.99
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    ou_theta: float = 0.15
    ou_sigma: float = 0.2
    explorer_hidden: Tuple[int, ...] = (32, 32)
    explorer_updates_per_proposal: int = 8
    explorer_batch_size: int = 32
    # Experiment 2's protocol (paper 5.1.2, SPEC 7). The condition is traced, not static: the
    # stationary and non-stationary runs of one (env, method) share one compiled program.
    condition: str = "stationary"  # or "non-stationary": objects move during training and test
    relocate_every: int = 100  # episodes between moves in the non-stationary condition
    relocate_fraction: float = 0.25  # share of the objects that move (rounded up)
    test_preferences: int = 10  # uniform test preferences per run, the same for every method
    test_episodes_per_preference: int = 250
    # one "fixed" set of test preferences for every run and method, drawn once from
    # test_preference_seed (SPEC 7; the paper's DST spread of +-2.8 needs one set), or drawn
    # "per-run" from each run's key
    test_preference_draw: str = "fixed"
    test_preference_seed: int = 2018
    eval_episodes: int = 10  # greedy rollouts measuring a coverage-set policy's vector value
    # OLS (Roijers et al. 2014; SPEC 6)
    episodes_per_weight: int = 250  # S-QL episodes per popped corner weight
    coverage_set_size: int = 10  # the fixed capacity of the coverage set (>= objectives)
    ols_epsilon: float = 0.01  # a policy joins the set if it improves its weight's value by more
    # S-QL at a corner starts from a fresh table (Roijers et al. 2014), or (True) from the
    # set's best policy there: reuse of a scalar table that was learned for another weight
    ols_warm_start: bool = False
    # once OLS's queue empties, the rest of its budget is left unused ("stop", Roijers et al.
    # 2014), or spent re-solving the set's corner weights in turn, warm-started from the set's
    # policy there ("refine"; the result joins the set by OLS's own rule)
    ols_remainder: str = "stop"
    # TLO (Gabor et al. 1998; SPEC 6)
    tlo_preferences: int = 10  # uniform preferences sharing the training budget

    def __post_init__(self):
        method = method_registry.get(self.method)  # an unknown name: the allowed ones, the closest
        for name, allowed in CHOICES.items():  # the same table gives the CLI its choices
            validation.check_choice(name, getattr(self, name), allowed)
        for name in POSITIVE_INT_FIELDS:
            validation.check_positive_int(name, getattr(self, name))
        for name in ("ols_warm_start", "bootstrap"):
            validation.check_bool(name, getattr(self, name))
        seed = self.test_preference_seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
            raise ValueError(f"test_preference_seed must be an integer in [0, 2**32), got {seed!r}")
        try:  # a < b < c per set; stored as a tuple of float tuples so the config stays hashable
            object.__setattr__(self, "fuzzy_sets", FuzzySets(self.fuzzy_sets).abc)
        except ValueError as err:
            raise ValueError(str(err).replace("sets.abc", "fuzzy_sets")) from None
        except TypeError:
            raise ValueError(
                f"fuzzy_sets must be 3 rows (low, medium, high) of (a, b, c) numbers, got {self.fuzzy_sets!r}"
            ) from None
        for name, (low, high, low_open, high_open) in NUMBER_RANGES.items():
            validation.check_number(name, getattr(self, name), low=low, high=high,
                                    low_open=low_open, high_open=high_open, scalar=True)
        hidden = self.explorer_hidden
        if not isinstance(hidden, tuple) or not hidden or not all(
            isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1 for h in hidden
        ):
            raise ValueError(f"explorer_hidden must be a non-empty tuple of positive ints, got {hidden!r}")
        # The method's own checks (budget splits, ...): only the method that reads a field
        # checks it, so a short IM-MORL run is not refused for an OLS setting it does not use.
        method.check_config(self)

    @property
    def n_proposals(self) -> int:
        """IM-MORL / RM-MORL: proposals per run (``n_episodes / episodes_per_proposal``)."""
        return self.n_episodes // self.episodes_per_proposal

    def replace(self, **changes) -> "IMMORLConfig":
        """A copy with ``changes`` applied; unknown field names are refused."""
        validation.check_known_keys("config field", changes, FIELDS)
        return dataclasses.replace(self, **changes)

    @property
    def method_object(self) -> method_registry.Method:
        """The registered method this config runs."""
        return method_registry.get(self.method)

    @property
    def numbers(self) -> RunNumbers:
        """The traced fields (shared, and the method's own), as Python floats."""
        method = self.method_object
        traced = TRACED_CHOICES + tuple(method.traced_choices)
        return RunNumbers(
            **{f: float(getattr(self, f)) for f in SHARED_NUMBER_FIELDS},
            nonstationary=float(self.condition == "non-stationary"),
            own=method.numbers_of(self),
            choices={f: choice_index(getattr(self, f), CHOICES[f]) for f in traced},
        )

    @property
    def static(self) -> RunStatic:
        """The shape-setting fields the method's program depends on: the key of one compilation
        (the traced choices as ``choices.TRACED``)."""
        return RunStatic(**{f: TRACED if f in TRACED_CHOICES else getattr(self, f) for f in SHARED_STATIC_FIELDS},
                         own=self.method_object.static_of(self))

    def used_fields(self) -> Tuple[str, ...]:
        """The fields this config's run depends on: the shared ones and its method's own."""
        own = self.method_object.fields()
        return tuple(f for f in FIELDS if f in SHARED_FIELDS or f in own)


FIELDS = tuple(f.name for f in dataclasses.fields(IMMORLConfig))

PRESETS: Dict[str, Dict[str, object]] = {
    "default": {},
    "paper": {"predictor_lr": 0.09, "episodes_per_proposal": 100, "warmup_proposals": 5,
              "robustness_returns": "raw"},
    "paper-budget": {"predictor_lr": 0.09, "episodes_per_proposal": 100, "warmup_proposals": 200,
                     "warmup_budget": "outside", "robustness_returns": "raw", "ols_remainder": "refine"},
    # A tenth of every budget, for a smoke run of the whole paper (``immorl-jax reproduce
    # --quick``): the run time then all but vanishes beside compilation (~12 s per program).
    "quick": {
        "n_episodes": 250, "episodes_per_proposal": 5, "warmup_proposals": 10,
        "predictor_fit_steps": 100, "predictor_steps_per_sample": 5,
        "explorer_updates_per_proposal": 4, "episodes_per_weight": 25,
        "test_episodes_per_preference": 25, "eval_episodes": 5,
    },
}

# The allowed values of every name-valued field but ``method`` (the CLI's choices); the
# methods are the registry's (``immorl_jax.methods.names()``), so an outside one counts too.
CHOICES: Dict[str, Tuple[str, ...]] = {
    "layout": LAYOUTS, "q_kind": Q_KINDS, "q_init": Q_INITS,
    "robustness": ROBUSTNESS_METRICS, "predictor_loss": LOSSES,
    "intrinsic_samples": INTRINSIC_SAMPLES, "condition": CONDITIONS,
    "robustness_returns": RETURN_SCALES, "test_preference_draw": TEST_PREFERENCE_DRAWS,
    "warmup_budget": WARMUP_BUDGETS, "ols_remainder": OLS_REMAINDERS,
}

# One line per field: the CLI's help text (``immorl-jax run --help``).
FIELD_HELP: Dict[str, str] = {
    "method": "a registered method (immorl_jax.methods.names())",
    "n_episodes": "training episodes per run (paper 5.1.1: 2500)",
    "episodes_per_proposal": "S-QL episodes per proposed preference (paper: at most 100)",
    "warmup_proposals": "uniform proposals before the reward predictor is fitted",
    "warmup_budget": "the warm-up's episodes count inside the n_episodes budget, or come outside it, before training",
    "layout": "canonical map for every run, or a random layout per run (SPEC 2)",
    "alpha": "S-QL learning rate, in [0, 1]",
    "epsilon": "S-QL exploration rate, in [0, 1]",
    "gamma": "S-QL discount, in [0, 1]",
    "q_kind": "Q-table kind: scalar (w . r learned directly) or vector (one value per objective)",
    "q_init": "a fresh Q-table's entries: zeros, or optimistic (the best return the bounds allow)",
    "robustness": "the region bank's robustness metric (Eq. 4: mean/std; ablations mean-std, mean)",
    "robustness_returns": "beta on returns scaled to [0, 1] by the preference's bounds, or raw (literal Eq. 4)",
    "bootstrap": "start S-QL from the region bank's policy (Algorithm 2), or always from a fresh table",
    "fuzzy_sets": "(a, b, c) corners of the low, medium, high fuzzy sets (Table 1)",
    "predictor_lr": "reward predictor learning rate, in (0, 1] (paper: 0.09)",
    "predictor_dropout": "reward predictor dropout, in [0, 1)",
    "predictor_loss": "reward predictor loss: bce or mse",
    "predictor_fit_steps": "full-batch Adam steps fitting the predictor at the end of the warm-up",
    "predictor_steps_per_sample": "full-batch Adam steps after each new sample",
    "intrinsic_samples": "Eq. 11's accuracy gain on the region's earlier samples, or on all of them",
    "tau": "DDPG target-network soft-update rate, in (0, 1]",
    "explorer_gamma": "DDPG discount, in [0, 1]",
    "actor_lr": "DDPG actor learning rate, in (0, 1]",
    "critic_lr": "DDPG critic learning rate, in (0, 1]",
    "ou_theta": "Ornstein-Uhlenbeck noise mean reversion, in [0, 1]",
    "ou_sigma": "Ornstein-Uhlenbeck noise scale, >= 0",
    "explorer_hidden": "DDPG hidden layer widths",
    "explorer_updates_per_proposal": "DDPG updates after each proposal",
    "explorer_batch_size": "DDPG replay batch size",
    "condition": "stationary, or non-stationary (objects move during training and test)",
    "relocate_every": "episodes between moves in the non-stationary condition",
    "relocate_fraction": "share of the objects that move, in (0, 1] (rounded up)",
    "test_preferences": "uniform test preferences per run, the same for every method",
    "test_episodes_per_preference": "test episodes held at each test preference",
    "test_preference_draw": "one fixed set of test preferences for every run, or a set per run",
    "test_preference_seed": "the key the fixed set of test preferences is drawn from",
    "eval_episodes": "greedy rollouts measuring a policy's value (zero-shot score; OLS's and TLO's sets)",
    "episodes_per_weight": "OLS: S-QL episodes per popped corner weight",
    "coverage_set_size": "OLS: capacity of the coverage set (>= objectives)",
    "ols_epsilon": "OLS: a policy joins the set if it improves its weight's value by more, >= 0",
    "ols_warm_start": "OLS: S-QL at a corner starts from the set's best policy instead of a fresh table",
    "ols_remainder": "OLS: once its queue empties, stop (the rest of the budget unused) or refine the set's corners",
    "tlo_preferences": "TLO: uniform preferences sharing the training budget",
}


def choices() -> Dict[str, Tuple[str, ...]]:
    """The allowed values of every name-valued field, the methods (the registry's) included."""
    return {"method": method_registry.names(), **CHOICES}


def traced_fields() -> Tuple[str, ...]:
    """The config fields that are traced for the method that reads them: the shared numbers and
    choices, every registered method's ``Numbers`` and ``traced_choices`` (a sweep over one is
    one program)."""
    own = {f.name for m in method_registry.all_methods() for f in dataclasses.fields(m.Numbers)}
    own |= {f for m in method_registry.all_methods() for f in m.traced_choices}
    return SHARED_NUMBER_FIELDS + TRACED_CHOICES + tuple(f for f in FIELDS if f in own)


def preset(name: str = "default", **overrides) -> IMMORLConfig:
    """The named preset with ``overrides`` (config field names) applied."""
    validation.check_choice("preset", name, tuple(PRESETS))
    validation.check_known_keys("config field", overrides, FIELDS)
    return IMMORLConfig(**{**PRESETS[name], **overrides})
