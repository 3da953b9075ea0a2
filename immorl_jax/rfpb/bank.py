"""The RFPB policy repository: bootstrap and commit (paper section 4.1, Algorithm 2, Eq. 4;
SPEC section 4).

The repository Pi holds, per fuzzy region, one steppingstone policy: its Q-table, its robustness
``beta`` and whether the region was explored at all. ``bootstrap`` is Algorithm 2 lines 1-9 and
16-19 (which stored policy, if any, seeds S-QL for a new preference); ``commit`` is lines 10-15
(the policy deployed for the previous preference replaces its region's stored policy when it is
more robust). Both are pure, fixed-shape and branch-free on traced values, so they ``jit`` once
per config and ``vmap`` over batches of banks and preferences. ``RFPB`` is the static config
(pass it as a static argument).
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

import chex
import jax.numpy as jnp
import numpy as np
from flax import struct

from immorl_jax import validation
from immorl_jax.rfpb import membership
from immorl_jax.rfpb.membership import FuzzySets

ROBUSTNESS_METRICS = ("mean/std", "mean-std", "mean")
STD_FLOOR = 1e-6  # SPEC 4: a deterministic policy (std 0) must not divide by zero
# beta's returns (SPEC 4): "scaled" to [0, 1] by the preference's return bounds, or "raw"
# (the literal Eq. 4). On raw returns beta is negative whenever the mean is (most of SAR's
# proposals), where mean / std ranks the noisier policy higher, and a 1e-6 floor lets a
# deterministic policy's beta grow so large that nothing displaces it.
RETURN_SCALES = ("scaled", "raw")
# The std floor of beta on scaled returns: a std below 5 % of the return range counts as 5 %
# (beta <= 20), so a nearly deterministic policy ranks by its mean among its peers instead of
# by a near-zero std. The measurements behind it: benchmarks/README.md, "The region bank's
# replacements".
SCALED_STD_FLOOR = 0.05


@struct.dataclass
class RegionBank:
    """The policy repository Pi of Algorithm 2 (one slot per fuzzy region)."""

    q: chex.Array  # (R, S, A) float32, or (R, S, A, M) for vector Q-tables
    beta: chex.Array  # (R,) float32 robustness of the stored policy (Eq. 4); 0 where empty
    occupied: chex.Array  # (R,) bool: the region has a stored policy (p(g) != empty)


def empty_bank(n_regions: int, q_shape: Tuple[int, ...]) -> RegionBank:
    """A repository Pi with no policies (Algorithm 2, before any preference): zero tables,
    zero beta, nothing occupied."""
    n_regions = validation.check_positive_int("n_regions", n_regions)
    return RegionBank(
        q=jnp.zeros((n_regions,) + tuple(q_shape), jnp.float32),
        beta=jnp.zeros((n_regions,), jnp.float32),
        occupied=jnp.zeros((n_regions,), bool),
    )


@dataclasses.dataclass(frozen=True)
class RFPB:
    """Static RFPB config (Algorithm 2, SPEC 4): objectives, fuzzy sets and robustness metric
    (hashable, jit-static).

    The region table, centroids and adjacency are derived once here (Table 1, Eq. 5) and kept as
    tuples so the config stays hashable; the ``*_array`` properties give them as numpy arrays.
    """

    n_objectives: int
    sets: FuzzySets = FuzzySets()
    robustness: str = "mean/std"  # paper Eq. 4; ablations "mean-std", "mean"
    region_table: Tuple[Tuple[int, ...], ...] = dataclasses.field(init=False, repr=False, compare=False)
    adjacency: Tuple[Tuple[int, int], ...] = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if isinstance(self.n_objectives, bool) or not isinstance(self.n_objectives, (int, np.integer)) or self.n_objectives < 2:
            raise ValueError(f"n_objectives must be an integer >= 2, got {self.n_objectives!r}")
        if not isinstance(self.sets, FuzzySets):
            raise ValueError(f"sets must be a FuzzySets, got {type(self.sets).__name__}")
        validation.check_choice("robustness", self.robustness, ROBUSTNESS_METRICS)
        table = membership.regions(int(self.n_objectives), self.sets)
        object.__setattr__(self, "region_table", tuple(map(tuple, table.tolist())))
        object.__setattr__(self, "adjacency", tuple(map(tuple, membership.adjacent(table, self.sets).tolist())))

    @property
    def n_regions(self) -> int:
        return len(self.region_table)

    @property
    def table_array(self) -> np.ndarray:
        """(R, M) int32 label tuples of the regions."""
        return np.asarray(self.region_table, np.int32)

    @property
    def centroid_array(self) -> np.ndarray:
        """(R, M) float64 centroids (the labels' ``b`` values, paper section 4.1)."""
        return membership.centroids(self.table_array, self.sets)

    @property
    def adjacency_array(self) -> np.ndarray:
        """(R, 2) int32 two nearest other regions of each region (Eq. 5)."""
        return np.asarray(self.adjacency, np.int32)

    def region_of(self, w: chex.Array, *, normalize: bool = False) -> chex.Array:
        """() int32 region index of preference ``w`` (M,) (Algorithm 2, line 1); eager check of
        concrete input (``normalize=True``: ``w`` is divided by its sum instead of required to
        sum to 1)."""
        validation.check_bool("normalize", normalize)
        w = jnp.asarray(validation.check_preference("w", w, self.n_objectives, normalize=normalize), jnp.float32)
        return membership.region_of(w, self.region_table, self.sets)


def scale_returns(returns: chex.Array, bounds) -> chex.Array:
    """``returns`` mapped to [0, 1] by ``bounds = (lo, hi)``, the preference's scalarized
    return bounds (``env.scalar_return_bounds(w, params)``), clipped: SPEC 4's scaled beta."""
    lo, hi = bounds
    return jnp.clip((returns - lo) / jnp.maximum(hi - lo, 1e-12), 0.0, 1.0)


def robustness(returns: chex.Array, mask: chex.Array, metric: str = "mean/std", floor: float = STD_FLOOR) -> chex.Array:
    """() float32 beta of a deployed policy from its scalarized episode returns (Eq. 4).

    Args:
        returns: (E,) scalarized returns of the episodes the policy was deployed for
            (fixed shape; entries where ``mask`` is False are ignored).
        mask: (E,) bool, which entries are real episodes.
        metric: "mean/std" (paper Eq. 4, std floored at ``floor``), "mean-std" or "mean".
        floor: the std floor of "mean/std": ``STD_FLOOR`` on raw returns, ``SCALED_STD_FLOOR``
            on scaled ones (``scale_returns``).

    Returns:
        beta; with no masked-in episode, mean and std are taken as 0.
    """
    validation.check_choice("metric", metric, ROBUSTNESS_METRICS)
    chex.assert_rank(returns, 1)
    chex.assert_equal_shape([returns, mask])
    m = mask.astype(jnp.float32)
    n = jnp.maximum(jnp.sum(m), 1.0)
    mean = jnp.sum(returns * m) / n
    std = jnp.sqrt(jnp.sum(m * (returns - mean) ** 2) / n)  # population std over the episodes
    if metric == "mean/std":
        return mean / jnp.maximum(std, floor)
    if metric == "mean-std":
        return mean - std
    return mean


def bootstrap(cfg: RFPB, bank: RegionBank, w: chex.Array) -> Tuple[chex.Array, chex.Array]:
    """Algorithm 2 lines 1-9 and 16-19: the initial Q-table for a new preference ``w``.

    Its own region's policy if stored; else, if both adjacent regions hold one, the one with the
    higher beta (a tie goes to the first adjacent region); else the one adjacent region that holds
    one; else zeros (the "arbitrary" initialisation).

    Returns:
        ``(q_init, source)``: ``q_init`` of shape ``bank.q.shape[1:]`` and ``source``, the () int32
        region whose policy was used, or -1 for zeros.
    """
    validation.check_preference("w", w, cfg.n_objectives)
    chex.assert_shape(bank.occupied, (cfg.n_regions,))
    g = membership.region_of(w, cfg.region_table, cfg.sets)
    adj = jnp.asarray(cfg.adjacency_array)[g]  # (2,)
    occ, beta = bank.occupied[adj], bank.beta[adj]
    better = jnp.where(beta[0] >= beta[1], adj[0], adj[1])
    only = jnp.where(occ[0], adj[0], jnp.where(occ[1], adj[1], -1))
    source = jnp.where(bank.occupied[g], g, jnp.where(occ[0] & occ[1], better, only)).astype(jnp.int32)
    # Fixed shape: read a real slot (slot 0 when source is -1) and zero it out.
    q_init = jnp.where(source >= 0, bank.q[jnp.maximum(source, 0)], 0.0)
    return q_init, source


def replaces(cfg: RFPB, bank: RegionBank, w_prev: chex.Array, beta_prev: chex.Array) -> chex.Array:
    """() bool: ``commit`` would displace a stored policy (Algorithm 2, line 11: its region is
    occupied and ``beta_prev`` is strictly higher): the count that shows the bank's ordering at
    work."""
    j = membership.region_of(w_prev, cfg.region_table, cfg.sets)
    return bank.occupied[j] & (jnp.asarray(beta_prev, jnp.float32) > bank.beta[j])


def commit(cfg: RFPB, bank: RegionBank, w_prev: chex.Array, q_prev: chex.Array, beta_prev: chex.Array) -> RegionBank:
    """Algorithm 2 lines 10-15: file the previous preference's policy into its region.

    An empty region takes it; an occupied one only when ``beta_prev`` is strictly higher than the
    stored beta (an equally robust newcomer does not displace the incumbent).
    """
    validation.check_preference("w_prev", w_prev, cfg.n_objectives)
    validation.check_finite("beta_prev", beta_prev)
    chex.assert_shape(q_prev, bank.q.shape[1:])
    j = membership.region_of(w_prev, cfg.region_table, cfg.sets)
    beta_prev = jnp.asarray(beta_prev, jnp.float32)
    store = ~bank.occupied[j] | (beta_prev > bank.beta[j])
    return bank.replace(
        q=bank.q.at[j].set(jnp.where(store, q_prev.astype(bank.q.dtype), bank.q[j])),
        beta=bank.beta.at[j].set(jnp.where(store, beta_prev, bank.beta[j])),
        occupied=bank.occupied.at[j].set(True),
    )
