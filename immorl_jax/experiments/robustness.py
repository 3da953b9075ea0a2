"""The robustness study (``immorl-jax robustness``): every claim of the paper
(``experiments.claims``) judged by SPEC 7's paired verdicts ("better", "worse", "equivalent",
"inconclusive"), in every env, under each setting of the
decisions the paper leaves open, varied one at a time from two bases: our defaults
(``preset("default")``) and the paper's literal budget (``preset("paper-budget")``).

A claim that fails in every setting fails because of the method, not because of one of our
choices; one that holds only under some settings says which choice it hangs on.

A *setting* is a base with at most one decision changed (``DECISIONS``). Its jobs are the
paper's grid (every env, method and condition, null included as the untrained reference row), built as
``reproduce`` builds them; settings that leave a method's config unchanged share its run (one
file: a change of ``predictor_lr`` does not rerun OLS), and settings that differ only in traced
numbers (epsilon, the predictor's learning rate) share one compiled program
(``jobs.run``). The study is saved as it goes and resumes like ``reproduce``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

from immorl_jax import methods as registry
from immorl_jax import validation
from immorl_jax.experiments import claims as claims_mod
from immorl_jax.experiments.ablations import with_bank_start
from immorl_jax.experiments.config import CONDITIONS, PRESETS, IMMORLConfig, allowed, preset
from immorl_jax.experiments.jobs import Job
from immorl_jax.experiments.reproduce import grid_jobs
from immorl_jax.metrics import VERDICTS

STUDY = "robustness"  # its name in a results folder's manifest
SUMMARY = "robustness.json"  # the verdicts as data, written beside the report
BASES = ("default", "paper-budget")
# --quick: a tenth of every budget (the "quick" preset); the paper-budget base then keeps its
# choices with a tenth of its budget: 20 warm-up proposals of 10 episodes, before 250 episodes.
QUICK_PAPER_BUDGET = {**{k: v for k, v in PRESETS["paper-budget"].items() if k not in ("episodes_per_proposal", "warmup_proposals")},
                      "episodes_per_proposal": 10, "warmup_proposals": 20}
# the warm-up inside the budget takes at most this share of the proposals (default: 20 of 100;
# the paper preset's 5 of 25)
INSIDE_WARMUP_SHARE = 5


@dataclasses.dataclass(frozen=True)
class Decision:
    """One decision the paper leaves open (most are fixed in SPEC 2-7): a config field and the values
    the study tries."""

    field: str
    values: tuple
    doc: str
    quick_values: tuple | None = None  # where --quick's budgets need others

    def tried(self, quick: bool) -> tuple:
        return self.quick_values if quick and self.quick_values is not None else self.values


DECISIONS: tuple[Decision, ...] = (
    Decision("q_init", ("zeros", "optimistic"), "a fresh Q-table's entries (SPEC 3)"),
    Decision("layout", ("canonical", "random"), "one map for every run, or a random layout per run (SPEC 2)"),
    Decision("warmup_budget", ("inside", "outside"), "the warm-up inside the 2,500 episodes, or before them (section 4.2)"),
    Decision("episodes_per_proposal", (25, 100), "S-QL episodes per proposal (section 4.2: at most 100)", (5, 10)),
    Decision("robustness_returns", ("scaled", "raw"), "Eq. 4 on scaled returns, or on the raw ones (literal)"),
    Decision("test_preference_draw", ("fixed", "per-run"), "one set of test preferences, or a set per run (SPEC 7)"),
    Decision("epsilon", (0.05, 0.1, 0.2), "S-QL's exploration rate (unpublished)"),
    Decision("predictor_lr", (1e-3, 0.09), "the reward predictor's learning rate (Table 2: 0.09)"),
    Decision("ols_remainder", ("stop", "refine"), "OLS's budget once its queue empties: unused, or refining its corners"),
    Decision("q_kind", ("scalar", "vector"),
             "how a table is carried to a new weight: its old weight's scalar values, or vector values scalarized at the new one (SPEC 3)"),
    # the values from TLO's own setting (its module owns their names)
    Decision("tlo_test_rule", allowed("tlo_test_rule"), "TLO's action rule at a test preference: w . Q, or its own order (SPEC 6)"),
    Decision("bank_start", allowed("bank_start"),
             "a test preference starts from its fuzzy region's policy (Algorithm 2), or from GPI over the bank "
             "(vector tables, as q_kind=vector's setting)"),
)
FIELDS = tuple(d.field for d in DECISIONS)


@dataclasses.dataclass(frozen=True)
class Setting:
    """A base with at most one decision changed; ``name`` labels its jobs."""

    base: str
    field: str | None = None
    value: object = None

    @property
    def name(self) -> str:
        return self.base if self.field is None else f"{self.base}: {self.field}={self.value}"


def base_config(base: str, quick: bool, **fields) -> IMMORLConfig:
    """The base's config (``"default"`` or ``"paper-budget"``; with ``quick`` a tenth of its
    budget) with ``fields`` applied."""
    validation.check_choice("base", base, BASES)
    if not quick:
        return preset(base, **fields)
    return preset("quick", **{**(QUICK_PAPER_BUDGET if base == "paper-budget" else {}), **fields})


def vary(config: IMMORLConfig, field: str, value) -> IMMORLConfig:
    """``config`` with one decision changed, keeping the run's other budget choices coherent:
    fewer or more episodes per proposal keep the warm-up's share of the budget when it is inside
    it (its count when outside); a warm-up moved inside takes at most a fifth of the proposals
    (``paper-budget``'s 200 become the ``paper`` preset's 5 of 25); GPI at the bank brings the
    vector tables it needs."""
    validation.check_choice("decision", field, FIELDS)
    if field == "episodes_per_proposal" and config.warmup_budget == "inside":
        warm = max(1, config.warmup_proposals * config.episodes_per_proposal // value)
        return config.replace(episodes_per_proposal=value, warmup_proposals=warm)
    if field == "bank_start":
        # GPI combines vector values: the setting is q_kind=vector's with GPI at the bank, so
        # the methods without a bank share that setting's runs
        return with_bank_start(config, value)
    if field == "warmup_budget" and value == "inside":
        n_props = config.n_episodes // config.episodes_per_proposal
        warm = max(1, min(config.warmup_proposals, n_props // INSIDE_WARMUP_SHARE))
        return config.replace(warmup_budget="inside", warmup_proposals=warm)
    return config.replace(**{field: value})


def settings(quick: bool = False, bases: Sequence[str] = BASES,
             decisions: Sequence[str] = FIELDS) -> list[Setting]:
    """Every base, then each of its variants: every tried value of every decision but the
    base's own."""
    out = []
    for base in bases:
        cfg = base_config(base, quick)
        out.append(Setting(base))
        for d in DECISIONS:
            if d.field in decisions:
                out += [Setting(base, d.field, v) for v in d.tried(quick) if v != getattr(cfg, d.field)]
    return out


def setting_config(s: Setting, quick: bool, method: str, condition: str, **overrides) -> IMMORLConfig:
    cfg = base_config(s.base, quick, method=method, condition=condition, **overrides)
    return cfg if s.field is None else vary(cfg, s.field, s.value)


def default_methods() -> tuple:
    """The study's methods when none are named: every registered method but those of role
    ``PEER`` (GPI-LS, MPMOQL-OLS). The study asks whether the paper's claims survive its open
    decisions; no claim reads a peer's runs, which would add programs to every setting."""
    return tuple(m.name for m in registry.all_methods() if m.role != registry.PEER)


def study_jobs(
    *,
    quick: bool = False,
    seeds: int = 15,
    key: int = 0,
    envs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    conditions: Sequence[str] = CONDITIONS,
    bases: Sequence[str] = BASES,
    decisions: Sequence[str] = FIELDS,
    **overrides,
) -> list[Job]:
    """The study's jobs: for every setting, the paper's grid (``envs`` x ``methods`` x
    ``conditions``; None: every registered env, and every registered method but today's peers,
    ``default_methods``), each labelled with its setting's name. Jobs of the same run (same
    hash) appear once per setting and run once."""
    for field, names, allowed in (("base", bases, BASES), ("decision", decisions, FIELDS)):
        if isinstance(names, str) or not names:
            raise ValueError(f"{field}s must be a non-empty list, got {names!r}")
        for n in names:
            validation.check_choice(field, n, allowed)
    for f in overrides:
        if f in FIELDS or f in ("method", "condition"):
            raise ValueError(f"{f} is what the study varies, not an override (choose decisions=[...] / --decisions)")
    methods = default_methods() if methods is None else methods
    out = []
    for s in settings(quick, bases, decisions):
        out += grid_jobs(lambda m, c, s=s: setting_config(s, quick, m, c, **overrides), envs=envs, methods=methods,
                         conditions=conditions, seeds=seeds, key=key, label=s.name)
    return out


# ------------------------------------------------------------------------------ the verdicts
def by_setting(results: Sequence[dict]) -> dict[str, dict[tuple[str, str, str], dict]]:
    """Results (each ``label`` a setting's name) as ``{setting: {(env, method, condition): result}}``,
    in first-seen order."""
    out: dict[str, dict[tuple[str, str, str], dict]] = {}
    for r in results:
        out.setdefault(r["label"], {})[(r["env"], r["method"], r["condition"])] = r
    return out


def judge_all(results: Sequence[dict], envs: Sequence[str] | None = None
              ) -> dict[str, dict[str, dict[str, claims_mod.Judgement | None]]]:
    """``{claim: {setting: {env: Judgement or None}}}`` for every claim of ``claims.CLAIMS``, judged by
    SPEC 7's paired verdicts."""
    grouped = by_setting(results)
    envs = list(envs or dict.fromkeys(r["env"] for r in results))
    return {c.name: {s: {e: claims_mod.judge(c, runs, e) for e in envs} for s, runs in grouped.items()}
            for c in claims_mod.CLAIMS}


def _where(names: list[str]) -> str:
    return ", ".join(f"`{n}`" for n in names)


def verdict(claim_judged: Mapping[str, Mapping[str, claims_mod.Judgement | None]]) -> str:
    """One sentence per env on where a claim holds across the settings
    (``judge_all(...)[claim]``): "holds in every setting", "fails in every setting", or "holds
    only under ..." / "fails only under ..." (whichever list is shorter), with how many
    settings gave each of SPEC 7's verdict words (``metrics.VERDICTS``)."""
    envs = list(dict.fromkeys(e for per_env in claim_judged.values() for e in per_env))
    parts = []
    for env in envs:
        judged = {s: per_env[env] for s, per_env in claim_judged.items() if per_env.get(env) is not None}
        held = [s for s, j in judged.items() if j.holds]
        failed = [s for s, j in judged.items() if not j.holds]
        words = [j.verdict for j in judged.values()]
        tally = ", ".join(f"{w} {words.count(w)}" for w in VERDICTS if w in words)
        if not held and not failed:
            parts.append(f"{env.upper()}: not testable (runs or values missing)")
        elif not failed:
            parts.append(f"{env.upper()}: holds in every setting ({len(held)}: {tally})")
        elif not held:
            parts.append(f"{env.upper()}: fails in every setting ({len(failed)}: {tally})")
        elif len(held) <= len(failed):
            parts.append(f"{env.upper()}: holds only under {_where(held)} ({len(held)} of {len(judged)}: {tally})")
        else:
            parts.append(f"{env.upper()}: fails only under {_where(failed)} ({len(failed)} of {len(judged)}: {tally})")
    return "; ".join(parts) + "."


def summary(results: Sequence[dict]) -> dict:
    """The study's verdicts as JSON-ready data: ``{"claims": [{name, table, condition, metric,
    against, direction, words, verdict (a sentence: ``verdict``), margin (in words), cells:
    [{setting, env, verdict, holds, against, margin, mean_difference, ci95, p_t, p_wilcoxon,
    n}]}]}``. A cell's ``verdict`` is its decisive comparison's word (``metrics.VERDICTS``;
    SPEC 7) and ``holds`` whether every comparison gave the claim's word; both None where the
    runs are missing."""
    judged = judge_all(results)
    out = []
    for c in claims_mod.CLAIMS:
        cells = []
        for s, per_env in judged[c.name].items():
            for env, j in per_env.items():
                cell = {"setting": s, "env": env, "verdict": None if j is None else j.verdict,
                        "holds": None if j is None else j.holds}
                if j is not None:
                    t = j.effect
                    cell.update(against=j.decisive, margin=j.margin, mean_difference=t["mean_difference"],
                                ci95=list(t["ci95"]), p_t=t["p_t"], p_wilcoxon=t["p_wilcoxon"], n=t["n"])
                cells.append(cell)
        out.append({**dataclasses.asdict(c), "verdict": verdict(judged[c.name]),
                    "margin": claims_mod.margin_words(c.metric), "cells": cells})
    return {"claims": out}
