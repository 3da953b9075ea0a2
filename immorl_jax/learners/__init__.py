"""Tabular learners: scalarized Q-learning (paper Algorithm 1) and greedy evaluation
(``sql``), TLO's action choice (``tlo``), S-QL while objects move (``nonstationary``)."""

from immorl_jax.learners.sql import (
    EpisodeStats,
    evaluate_batch,
    train_batch,
    SQLHyperparams,
    evaluate,
    greedy_action,
    initial_q,
    train,
    zero_q,
)

__all__ = ["EpisodeStats", "evaluate_batch", "train_batch", "SQLHyperparams", "evaluate", "greedy_action", "initial_q", "train", "zero_q"]
