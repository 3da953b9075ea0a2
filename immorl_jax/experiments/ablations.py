"""Named ablations of the paper's choices, each a sweep of one config field (``immorl-jax
ablate NAME``).

An ablation is a list of ``Job``s that differ in one field. Where the field is a traced number
(alpha, epsilon, gamma, the DDPG rates, tau, the OU noise) every variant has the same program,
so ``jobs.run`` runs the whole sweep, K values x seeds, as one compiled call. Where it sets
shapes or code paths (the robustness metric, the explorer, bootstrapping, episodes per
proposal, the fuzzy sets, ...), each variant compiles its own program.

Each variant is scored as Experiment 2 scores a run (the test phase's sum of medians,
hypervolume and expected utility) and, for IM-MORL / RM-MORL, by Experiment 1's prediction
error.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, List, Tuple

from immorl_jax import methods as registry
from immorl_jax import validation
from immorl_jax.envs import DEFAULT as DEFAULT_ENV
from immorl_jax.experiments.config import IMMORLConfig, allowed, default, methods_reading, preset, traced_fields
from immorl_jax.experiments.jobs import Job

FUZZY_SETS = {  # "fuzzy-sets" variants, (a, b, c) of the low, medium, high sets
    "table-1": default("fuzzy_sets"),  # the paper's (Table 1), the method's default
    "narrow": ((0.0, 0.18, 0.30), (0.33, 0.45, 0.57), (0.60, 0.75, 1.0)),  # gaps between sets
    "wide": ((0.0, 0.10, 0.45), (0.20, 0.45, 0.70), (0.45, 0.80, 1.0)),  # more overlap
}


@dataclasses.dataclass(frozen=True)
class Ablation:
    """One field swept over ``values``; ``variant(base, value)`` builds that variant's config (SPEC's
    opening: an ablation is a changed field, not a code edit)."""

    field: str
    values: Tuple
    doc: str
    variant: Callable[[IMMORLConfig, object], IMMORLConfig] = None

    @property
    def traced(self) -> bool:
        """True when every variant shares one compiled program (a traced field, SPEC 1)."""
        return self.field in traced_fields()

    def config(self, base: IMMORLConfig, value) -> IMMORLConfig:
        if self.variant is not None:
            return self.variant(base, value)
        return base.replace(**{self.field: value})


def _episodes_per_proposal(base: IMMORLConfig, value: int) -> IMMORLConfig:
    # The warm-up keeps its share of the training episodes, so only the proposal length changes.
    warm_episodes = base.warmup_proposals * base.episodes_per_proposal
    return base.replace(episodes_per_proposal=value, warmup_proposals=max(1, warm_episodes // value))


def with_bank_start(config: IMMORLConfig, value: str) -> IMMORLConfig:
    """``config`` starting its test preferences by ``value`` (IM-MORL's ``bank_start``), with
    the vector tables GPI over the bank combines: set for either value, so that a comparison of
    the two differs in the start alone (the ``bank-start`` ablation; the robustness study's
    ``bank_start`` decision)."""
    return config.replace(q_kind="vector", bank_start=value)


ABLATIONS: Dict[str, Ablation] = {
    "robustness": Ablation("robustness", allowed("robustness"), "the region bank's robustness metric (Eq. 4)"),
    # IM-MORL and RM-MORL: the methods with a reward predictor, whose explorers differ.
    "explorer": Ablation("method", registry.predicting(),
                         "the preference explorer: intrinsic (DDPG) or random"),
    "bootstrap": Ablation("bootstrap", (True, False), "RFPB bootstrapping of S-QL on or off (Algorithm 2)"),
    "bank-start": Ablation("bank_start", ("region", "gpi"),
                           "a test preference starts from its region's policy (Algorithm 2) or from GPI over the "
                           "bank (both with vector tables)", with_bank_start),
    "episodes-per-proposal": Ablation(
        "episodes_per_proposal", (5, 25, 50, 100),
        "S-QL episodes per proposed preference (the warm-up keeps its share of the budget)",
        _episodes_per_proposal,
    ),
    "fuzzy-sets": Ablation(
        "fuzzy_sets", tuple(FUZZY_SETS), "the low / medium / high fuzzy sets (Table 1 and two others)",
        lambda base, name: base.replace(fuzzy_sets=FUZZY_SETS[name]),
    ),
    "intrinsic-samples": Ablation("intrinsic_samples", ("earlier", "all"), "Eq. 11's accuracy gain measured on earlier or all samples"),
    "q-init": Ablation("q_init", ("zeros", "optimistic"), "a fresh Q-table's entries (the peers': peer-q-init)"),
    "peer-q-init": Ablation("mpmoql_q_init", ("zeros", "optimistic"),
                            "MPMOQL-OLS's and GPI-LS's fresh vector tables (--method gpi-ls or mpmoql-ols)"),
    "robustness-returns": Ablation("robustness_returns", ("scaled", "raw"),
                                   "beta on returns scaled by the preference's bounds, or raw (the literal Eq. 4)"),
    "layout": Ablation("layout", ("random", "canonical"), "a random layout per run, or the canonical map"),
    "test-preferences": Ablation("test_preference_draw", ("fixed", "per-run"),
                                 "one fixed set of test preferences, or a set per run"),
    "warmup-budget": Ablation("warmup_budget", ("inside", "outside"),
                              "the warm-up inside the n_episodes budget, or before it (section 4.2)"),
    "ols-remainder": Ablation("ols_remainder", ("stop", "refine"),
                              "OLS's budget once its queue empties: unused, or refining its corners (--method ols)"),
    # Traced numbers: one compiled program per sweep.
    "alpha": Ablation("alpha", (0.05, 0.1, 0.2, 0.5), "S-QL learning rate"),
    "epsilon": Ablation("epsilon", (0.05, 0.1, 0.2, 0.3), "S-QL exploration rate"),
    "gamma": Ablation("gamma", (0.9, 0.95, 0.99, 1.0), "S-QL discount"),
    "actor-lr": Ablation("actor_lr", (1e-5, 1e-4, 1e-3), "DDPG actor learning rate"),
    "critic-lr": Ablation("critic_lr", (1e-4, 1e-3, 1e-2), "DDPG critic learning rate"),
    "tau": Ablation("tau", (0.001, 0.01, 0.1), "DDPG target soft-update rate"),
    "ou-sigma": Ablation("ou_sigma", (0.05, 0.2, 0.5), "Ornstein-Uhlenbeck noise scale"),
    "predictor-lr": Ablation("predictor_lr", (1e-3, 1e-2, 0.09), "reward predictor learning rate (paper: 0.09)"),
}


def ablation_jobs(
    name: str,
    *,
    env: str = DEFAULT_ENV,
    quick: bool = False,
    seeds: int = 15,
    key: int = 0,
    method: str = registry.DEFAULT,
    condition: str = "stationary",
    **overrides,
) -> List[Job]:
    """The jobs of ablation ``name`` (a key of ``ABLATIONS``): one per value that fits the budget.

    ``method`` and ``condition`` fix the run the ablation varies (the ``explorer`` ablation
    varies the method itself); ``overrides`` are config fields on top of the preset. Values
    that the budget cannot hold (episodes per proposal that do not divide ``n_episodes``, or
    leave no proposal after the warm-up) are left out.
    """
    validation.check_choice("ablation", name, tuple(ABLATIONS))
    ab = ABLATIONS[name]
    readers = methods_reading(ab.field)
    if readers and method not in readers:
        # a sweep of a field the method never reads would run the same program twice
        raise ValueError(f"ablation {name!r} varies {ab.field}, a setting of method {' / '.join(readers)}, "
                         f"not of method={method!r}: pass method= (--method) one of {', '.join(readers)}")
    base = preset("quick" if quick else "default", method=method, condition=condition, **overrides)
    jobs = []
    for value in ab.values:
        try:
            cfg = ab.config(base, value)
        except ValueError:
            if ab.field != "episodes_per_proposal":
                raise
            continue  # this proposal length does not fit the budget
        label = f"{ab.field}={value}"
        jobs.append(Job(env, cfg, seeds=seeds, key=key, label=label))
    return jobs
