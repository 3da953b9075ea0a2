"""Robust Fuzzy Policy Bootstrapping, RFPB (paper section 4.1: Table 1, Eq. 4 and 5, Algorithm 2;
SPEC section 4).

``membership`` labels each preference weight low/medium/high with Table 1's fuzzy sets and
derives the legal fuzzy preference regions, their centroids and adjacency (Eq. 5). ``bank`` holds
the policy repository (one steppingstone Q-table, robustness beta and occupied flag per region)
with the pure ``bootstrap`` / ``commit`` steps of Algorithm 2 and the robustness metric (Eq. 4).
"""

from immorl_jax.rfpb.bank import (
    RETURN_SCALES,
    RFPB,
    ROBUSTNESS_METRICS,
    SCALED_STD_FLOOR,
    STD_FLOOR,
    RegionBank,
    bootstrap,
    commit,
    empty_bank,
    replaces,
    robustness,
    scale_returns,
)
from immorl_jax.rfpb.membership import (
    HIGH,
    LABEL_NAMES,
    LOW,
    MEDIUM,
    TABLE_1,
    FuzzySets,
    adjacent,
    centroids,
    label_intervals,
    region_of,
    regions,
)

__all__ = [
    "FuzzySets",
    "HIGH",
    "LABEL_NAMES",
    "LOW",
    "MEDIUM",
    "RETURN_SCALES",
    "RFPB",
    "ROBUSTNESS_METRICS",
    "SCALED_STD_FLOOR",
    "RegionBank",
    "STD_FLOOR",
    "TABLE_1",
    "adjacent",
    "bootstrap",
    "centroids",
    "commit",
    "empty_bank",
    "label_intervals",
    "region_of",
    "regions",
    "replaces",
    "robustness",
    "scale_returns",
]
