"""The SPEC's maps, typed from ``shared/SPEC.md`` section 2 for the tests.

Kept apart from ``immorl_jax`` on purpose: the tests check our envs against the SPEC's words,
so they must not read the maps from the code under test.
"""

import numpy as np

# Row 0 first; O obstacle, F fire, H victim, S start.
SAR_MAP = (
    "S..O...FH",
    "...O...F.",
    ".F...O...",
    ".F.O.O...",
    "....FH...",
    "OO.F.O...",
    ".H.F.....",
    "......OFF",
    "......OFH",
)
SAR_GRID = np.array([list(row) for row in SAR_MAP])
DST_DEPTHS = [1, 2, 3, 4, 4, 4, 7, 7, 9, 10]
DST_CONCAVE = [1, 2, 3, 5, 8, 16, 24, 50, 74, 124]
