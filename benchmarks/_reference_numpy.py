"""Sequential numpy references for ``sql_speed.py``: our grid worlds and S-QL, one agent at a time.

Two of the benchmark's side-by-side implementations run the code in this file under CPython:

- ``numpy``: a plain sequential implementation of OUR environments (``shared/SPEC.md`` section 2,
  our default parameters: DST with 10 columns and the concave values, RG with the paper's attack
  semantics, the canonical SAR map) and of scalarized tabular Q-learning (SPEC section 3).
- ``mo-gymnasium``: MO-Gymnasium's own environments (``mo_gymnasium.make``, with the TimeLimit
  of 100 steps it registers), driven by the SAME Q-learning loop through a thin adapter that maps
  their observation to a tabular index and their reward to our objective order.

``_reference_numba.py`` compiles the very same functions with ``numba.njit``. That is why
everything here is written in numba's subset of Python: an environment is a pair of functions
over a tuple of layout arrays and an int64 state vector (no classes), loops are explicit, and
the pieces are put together by closures (``make_agent_loop``) rather than by passing objects.

Q-learning, as in ``immorl_jax.learners.sql``: zero-initialised table, epsilon-greedy with an
exploring move drawn uniformly and greedy ties broken uniformly at random, target
``w . r + gamma * max_a Q(s', a)`` with no bootstrap past a terminal state but a bootstrap past a
truncation (the state was not terminal), ``max_steps`` 100. A step that reaches ``max_steps``
reports ``truncated`` even when it also terminates (as the JAX envs and Gymnasium's TimeLimit);
termination decides the target then. Greedy evaluation: epsilon 0, no
update. Every implementation records the real length of every episode, so the benchmark counts
the environment steps each one actually took (they learn from different random numbers).

Randomness: every step uses one row of ``N_UNIFORMS`` uniform numbers, laid out as
``U_EXPLORE`` (explore or not), ``U_ACTION .. U_ACTION+3`` (the random move / the tie-break), then
the env's step draws (``U_STEP``: RG's attack) and its reset draws (``U_RESET``: SAR's death
times, used only when the step ends the episode); row 0 of an agent's stream serves its first
reset. Rows come in blocks from a stream (``numpy_stream``/``numpy_draw`` here, numba's own in
``_reference_numba.py``), or, for the tests, from an injected array ``u_given``: given the same
rows the numpy and numba versions produce identical results.
"""

from __future__ import annotations

import warnings
from typing import Callable, NamedTuple

import numpy as np

# Actions as MO-Gymnasium's grid worlds: 0 up, 1 down, 2 left, 3 right.
DROW = np.array([-1, 1, 0, 0], dtype=np.int64)
DCOL = np.array([0, 0, -1, 1], dtype=np.int64)
N_ACTIONS = 4

U_EXPLORE = 0
U_ACTION = 1
U_STEP = U_ACTION + N_ACTIONS
U_RESET = U_STEP + 1
BLOCK = 1024  # rows of uniforms drawn at once: one RNG call per step would dominate the loop

# --------------------------------------------------------------------------- Deep Sea Treasure
# Vamplew's map (SPEC 2): 11 rows x 10 columns, start (0, 0), treasure i at depth DEPTHS[i] of
# column i, rock below it. Reward [time, treasure]; any treasure ends the episode.
DST_ROWS, DST_COLS = 11, 10
DST_DEPTHS = (1, 2, 3, 4, 4, 4, 7, 7, 9, 10)
DST_CONCAVE = (1.0, 2.0, 3.0, 5.0, 8.0, 16.0, 24.0, 50.0, 74.0, 124.0)


def dst_layout(max_steps: int = 100):
    """(rock, treasure value per cell (0 = none), max_steps)."""
    rock = np.zeros((DST_ROWS, DST_COLS), dtype=np.bool_)
    treasure = np.zeros((DST_ROWS, DST_COLS), dtype=np.float64)
    for col, depth in enumerate(DST_DEPTHS):
        treasure[depth, col] = DST_CONCAVE[col]
        rock[depth + 1 :, col] = True
    return rock, treasure, np.int64(max_steps)


def dst_reset(lay, st, block, i):
    """State vector: [row, col, t]. Returns the tabular index."""
    st[0] = 0
    st[1] = 0
    st[2] = 0
    return 0


def dst_step(lay, st, a, block, i, r):
    """One move; writes the reward into ``r``. Returns ``(index, terminated, truncated)``."""
    rock, treasure, max_steps = lay
    row = st[0] + DROW[a]
    col = st[1] + DCOL[a]
    if row < 0 or row >= DST_ROWS or col < 0 or col >= DST_COLS or rock[row, col]:
        row = st[0]
        col = st[1]
    st[0] = row
    st[1] = col
    st[2] += 1
    value = treasure[row, col]
    r[0] = -1.0
    r[1] = value
    terminated = value != 0.0
    truncated = st[2] >= max_steps  # also on a terminating step, as Gymnasium's TimeLimit
    return row * DST_COLS + col, terminated, truncated


# --------------------------------------------------------------------------- Resource Gathering
# 5 x 5, home (4, 2) is the start; reward [resources, enemy]; the paper's semantics (SPEC 2): an
# attack (probability 0.1 on an enemy cell) costs -1, empties the bag and sends the agent home,
# and the episode goes on; entering home while carrying something ends it.
RG_SIZE = 5
RG_HOME = (4, 2)
RG_EMPTY, RG_GOLD, RG_GEM, RG_ENEMY = 0, 1, 2, 3
# The JAX env compares a float32 uniform with float32(0.1); the same threshold here keeps the
# two identical on injected float32 draws (and changes nothing measurable otherwise).
RG_ATTACK_PROB = float(np.float32(0.1))


def rg_layout(max_steps: int = 100):
    """(cell kinds, home row, home col, attack probability, max_steps)."""
    kind = np.full((RG_SIZE, RG_SIZE), RG_EMPTY, dtype=np.int64)
    kind[0, 2] = RG_GOLD
    kind[1, 4] = RG_GEM
    kind[1, 2] = RG_ENEMY
    kind[0, 3] = RG_ENEMY
    return kind, np.int64(RG_HOME[0]), np.int64(RG_HOME[1]), RG_ATTACK_PROB, np.int64(max_steps)


def rg_reset(lay, st, block, i):
    """State vector: [row, col, has_gold, has_gem, t]. Returns the tabular index."""
    home_row, home_col = lay[1], lay[2]
    st[0] = home_row
    st[1] = home_col
    st[2] = 0
    st[3] = 0
    st[4] = 0
    return (home_row * RG_SIZE + home_col) * 4


def rg_step(lay, st, a, block, i, r):
    """One move (uses the attack draw ``block[i, U_STEP]``). Returns ``(index, term, trunc)``."""
    kind, home_row, home_col, attack_prob, max_steps = lay
    row = st[0] + DROW[a]
    col = st[1] + DCOL[a]
    if row < 0 or row >= RG_SIZE or col < 0 or col >= RG_SIZE:
        row = st[0]
        col = st[1]
    st[4] += 1
    cell = kind[row, col]
    gold = 1 if (st[2] == 1 or cell == RG_GOLD) else 0
    gem = 1 if (st[3] == 1 or cell == RG_GEM) else 0
    r[0] = 0.0
    r[1] = 0.0
    terminated = False
    if cell == RG_ENEMY and block[i, U_STEP] < attack_prob:
        r[1] = -1.0
        row = home_row
        col = home_col
        gold = 0
        gem = 0
    elif row == home_row and col == home_col and gold + gem > 0:
        r[0] = float(gold + gem)
        terminated = True
    st[0] = row
    st[1] = col
    st[2] = gold
    st[3] = gem
    truncated = st[4] >= max_steps
    return (row * RG_SIZE + col) * 4 + 2 * gold + gem, terminated, truncated


# --------------------------------------------------------------------------- Search and Rescue
# SPEC 2's canonical 9 x 9 map; reward [victim, fire, time]: +3 on reaching a living victim not
# yet rescued, -5 on each step ending on fire, -1 every step. Victim i (row-major order) dies at
# step death_min + floor(u_i * (death_max - death_min + 1)), drawn at reset; the episode ends
# once every victim is rescued or dead.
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
SAR_SIZE = 9
SAR_VICTIMS = 4
SAR_EMPTY, SAR_OBSTACLE, SAR_FIRE, SAR_VICTIM = 0, 1, 2, 3


def sar_layout(max_steps: int = 100, death_min: int = 20, death_max: int = 60):
    """(cell kinds, victim number per cell (-1 = none), death_min, death_max, max_steps)."""
    kind = np.full((SAR_SIZE, SAR_SIZE), SAR_EMPTY, dtype=np.int64)
    victim = np.full((SAR_SIZE, SAR_SIZE), -1, dtype=np.int64)
    n = 0
    for row, line in enumerate(SAR_MAP):
        for col, ch in enumerate(line):
            if ch == "O":
                kind[row, col] = SAR_OBSTACLE
            elif ch == "F":
                kind[row, col] = SAR_FIRE
            elif ch == "H":
                kind[row, col] = SAR_VICTIM
                victim[row, col] = n
                n += 1
    return kind, victim, np.int64(death_min), np.int64(death_max), np.int64(max_steps)


def sar_reset(lay, st, block, i):
    """State vector: [row, col, t, rescued mask, death_0 .. death_3]; draws the death times."""
    death_min, death_max = lay[2], lay[3]
    span = np.float32(death_max - death_min + 1)
    st[0] = 0
    st[1] = 0
    st[2] = 0
    st[3] = 0
    for v in range(SAR_VICTIMS):
        # float32 arithmetic, as the JAX env, so injected draws give identical death times.
        offset = np.int64(np.floor(np.float32(block[i, U_RESET + v]) * span))
        st[4 + v] = min(death_min + offset, death_max)
    return 0


def sar_step(lay, st, a, block, i, r):
    """One move (deterministic). Returns ``(index, terminated, truncated)``."""
    kind, victim, death_min, death_max, max_steps = lay
    row = st[0] + DROW[a]
    col = st[1] + DCOL[a]
    if row < 0 or row >= SAR_SIZE or col < 0 or col >= SAR_SIZE or kind[row, col] == SAR_OBSTACLE:
        row = st[0]
        col = st[1]
    st[0] = row
    st[1] = col
    st[2] += 1
    t = st[2]
    cell = kind[row, col]
    r[0] = 0.0
    r[1] = -5.0 if cell == SAR_FIRE else 0.0
    r[2] = -1.0
    if cell == SAR_VICTIM:
        v = victim[row, col]
        if t < st[4 + v] and ((st[3] >> v) & 1) == 0:
            st[3] |= 1 << v
            r[0] = 3.0
    terminated = True
    for v in range(SAR_VICTIMS):
        if ((st[3] >> v) & 1) == 0 and t < st[4 + v]:
            terminated = False
    truncated = t >= max_steps
    return (row * SAR_SIZE + col) * 16 + st[3], terminated, truncated


# --------------------------------------------------------------------------- registry
class EnvSpec(NamedTuple):
    """What the Q-learning loop needs to know about one reference environment."""

    layout: Callable
    reset: Callable
    step: Callable
    n_states: int
    n_objectives: int
    n_state_vars: int
    n_uniforms: int


ENVS = {
    "dst": EnvSpec(dst_layout, dst_reset, dst_step, DST_ROWS * DST_COLS, 2, 3, U_RESET + 1),
    "rg": EnvSpec(rg_layout, rg_reset, rg_step, RG_SIZE * RG_SIZE * 4, 2, 5, U_RESET + 1),
    "sar": EnvSpec(
        sar_layout, sar_reset, sar_step, SAR_SIZE**2 * 16, 3, 4 + SAR_VICTIMS, U_RESET + SAR_VICTIMS
    ),
}


# --------------------------------------------------------------------------- Q-learning
def numpy_stream(seed):
    """An agent's random stream under CPython: a numpy Generator (PCG64)."""
    return np.random.default_rng(seed)


def numpy_draw(stream, n, k):
    """The next ``n`` rows of ``k`` uniforms in [0, 1)."""
    return stream.random((n, k))


def make_agent_loop(env_step, env_reset, start_stream, draw_block, n_state_vars, n_objectives, n_uniforms):
    """Builds ``run_agent``: one agent's S-QL episodes (or greedy ones), step by step.

    The env and the random stream come in as functions so that this one source serves CPython
    (numpy and MO-Gymnasium references) and numba (compiled with every argument jitted).
    """

    def run_agent(lay, q, w, n_episodes, learn, hp, seed, u_given, out_len, out_ret):
        """Runs ``n_episodes`` episodes, updating ``q`` in place when ``learn``.

        ``hp``: a ``Hyper`` (epsilon and alpha are unused when not ``learn``). Writes each
        episode's length and scalarized return into ``out_len``/``out_ret``. The uniforms come
        from ``start_stream(seed)`` unless ``u_given`` has rows (tests).
        """
        st = np.zeros(n_state_vars, dtype=np.int64)
        r = np.zeros(n_objectives, dtype=np.float64)
        stream = start_stream(seed)
        given = u_given.shape[0] > 0
        block = u_given if given else draw_block(stream, BLOCK, n_uniforms)
        s = env_reset(lay, st, block, 0)
        i = 1
        ep = 0
        length = 0
        ret = 0.0
        while ep < n_episodes:
            if i == block.shape[0]:
                if given:
                    raise ValueError("u_given has too few rows for the requested episodes")
                block = draw_block(stream, BLOCK, n_uniforms)
                i = 0
            # epsilon-greedy: the argmax of the action draws over the eligible actions, i.e. a
            # uniform move when exploring, a uniform tie-break among the greedy ones otherwise.
            explore = learn and block[i, U_EXPLORE] < hp.epsilon
            best = max(q[s, 0], q[s, 1], q[s, 2], q[s, 3])
            a = 0
            top = -1.0
            for b in range(N_ACTIONS):
                if (explore or q[s, b] == best) and block[i, U_ACTION + b] > top:
                    top = block[i, U_ACTION + b]
                    a = b
            s_next, terminated, truncated = env_step(lay, st, a, block, i, r)
            rho = 0.0
            for m in range(n_objectives):
                rho += w[m] * r[m]
            if learn:
                target = rho
                if not terminated:  # a truncated episode still bootstraps
                    target += hp.gamma * max(q[s_next, 0], q[s_next, 1], q[s_next, 2], q[s_next, 3])
                q[s, a] += hp.alpha * (target - q[s, a])
            ret += rho
            length += 1
            if terminated or truncated:
                out_len[ep] = length
                out_ret[ep] = ret
                ep += 1
                length = 0
                ret = 0.0
                s = env_reset(lay, st, block, i)
            else:
                s = s_next
            i += 1

    return run_agent


class Hyper(NamedTuple):
    """The benchmark's S-QL hyperparameters (SPEC 3 defaults); numba takes it as it is."""

    alpha: float = 0.1
    epsilon: float = 0.1
    gamma: float = 0.99


def make_one_agent(run_agent, n_states):
    """Builds ``one_agent``: a zero Q-table, ``n_train`` S-QL episodes, then ``n_eval`` greedy ones.

    ``seeds``: the agent's (training, evaluation) stream seeds; ``out_len``/``out_ret`` its
    ``n_train + n_eval`` episode records.
    """

    def one_agent(lay, w, n_train, n_eval, hp, seeds, u_none, out_len, out_ret):
        q = np.zeros((n_states, N_ACTIONS), dtype=np.float64)
        run_agent(lay, q, w, n_train, True, hp, seeds[0], u_none, out_len[:n_train], out_ret[:n_train])
        run_agent(lay, q, w, n_eval, False, hp, seeds[1], u_none, out_len[n_train:], out_ret[n_train:])
        return q

    return one_agent


def new_records(n_agents: int, n_episodes: int):
    """Zeroed (lengths, returns) arrays, (agents, episodes)."""
    return np.zeros((n_agents, n_episodes), dtype=np.int64), np.zeros((n_agents, n_episodes))


def run_batch(one_agent, lay, n_uniforms, w, n_train, n_eval, seeds, hp: Hyper):
    """Agents one after the other under CPython. Returns (lengths, returns), (agents, episodes)."""
    lengths, returns = new_records(w.shape[0], n_train + n_eval)
    u_none = np.zeros((0, n_uniforms))
    for j in range(w.shape[0]):
        one_agent(lay, w[j], n_train, n_eval, hp, seeds[j], u_none, lengths[j], returns[j])
    return lengths, returns


def agent_loop(env_name: str, start_stream=numpy_stream, draw_block=numpy_draw):
    """``run_agent`` of the reference of ``env_name``, uncompiled (CPython)."""
    spec = ENVS[env_name]
    return make_agent_loop(
        spec.step, spec.reset, start_stream, draw_block, spec.n_state_vars, spec.n_objectives, spec.n_uniforms
    )


def run_numpy(env_name: str, w, n_train: int, n_eval: int, seeds, hp: Hyper = Hyper()):
    """The numpy reference: our env and S-QL, sequentially. ``seeds``: (n, 2) (train, eval)."""
    spec = ENVS[env_name]
    one_agent = make_one_agent(agent_loop(env_name), spec.n_states)
    w = np.asarray(w, np.float64)
    return run_batch(one_agent, spec.layout(), spec.n_uniforms, w, n_train, n_eval, seeds, hp)


# --------------------------------------------------------------------------- MO-Gymnasium
# Adapters that let the loop above drive MO-Gymnasium's own environments. The "layout" is the
# gym env object; the state vector is unused (the env keeps its state); the env's own randomness
# (RG's attacks) comes from its np_random, seeded at each agent's first reset.
MO_GYM_IDS = {"dst": "deep-sea-treasure-concave-v0", "rg": "resource-gathering-v0"}
MO_DST_COLS = 11  # MO-Gymnasium's DST map has an empty 11th column


def _mo_dst_reset(env, st, block, i):
    obs, _ = env.reset()
    return int(obs[0]) * MO_DST_COLS + int(obs[1])


def _mo_dst_step(env, st, a, block, i, r):
    obs, reward, terminated, truncated, _ = env.step(a)
    r[0] = reward[1]  # MO-Gymnasium's order is [treasure, time]; ours is [time, treasure]
    r[1] = reward[0]
    return int(obs[0]) * MO_DST_COLS + int(obs[1]), terminated, truncated


def _mo_rg_index(obs):
    # MO-Gymnasium's tabular state (row, col, has_gold, has_gem), indexed as our RG.
    return (int(obs[0]) * RG_SIZE + int(obs[1])) * 4 + 2 * int(obs[2]) + int(obs[3])


def _mo_rg_reset(env, st, block, i):
    obs, _ = env.reset()
    return _mo_rg_index(obs)


def _mo_rg_step(env, st, a, block, i, r):
    obs, reward, terminated, truncated, _ = env.step(a)
    r[0] = reward[1] + reward[2]  # [enemy, gold, gem] -> ours [resources, enemy]
    r[1] = reward[0]
    return _mo_rg_index(obs), terminated, truncated


_MO_ADAPTERS = {
    "dst": (_mo_dst_reset, _mo_dst_step, 11 * MO_DST_COLS),
    "rg": (_mo_rg_reset, _mo_rg_step, RG_SIZE * RG_SIZE * 4),
}


def run_mo_gymnasium(env_name: str, w, n_train: int, n_eval: int, seeds, hp: Hyper = Hyper()):
    """The MO-Gymnasium reference: its env (TimeLimit 100) and the loop above, sequentially.

    The agent's own draws (exploration, tie-breaks) come from ``numpy_stream``; RG's attack
    draws from the env, re-seeded with the agent's seed before its training and its evaluation.
    """
    import gymnasium
    import mo_gymnasium

    reset, step, n_states = _MO_ADAPTERS[env_name]
    with warnings.catch_warnings():  # its reward-space Box warns about float32 precision
        warnings.simplefilter("ignore", UserWarning)
        env = mo_gymnasium.make(MO_GYM_IDS[env_name])
    if not isinstance(env, gymnasium.wrappers.TimeLimit) or env.spec.max_episode_steps != 100:
        raise RuntimeError(f"expected a TimeLimit of 100 steps around {MO_GYM_IDS[env_name]}")
    # One step row is drawn per step as for our envs; the env-draw columns go unused here.
    n_uniforms = ENVS[env_name].n_uniforms
    run_agent = make_agent_loop(step, reset, numpy_stream, numpy_draw, 1, 2, n_uniforms)

    def one_agent(env, w, n_train, n_eval, hp, seeds, u_none, out_len, out_ret):
        q = np.zeros((n_states, N_ACTIONS), dtype=np.float64)
        env.reset(seed=int(seeds[0]))
        run_agent(env, q, w, n_train, True, hp, seeds[0], u_none, out_len[:n_train], out_ret[:n_train])
        env.reset(seed=int(seeds[1]))
        run_agent(env, q, w, n_eval, False, hp, seeds[1], u_none, out_len[n_train:], out_ret[n_train:])
        return q

    try:
        return run_batch(one_agent, env, n_uniforms, np.asarray(w, np.float64), n_train, n_eval, seeds, hp)
    finally:
        env.close()


def has_mo_gymnasium(env_name: str) -> bool:
    """MO-Gymnasium has DST and RG, not SAR."""
    return env_name in MO_GYM_IDS
