"""Baselines of Experiment 2 (paper section 5.1.2; SPEC section 6). So far: OLS's corner
weights (``ols.corner_weights``); the OLS and TLO learners are issue 4's remaining work."""

from immorl_jax.baselines import ols

__all__ = ["ols"]
