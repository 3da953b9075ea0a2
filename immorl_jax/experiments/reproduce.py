"""The paper's two experiments as one list of jobs (paper section 5.1; SPEC 7-8).

Experiment 2 (Tables 5-8) is every method (OLS, TLO, IM-MORL, and RM-MORL and the null method
beside them: null is the reference the normalized scores are measured from) on every env in
both conditions; its stationary IM-MORL and RM-MORL runs are also Experiment 1
(Table 4, Figure 10): the same config and the same run keys as ``experiment1`` uses, so their
training phase is the very run ``experiment1`` makes (tests/test_jobs.py checks the records are
equal), and reproducing the paper compiles 15 programs, not 21. Each (env, method) is one
compiled call that serves both conditions (``jobs.run``).
"""

from __future__ import annotations

from typing import Callable, List, Sequence

from immorl_jax import envs as envs_mod
from immorl_jax import methods as registry
from immorl_jax import validation
from immorl_jax.experiments.config import CONDITIONS, IMMORLConfig, preset
from immorl_jax.experiments.jobs import Job

ENVS = ("sar", "dst", "rg")  # the paper's table order
# The methods the paper reports numbers for (SPEC 8), in table order: OLS, TLO, IM-MORL, RM-MORL;
# and the reference rows (null), which the scores need.
PAPER_METHODS = registry.paper_methods()
REPRODUCE_METHODS = PAPER_METHODS + tuple(m.name for m in registry.with_role(registry.REFERENCE) if m.name not in PAPER_METHODS)


def paper_jobs(
    *,
    quick: bool = False,
    seeds: int = 15,
    key: int = 0,
    envs: Sequence[str] = ENVS,
    methods: Sequence[str] = REPRODUCE_METHODS,
    conditions: Sequence[str] = CONDITIONS,
    **overrides,
) -> List[Job]:
    """The jobs of Experiments 1 and 2: every (env, method, condition) asked for.

    Args:
        quick: the ``"quick"`` preset (a tenth of every budget) instead of ``"default"``.
        seeds, key: runs per configuration (paper: 15) and the master PRNG seed.
        envs, methods, conditions: subsets of the paper's grid.
        **overrides: ``IMMORLConfig`` fields applied on top of the preset.
    """
    if "method" in overrides:
        raise ValueError("method is not an override of the paper's grid: choose the methods with methods=[...] (--methods)")
    name = "quick" if quick else "default"
    return grid_jobs(lambda m, c: preset(name, method=m, condition=c, **overrides),
                     envs=envs, methods=methods, conditions=conditions, seeds=seeds, key=key)


def grid_jobs(config: Callable[[str, str], IMMORLConfig], *, envs: Sequence[str] = ENVS,
              methods: Sequence[str] = REPRODUCE_METHODS, conditions: Sequence[str] = CONDITIONS,
              seeds: int = 15, key: int = 0, label: str = "") -> List[Job]:
    """The jobs of the grid ``envs`` x ``methods`` x ``conditions`` (each list checked), the
    config of each from ``config(method, condition)``: built per method, so only the checks of
    the methods asked for apply."""
    for field, names, allowed in (("env", envs, envs_mod.ENV_NAMES), ("method", methods, registry.names()),
                                  ("condition", conditions, CONDITIONS)):
        if isinstance(names, str) or not names:
            raise ValueError(f"{field}s must be a non-empty list, got {names!r}")
        for n in names:
            validation.check_choice(field, n, allowed)
    return [Job(env, config(m, c), seeds=seeds, key=key, label=label)
            for env in envs for m in methods for c in conditions]
