"""Transition-level cross-check against MO-Gymnasium (SPEC section 9).

Our ``make("dst", columns=11)`` must behave as MO-Gymnasium's ``deep-sea-treasure-concave-v0``
(and ``values="convex"`` as ``deep-sea-treasure-v0``), and ``make("rg",
attack_ends_episode=True)`` as ``resource-gathering-v0``: same observations, same rewards after
mapping the order, same terminated/truncated flags (MO-Gymnasium's registration wraps a
``TimeLimit`` of 100 steps), on many random action sequences. The expected values are whatever
MO-Gymnasium returns.

Reward order: MO-Gym DST is [treasure, time] (ours [time, treasure]); MO-Gym RG is
[enemy, gold, gem] (ours [gold + gem, enemy]).

RG's attack draws: MO-Gym calls ``self.np_random.random()`` once per step spent on an enemy
cell and nowhere else; our env takes one uniform per step and ignores it off enemy cells. We
replace MO-Gym's generator by an object whose ``random()`` returns the current step's number
and feed the same number to our ``step_from_uniforms``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax

mo_gym = pytest.importorskip("mo_gymnasium")

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

N_EPISODES = 1500
HORIZON = 100  # MO-Gymnasium's TimeLimit for both envs

CASES = {
    "dst-concave": ("deep-sea-treasure-concave-v0", "dst", {"columns": 11}),
    "dst-convex": ("deep-sea-treasure-v0", "dst", {"columns": 11, "values": "convex"}),
    "rg": ("resource-gathering-v0", "rg", {"attack_ends_episode": True}),
}


def map_reward(name, r):
    """MO-Gymnasium's reward vector in our objective order."""
    r = np.asarray(r, np.float32)
    if name == "dst":
        return np.array([r[1], r[0]], np.float32)
    return np.array([r[1] + r[2], r[0]], np.float32)


class FedRandom:
    """Stands in for MO-Gym's ``np_random``: ``random()`` returns the number we set."""

    def __init__(self):
        self.value = None
        self.calls = 0

    def random(self, *args, **kwargs):
        assert not args and not kwargs, "MO-Gym asked for something other than one float"
        assert self.value is not None, "MO-Gym drew twice in one step"
        self.calls += 1
        value, self.value = self.value, None
        return value


def action_sequences(rng, n, horizon):
    """A third uniform random actions; the rest with per-episode random action probabilities
    (Dirichlet(0.5)), so that many episodes wander far (deep treasures, both RG resources)."""
    probs = rng.dirichlet([0.5] * 4, size=n)
    probs[: n // 3] = 0.25
    cum = np.cumsum(probs, axis=1)
    draws = rng.random((n, horizon))
    actions = (draws[..., None] > cum[:, None, :]).sum(-1)
    return np.minimum(actions, 3).astype(np.int32)


def our_rollouts(env, params, actions, us):
    """All episodes at once: vmap over episodes of a scan over steps (one compile)."""

    def one(acts, uu):
        obs0, s0 = env.reset_from_uniforms(jnp.zeros((1,)), params)

        def body(s, xs):
            a, u = xs
            obs, s, r, te, tr = env.step_from_uniforms(u[None], s, a, params)
            return s, (obs, r, te, tr)

        _, out = jax.lax.scan(body, s0, (acts, uu))
        return (obs0,) + out

    fn = jax.jit(jax.vmap(one))
    return [np.asarray(x) for x in fn(jnp.asarray(actions), jnp.asarray(us))]


def compare(case, seed=0):
    mg_id, name, kw = CASES[case]
    env, params = immorl_jax.make(name, **kw)
    assert env.max_steps == HORIZON
    rng = np.random.default_rng(seed)
    actions = action_sequences(rng, N_EPISODES, HORIZON)
    # float32 draws, so both sides compare the very same number with 0.1 (MO-Gym in float64
    # against 0.1, ours in float32 against float32(0.1); no float32 number lies between).
    us = rng.random((N_EPISODES, HORIZON), dtype=np.float32)
    obs0, obs, rew, term, trunc = our_rollouts(env, params, actions, us)

    ref = mo_gym.make(mg_id)
    fed = FedRandom()
    ref.unwrapped.np_random = fed
    stats = {"steps": 0, "truncated": 0, "terminal_rewards": [], "attacks": 0, "draws": 0}
    for ep in range(N_EPISODES):
        o, _ = ref.reset()  # no seed: keeps our FedRandom
        assert ref.unwrapped.np_random is fed
        np.testing.assert_array_equal(obs0[ep], o, err_msg=f"reset obs, episode {ep}")
        for t in range(HORIZON):
            fed.value = float(us[ep, t])
            calls = fed.calls
            o, r, te, tr, _ = ref.step(int(actions[ep, t]))
            drew = fed.calls > calls
            fed.value = None
            r_ours = map_reward(name, r)
            same = (
                np.array_equal(obs[ep, t], o)
                and np.array_equal(rew[ep, t], r_ours)
                and (bool(term[ep, t]), bool(trunc[ep, t])) == (bool(te), bool(tr))
            )
            if not same:  # build the message only on a mismatch (keeps the loop fast)
                raise AssertionError(
                    f"{case}: episode {ep}, step {t + 1}, actions {actions[ep, : t + 1].tolist()}, "
                    f"u {us[ep, t]}: ours obs {obs[ep, t].tolist()} reward {rew[ep, t].tolist()} "
                    f"(terminated, truncated) {(bool(term[ep, t]), bool(trunc[ep, t]))}; MO-Gym obs "
                    f"{np.asarray(o).tolist()} reward {r_ours.tolist()} {(bool(te), bool(tr))}"
                )
            stats["steps"] += 1
            stats["draws"] += drew
            if name == "rg" and r[0] < 0:
                stats["attacks"] += 1
            if te or tr:
                stats["truncated"] += bool(tr)
                stats["terminal_rewards"].append(tuple(r_ours.tolist()))
                # Our env past the end: no-op, zero reward, flags stay (base API).
                if t + 1 < HORIZON:
                    where = f"{case}: episode {ep} after its end on step {t + 1}"
                    assert np.all(rew[ep, t + 1 :] == 0), where
                    assert np.all(obs[ep, t + 1 :] == obs[ep, t]), where
                    assert np.all(term[ep, t + 1 :] == term[ep, t]), where
                    assert np.all(trunc[ep, t + 1 :] == trunc[ep, t]), where
                break
        else:
            raise AssertionError(f"MO-Gym episode {ep} did not end within {HORIZON} steps")
    return stats


def test_dst_concave_matches_mogym():
    stats = compare("dst-concave")
    values = {v for _, v in stats["terminal_rewards"]}
    # Coverage, so the test cannot pass on trivial episodes: most treasures reached, some
    # episodes cut by the time limit, and many steps compared in all.
    assert len(values - {0.0}) >= 8, values
    assert stats["truncated"] >= 50
    assert stats["steps"] >= 20_000


def test_dst_convex_matches_mogym():
    stats = compare("dst-convex", seed=1)
    values = {v for _, v in stats["terminal_rewards"]}
    assert len(values - {0.0}) >= 8, values
    assert stats["truncated"] >= 50
    assert stats["steps"] >= 20_000


def test_rg_matches_mogym():
    stats = compare("rg", seed=2)
    ends = stats["terminal_rewards"]
    # Coverage: attacks, deliveries of one and of two resources, empty returns home, time-outs.
    assert stats["attacks"] >= 50, stats["attacks"]
    assert sum(e == (1.0, 0.0) for e in ends) >= 10
    assert sum(e == (2.0, 0.0) for e in ends) >= 3
    assert sum(e == (0.0, 0.0) for e in ends) >= 100
    assert stats["draws"] >= 200
    assert stats["steps"] >= 20_000


def _script(name):
    """A hand-made 100-step episode whose 100th step ends it (a treasure / home)."""
    if name == "dst":
        # 81 bumps up at (0,0), then the 19-step shortest path to treasure 124 (SPEC front).
        return [0] * 81 + [3] * 9 + [1] * 10
    # RG: left x2 to (4,0), 96 bumps left, right x2 back home (4,2) on step 100, nothing
    # carried: MO-Gym ends the episode on reaching home.
    return [2] * 2 + [2] * 96 + [3] * 2


@pytest.mark.parametrize("case", ["dst-concave", "rg"])
def test_episode_ending_on_the_time_limit_step(case):
    # The edge the random sequences almost never hit: the step that reaches the time limit
    # also ends the episode. MO-Gymnasium's TimeLimit then returns terminated=True AND
    # truncated=True (gymnasium's TimeLimit sets truncated whenever elapsed >= max steps).
    mg_id, name, kw = CASES[case]
    env, params = immorl_jax.make(name, **kw)
    acts = _script(name)
    assert len(acts) == HORIZON
    obs0, obs, rew, term, trunc = our_rollouts(
        env, params, np.asarray([acts], np.int32), np.full((1, HORIZON), 0.5, np.float32)
    )
    ref = mo_gym.make(mg_id)
    ref.reset(seed=0)
    for t, a in enumerate(acts):
        o, r, te, tr, _ = ref.step(a)
        np.testing.assert_array_equal(obs[0, t], o)
        np.testing.assert_array_equal(rew[0, t], map_reward(name, r))
        if t + 1 < HORIZON:
            assert not (te or tr)
    assert te  # MO-Gym: reaching the treasure / home terminates ...
    assert tr  # ... and the TimeLimit also flags the 100th step as truncated
    assert (bool(term[0, -1]), bool(trunc[0, -1])) == (bool(te), bool(tr)), (
        f"on step {HORIZON}: ours (terminated, truncated) = "
        f"{(bool(term[0, -1]), bool(trunc[0, -1]))}, MO-Gymnasium {(bool(te), bool(tr))}"
    )
