"""The paper's two experiments as one list of jobs (paper section 5.1; SPEC 7-8).

Experiment 2 (Tables 5-8) is every registered method (OLS, TLO, IM-MORL, and RM-MORL and the
null method beside them: null is the reference the normalized scores are measured from; and any
method an outside package registers) on every registered env in both conditions; its stationary
IM-MORL and RM-MORL runs are also Experiment 1 (Table 4, Figure 10): the same config and the
same run keys as ``experiment1`` uses, so their training phase is the very run ``experiment1``
makes (tests/test_jobs.py checks the records are equal), and Experiment 1 compiles no program of
its own. Each (env, method) is one compiled call that serves both conditions (``jobs.run``).
"""

from __future__ import annotations

from typing import Callable, List, Optional, Sequence

from immorl_jax import envs as envs_mod
from immorl_jax import methods as registry
from immorl_jax import validation
from immorl_jax.experiments.config import CONDITIONS, IMMORLConfig, preset
from immorl_jax.experiments.jobs import Job


def default_envs() -> tuple:
    """The grid's envs when none are named: every registered env, in the paper's table order."""
    return envs_mod.names()


def default_methods() -> tuple:
    """The grid's methods when none are named: every registered method, in table order (the
    paper's, the reference row null that the scores need, and any outside method)."""
    return registry.names()


def paper_jobs(
    *,
    quick: bool = False,
    seeds: int = 15,
    key: int = 0,
    envs: Optional[Sequence[str]] = None,
    methods: Optional[Sequence[str]] = None,
    conditions: Sequence[str] = CONDITIONS,
    **overrides,
) -> List[Job]:
    """The jobs of Experiments 1 and 2 (paper section 5.1; SPEC 7): every (env, method, condition)
    asked for.

    Args:
        quick: the ``"quick"`` preset (a tenth of every budget) instead of ``"default"``.
        seeds, key: runs per configuration (paper: 15) and the master PRNG seed.
        envs, methods, conditions: the grid (default: every registered env and method, both
            conditions); any registered method or env may be named.
        **overrides: ``IMMORLConfig`` fields applied on top of the preset.
    """
    if "method" in overrides:
        raise ValueError("method is not an override of the paper's grid: choose the methods with methods=[...] (--methods)")
    name = "quick" if quick else "default"
    return grid_jobs(lambda m, c: preset(name, method=m, condition=c, **overrides),
                     envs=envs, methods=methods, conditions=conditions, seeds=seeds, key=key)


# The methods of the comparison at equal experience: every learning role (not the reference
# row null, nor an outside method of no role in the paper's claims) whose method takes a step budget.
EQUAL_STEPS_ROLES = (registry.PROPOSED, registry.CONTROL, registry.BASELINE, registry.PEER)
EQUAL_STEPS_LABEL = "equal steps"
# today's peers again with morl-baselines' kind of exploration: epsilon decayed linearly from 1
# over the budget, to the shared epsilon (0.1), so that the test phase, which acts at epsilon,
# is every method's
DECAYED_LABEL = "equal steps, epsilon 1->0.1"


def equal_steps_budget(env: str, quick: bool = False) -> Optional[int]:
    """The step budget of the comparison at equal experience on ``env``: its ``equal_steps``
    (IM-MORL's mean learning steps at the paper's budget), a tenth with ``quick`` (as the quick
    preset's every budget); None for an env without one."""
    n = envs_mod.spec(env).env_type.equal_steps
    return None if n is None else (n // 10 if quick else n)


def equal_steps_methods(methods: Optional[Sequence[str]] = None) -> tuple:
    """The methods of ``methods`` (default: every registered one) the comparison at equal
    experience runs: those of a learning role (``EQUAL_STEPS_ROLES``) that take a step budget."""
    names = registry.names() if methods is None else methods
    return tuple(m for m in names if registry.get(m).role in EQUAL_STEPS_ROLES and registry.get(m).takes_step_budget)


def equal_experience_jobs(
    *,
    quick: bool = False,
    seeds: int = 15,
    key: int = 0,
    envs: Optional[Sequence[str]] = None,
    methods: Optional[Sequence[str]] = None,
    **overrides,
) -> List[Job]:
    """The comparison at equal experience (SPEC 7's step budget): on every env asked for that has
    a budget (``equal_steps_budget``), in the stationary condition, every method of
    ``equal_steps_methods(methods)`` (IM-MORL, RM-MORL, OLS, TLO and today's peers) with that
    ``step_budget`` (label ``EQUAL_STEPS_LABEL``), each spending the whole of it (its
    ``whole_budget`` fields, which a config with a step budget takes: OLS's
    ``ols_remainder="refine"``, which ``overrides`` may change),
    and the peers again with epsilon decayed from 1 to the shared ``epsilon`` over it
    (``DECAYED_LABEL``; the test phase acts at ``epsilon`` for every method). The same run keys
    as the paper's grid: every method of run i meets the same layout and test preferences, so
    the comparison is paired.
    """
    if "method" in overrides or "step_budget" in overrides:
        raise ValueError("method and step_budget are not overrides of the equal-experience comparison: "
                         "it sets its own (the env's equal_steps)")
    name = "quick" if quick else "default"
    jobs = []
    for env in default_envs() if envs is None else envs:
        n = equal_steps_budget(env, quick)
        if n is None:
            continue
        for m in equal_steps_methods(methods):
            method = registry.get(m)
            cfg = preset(name, method=m, condition="stationary", step_budget=n, **overrides)
            jobs.append(Job(env, cfg, seeds=seeds, key=key, label=EQUAL_STEPS_LABEL))
            if method.role == registry.PEER:
                decayed = cfg.replace(initial_epsilon=1.0, epsilon_decay_steps=n)
                jobs.append(Job(env, decayed, seeds=seeds, key=key, label=DECAYED_LABEL))
    return jobs


def grid_jobs(config: Callable[[str, str], IMMORLConfig], *, envs: Optional[Sequence[str]] = None,
              methods: Optional[Sequence[str]] = None, conditions: Sequence[str] = CONDITIONS,
              seeds: int = 15, key: int = 0, label: str = "") -> List[Job]:
    """The jobs of the grid ``envs`` x ``methods`` x ``conditions`` (each list checked; None:
    every registered env or method), the config of each from ``config(method, condition)``:
    built per method, so only the checks of the methods asked for apply."""
    envs = default_envs() if envs is None else envs
    methods = default_methods() if methods is None else methods
    for field, names, allowed in (("env", envs, envs_mod.names()), ("method", methods, registry.names()),
                                  ("condition", conditions, CONDITIONS)):
        if isinstance(names, str) or not names:
            raise ValueError(f"{field}s must be a non-empty list, got {names!r}")
        for n in names:
            validation.check_choice(field, n, allowed)
    return [Job(env, config(m, c), seeds=seeds, key=key, label=label)
            for env in envs for m in methods for c in conditions]
