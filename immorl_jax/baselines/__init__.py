"""Baselines of Experiment 2 (paper section 3.1.2 and 5.1.2; SPEC section 6): OLS (``ols``:
corner weights, the optimistic bound, the loop over S-QL) and TLO (``tlo``: TLO policies at
uniform preferences), both building a fixed-capacity ``coverage_set.CoverageSet``."""

from immorl_jax.baselines import coverage_set, ols, tlo  # noqa: F401  (the package's modules)
