"""Text and image renders of a grid world's current state.

Legend: ``@`` the agent, ``#`` a cell the agent cannot enter (DST's rock, SAR's obstacles),
``*`` a goal (a DST treasure, an RG resource, a SAR victim), ``!`` a hazard (an RG enemy, a
SAR fire), ``.`` free. Objects are drawn where the layout puts them, also once collected.
"""

from __future__ import annotations

import numpy as np

from immorl_jax.envs.base import GridEnv

COLOURS = {  # RGB of each legend character
    ".": (235, 235, 235), "#": (90, 90, 90), "*": (240, 190, 40), "!": (210, 60, 50), "@": (40, 90, 220),
}
CELL_PX = 16


def char_grid(env: GridEnv, params, pos) -> np.ndarray:
    """(rows, cols) array of legend characters."""
    grid = np.full((env.rows, env.cols), ".", dtype="<U1")
    grid[np.asarray(env.blocked_grid(params))] = "#"
    obj = np.asarray(params.obj_pos)
    for slot, (r, c) in enumerate(obj):
        if slot in env.goal_slots:
            grid[r, c] = "*"
        elif slot not in env.blocking_slots:
            grid[r, c] = "!"
    r, c = (int(x) for x in np.asarray(pos))
    grid[r, c] = "@"
    return grid


def ansi(env: GridEnv, params, pos) -> str:
    return "\n".join("".join(row) for row in char_grid(env, params, pos)) + "\n"


def rgb(env: GridEnv, params, pos) -> np.ndarray:
    """(rows * 16, cols * 16, 3) uint8 image."""
    grid = char_grid(env, params, pos)
    img = np.zeros((env.rows, env.cols, 3), np.uint8)
    for ch, colour in COLOURS.items():
        img[grid == ch] = colour
    return np.repeat(np.repeat(img, CELL_PX, axis=0), CELL_PX, axis=1)
