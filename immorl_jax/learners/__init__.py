"""Tabular learners: scalarized Q-learning (paper Algorithm 1) and greedy evaluation."""

from immorl_jax.learners.sql import (
    EpisodeStats,
    evaluate_batch,
    train_batch,
    SQLHyperparams,
    evaluate,
    greedy_action,
    train,
    zero_q,
)

__all__ = ["EpisodeStats", "evaluate_batch", "train_batch", "SQLHyperparams", "evaluate", "greedy_action", "train", "zero_q"]
