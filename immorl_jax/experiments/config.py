"""The run config and its presets (paper sections 4-5.1; SPEC sections 3-7): IM-MORL / RM-MORL
training, the OLS and TLO baselines, Experiment 2's test protocol and its two conditions.

``IMMORLConfig`` is a frozen dataclass of every setting a run has; an ablation is a changed
field (``config.replace(warmup_proposals=40)``), never a code edit. Its fields split in two:
the sizes that set shapes and loop lengths (``static``: episodes, proposals, steps, widths,
names) are compile-time constants, the numbers (``numbers``: learning rates, epsilon, gamma,
tau, noise) are traced, so a sweep over them ``vmap``s without recompiling.

Presets: ``"default"`` (SPEC's choices), ``"quick"`` (a tenth of every budget) and ``"paper"`` (the paper's literal values where they
differ and fit a 2,500-episode budget: predictor learning rate 0.09, 100 episodes per proposal).
The paper's 200-sample warm-up cannot fit its own budget (200 proposals x up to 100 episodes >
2,500 episodes), so the ``paper`` preset keeps the warm-up at a fifth of its 25 proposals.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Tuple

import numpy as np
from flax import struct

from immorl_jax import validation
from immorl_jax.rfpb.bank import ROBUSTNESS_METRICS
from immorl_jax.rfpb.membership import TABLE_1, FuzzySets
from immorl_jax.explorers.predictor import LOSSES
from immorl_jax.learners.sql import Q_INITS, Q_KINDS

METHODS = ("im-morl", "rm-morl", "ols", "tlo")
LAYOUTS = ("canonical", "random")
CONDITIONS = ("stationary", "non-stationary")
INTRINSIC_SAMPLES = ("earlier", "all")


@struct.dataclass
class Numbers:
    """The traced part of a config: float32 scalars (or stacked arrays for a vmapped sweep)."""

    alpha: float
    epsilon: float
    gamma: float
    predictor_lr: float
    predictor_dropout: float
    tau: float
    explorer_gamma: float
    actor_lr: float
    critic_lr: float
    ou_theta: float
    ou_sigma: float
    ols_epsilon: float
    nonstationary: float  # 1.0 for condition="non-stationary", else 0.0: one program serves both


# The config fields that are traced numbers (``nonstationary`` is derived from ``condition``).
NUMBER_FIELDS = tuple(f.name for f in dataclasses.fields(Numbers) if f.name != "nonstationary")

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


@dataclasses.dataclass(frozen=True)
class IMMORLConfig:
    """Everything one run needs, defaults from SPEC 3-7: the IM-MORL / RM-MORL training run,
    the OLS and TLO baselines, and Experiment 2's test protocol and condition."""

    # "im-morl" (DDPG explorer), "rm-morl" (uniform proposals), or the baselines "ols", "tlo"
    method: str = "im-morl"
    # Budgets (paper 5.1.1: 2,500 episodes per run)
    n_episodes: int = 2500
    episodes_per_proposal: int = 25  # S-QL episodes per proposed preference (paper: "max 100")
    warmup_proposals: int = 20  # uniform proposals before the predictor is fitted (paper: 200)
    layout: str = "canonical"  # "canonical" map for every run, or "random" per run (SPEC 2)
    # S-QL (Algorithm 1, SPEC 3)
    alpha: float = 0.1
    epsilon: float = 0.1
    gamma: float = 0.99
    q_kind: str = "scalar"
    q_init: str = "zeros"  # a fresh table's entries: "zeros" or "optimistic" (sql.initial_q)
    # RFPB (Algorithm 2, Eq. 4)
    robustness: str = "mean/std"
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
    eval_episodes: int = 10  # greedy rollouts measuring a coverage-set policy's vector value
    # OLS (Roijers et al. 2014; SPEC 6)
    episodes_per_weight: int = 250  # S-QL episodes per popped corner weight
    coverage_set_size: int = 10  # the fixed capacity of the coverage set (>= objectives)
    ols_epsilon: float = 0.01  # a policy joins the set if it improves its weight's value by more
    # S-QL at a corner starts from a fresh table (Roijers et al. 2014), or (True) from the
    # set's best policy there: reuse of a scalar table that was learned for another weight
    ols_warm_start: bool = False
    # TLO (Gabor et al. 1998; SPEC 6)
    tlo_preferences: int = 10  # uniform preferences sharing the training budget

    def __post_init__(self):
        for name, allowed in CHOICES.items():  # the same table gives the CLI its choices
            validation.check_choice(name, getattr(self, name), allowed)
        for name in ("n_episodes", "episodes_per_proposal", "warmup_proposals", "predictor_fit_steps",
                     "predictor_steps_per_sample", "explorer_updates_per_proposal", "explorer_batch_size",
                     "relocate_every", "test_preferences", "test_episodes_per_preference",
                     "eval_episodes", "episodes_per_weight", "coverage_set_size", "tlo_preferences"):
            validation.check_positive_int(name, getattr(self, name))
        for name in ("ols_warm_start", "bootstrap"):
            validation.check_bool(name, getattr(self, name))
        try:  # a < b < c per set; stored as a tuple of float tuples so the config stays hashable
            object.__setattr__(self, "fuzzy_sets", FuzzySets(self.fuzzy_sets).abc)
        except ValueError as err:
            raise ValueError(str(err).replace("sets.abc", "fuzzy_sets")) from None
        except TypeError:
            raise ValueError(
                f"fuzzy_sets must be 3 rows (low, medium, high) of (a, b, c) numbers, got {self.fuzzy_sets!r}"
            ) from None
        if self.n_episodes % self.episodes_per_proposal:
            raise ValueError(
                f"n_episodes ({self.n_episodes}) must be a multiple of episodes_per_proposal "
                f"({self.episodes_per_proposal})"
            )
        # Only the method that splits its budget this way is checked, so that a short IM-MORL
        # run is not refused for an OLS setting it does not use.
        split = {"ols": "episodes_per_weight", "tlo": "tlo_preferences"}.get(self.method)
        if split and self.n_episodes % getattr(self, split):
            raise ValueError(
                f"n_episodes ({self.n_episodes}) must be a multiple of {split} "
                f"({getattr(self, split)}) for method={self.method!r}, so the training budget splits evenly"
            )
        if self.warmup_proposals >= self.n_proposals:
            raise ValueError(
                f"warmup_proposals ({self.warmup_proposals}) must be smaller than the run's "
                f"{self.n_proposals} proposals (n_episodes / episodes_per_proposal), so that "
                "some proposals come after the warm-up"
            )
        for name, (low, high, low_open, high_open) in NUMBER_RANGES.items():
            validation.check_number(name, getattr(self, name), low=low, high=high,
                                    low_open=low_open, high_open=high_open, scalar=True)
        hidden = self.explorer_hidden
        if not isinstance(hidden, tuple) or not hidden or not all(
            isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1 for h in hidden
        ):
            raise ValueError(f"explorer_hidden must be a non-empty tuple of positive ints, got {hidden!r}")

    @property
    def n_proposals(self) -> int:
        return self.n_episodes // self.episodes_per_proposal

    def replace(self, **changes) -> "IMMORLConfig":
        """A copy with ``changes`` applied; unknown field names are refused."""
        validation.check_known_keys("config field", changes, FIELDS)
        return dataclasses.replace(self, **changes)

    @property
    def numbers(self) -> Numbers:
        """The traced fields, as float32-ready Python floats."""
        return Numbers(
            **{f: float(getattr(self, f)) for f in NUMBER_FIELDS},
            nonstationary=float(self.condition == "non-stationary"),
        )

    @property
    def static(self) -> "_Static":
        """The shape-setting fields only: the hashable key of one compilation."""
        return _Static(**{name: getattr(self, name) for name in STATIC_FIELDS})


# Every field that is neither a traced number, nor the condition (traced as
# ``Numbers.nonstationary``), nor the layout (part of the env, and so of the env's hash) sets
# shapes or code paths. Derived, so a new field cannot be forgotten.
STATIC_FIELDS = tuple(
    f.name for f in dataclasses.fields(IMMORLConfig)
    if f.name not in NUMBER_FIELDS + ("layout", "condition")
)
_Static = dataclasses.make_dataclass(
    "_Static",
    [(f.name, f.type) for f in dataclasses.fields(IMMORLConfig) if f.name in STATIC_FIELDS],
    frozen=True,
    namespace={
        "__doc__": "The shape-setting part of an ``IMMORLConfig`` (hashable; a ``jit`` static argument).",
        "n_proposals": property(lambda self: self.n_episodes // self.episodes_per_proposal),
    },
)
_Static.__module__ = __name__


FIELDS = tuple(f.name for f in dataclasses.fields(IMMORLConfig))

PRESETS: Dict[str, Dict[str, object]] = {
    "default": {},
    "paper": {"predictor_lr": 0.09, "episodes_per_proposal": 100, "warmup_proposals": 5},
    # A tenth of every budget, for a smoke run of the whole paper (``immorl-jax reproduce
    # --quick``): the run time then all but vanishes beside compilation (~12 s per program).
    "quick": {
        "n_episodes": 250, "episodes_per_proposal": 5, "warmup_proposals": 10,
        "predictor_fit_steps": 100, "predictor_steps_per_sample": 5,
        "explorer_updates_per_proposal": 4, "episodes_per_weight": 25,
        "test_episodes_per_preference": 25, "eval_episodes": 5,
    },
}

# The allowed values of every name-valued field (the CLI's choices).
CHOICES: Dict[str, Tuple[str, ...]] = {
    "method": METHODS, "layout": LAYOUTS, "q_kind": Q_KINDS, "q_init": Q_INITS,
    "robustness": ROBUSTNESS_METRICS, "predictor_loss": LOSSES,
    "intrinsic_samples": INTRINSIC_SAMPLES, "condition": CONDITIONS,
}

# One line per field: the CLI's help text (``immorl-jax run --help``).
FIELD_HELP: Dict[str, str] = {
    "method": "im-morl (DDPG explorer), rm-morl (uniform proposals), or the baselines ols, tlo",
    "n_episodes": "training episodes per run (paper 5.1.1: 2500)",
    "episodes_per_proposal": "S-QL episodes per proposed preference (paper: at most 100)",
    "warmup_proposals": "uniform proposals before the reward predictor is fitted",
    "layout": "canonical map for every run, or a random layout per run (SPEC 2)",
    "alpha": "S-QL learning rate, in [0, 1]",
    "epsilon": "S-QL exploration rate, in [0, 1]",
    "gamma": "S-QL discount, in [0, 1]",
    "q_kind": "Q-table kind: scalar (w . r learned directly) or vector (one value per objective)",
    "q_init": "a fresh Q-table's entries: zeros, or optimistic (the best return the bounds allow)",
    "robustness": "the region bank's robustness metric (Eq. 4: mean/std; ablations mean-std, mean)",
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
    "eval_episodes": "greedy rollouts measuring a coverage-set policy's vector value",
    "episodes_per_weight": "OLS: S-QL episodes per popped corner weight",
    "coverage_set_size": "OLS: capacity of the coverage set (>= objectives)",
    "ols_epsilon": "OLS: a policy joins the set if it improves its weight's value by more, >= 0",
    "ols_warm_start": "OLS: S-QL at a corner starts from the set's best policy instead of a fresh table",
    "tlo_preferences": "TLO: uniform preferences sharing the training budget",
}


def preset(name: str = "default", **overrides) -> IMMORLConfig:
    """The named preset with ``overrides`` (config field names) applied."""
    validation.check_choice("preset", name, tuple(PRESETS))
    validation.check_known_keys("config field", overrides, FIELDS)
    return IMMORLConfig(**{**PRESETS[name], **overrides})
