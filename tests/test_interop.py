"""The Gymnasium / MO-Gymnasium adapters: Gymnasium's own checker, MO-Gymnasium's wrappers, the
same trajectories as our JAX envs, vector copies equal to single envs, clear errors."""

import gymnasium as gym
import immorl_jax
import jax
import mo_gymnasium as mo_gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from immorl_jax import interop
from immorl_jax.interop import draws

NAMES = ("dst", "rg", "sar")


# The checker's passive part expects a scalar reward and warns on MO-Gymnasium's vector one.
@pytest.mark.filterwarnings("ignore:.*reward returned by `step\\(\\)` must be a float")
@pytest.mark.parametrize("env_id", sorted(interop.ENV_IDS))
def test_gymnasium_env_checker_passes(env_id):
    for mode in ("ansi", "rgb_array"):
        env = gym.make(env_id, render_mode=mode)
        check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize("name", NAMES)
def test_spaces_and_renders(name):
    env = interop.GridWorldEnv(name, render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and info == {}
    obs, r, term, trunc, _ = env.step(1)
    assert r.dtype == np.float32 and r.shape == (env.reward_dim,) and env.reward_space.contains(r)
    assert isinstance(term, bool) and isinstance(trunc, bool)
    img = env.render()
    assert img.shape == (env.env.rows * 16, env.env.cols * 16, 3) and img.dtype == np.uint8
    text = interop.GridWorldEnv(name, render_mode="ansi")
    obs, _ = text.reset(seed=0)
    lines = text.render().splitlines()
    assert len(lines) == text.env.rows and all(len(row) == text.env.cols for row in lines)
    assert lines[obs[0]][obs[1]] == "@" and sum(row.count("@") for row in lines) == 1
    # SPEC 2's starts: DST and SAR (0, 0), RG home (4, 2)
    assert tuple(obs[:2]) == ((4, 2) if name == "rg" else (0, 0))


def test_mo_gymnasium_wrappers_run():
    env = mo_gym.make("immorl/resource-gathering-v0")
    w = np.array([0.7, 0.3], np.float32)
    lin = mo_gym.wrappers.LinearReward(env, weight=w)
    lin.reset(seed=0)
    _, r, _, _, info = lin.step(0)
    assert np.isscalar(r) or np.ndim(r) == 0
    np.testing.assert_allclose(r, w @ info["vector_reward"], rtol=1e-6)
    stats = mo_gym.wrappers.MORecordEpisodeStatistics(mo_gym.make("immorl/deep-sea-treasure-v0"), gamma=0.99)
    stats.reset(seed=0)
    _, _, term, _, info = stats.step(1)  # straight down onto the first treasure: value 1, one step
    assert term
    np.testing.assert_allclose(info["episode"]["r"], [-1.0, 1.0])
    venv = mo_gym.wrappers.vector.MORecordEpisodeStatistics(interop.GridWorldVectorEnv("dst", num_envs=3))
    venv.reset(seed=0)
    _, _, term, _, info = venv.step(np.array([1, 1, 1]))
    assert term.all()
    np.testing.assert_allclose(info["episode"]["r"], np.tile([-1.0, 1.0], (3, 1)))


def jax_trajectory(name, seed, actions):
    """Our JAX env driven by hand (its *_from_uniforms API), with the draws the adapter documents."""
    env, params = immorl_jax.make(name)
    key, u_reset, _ = draws.draw(draws.seed_data(seed), env)
    obs, state = env.reset_from_uniforms(u_reset, params)
    out = [np.asarray(obs)]
    for a in actions:
        key, _, u_step = draws.draw(key, env)
        obs, state, r, term, trunc = env.step_from_uniforms(u_step, state, int(a), params)
        out.append((np.asarray(obs), np.asarray(r), bool(term), bool(trunc)))
        if term or trunc:
            key, u_reset, _ = draws.draw(key, env)
            obs, state = env.reset_from_uniforms(u_reset, params)
            out.append(np.asarray(obs))
    return out


def test_draws_are_uniform_and_fresh():
    env, _ = immorl_jax.make("sar")  # 4 reset uniforms (death times), 1 step uniform
    key = draws.seed_data(0)
    us = []
    for _ in range(2000):
        key, u_reset, u_step = draws.draw(key, env)
        us.append(np.concatenate([u_reset, u_step]))
    us = np.array(us)
    assert us.shape == (2000, 5) and us.min() >= 0 and us.max() < 1
    # mean 1/2 and variance 1/12 of U[0, 1), within 5 standard errors
    np.testing.assert_allclose(us.mean(0), 0.5, atol=5 * np.sqrt(1 / 12 / 2000))
    np.testing.assert_allclose(us.var(0), 1 / 12, atol=0.01)
    assert abs(np.corrcoef(us[:-1, 0], us[1:, 0])[0, 1]) < 0.1  # successive steps not alike


def adapter_trajectory(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, _ = env.step(int(a))
        out.append((obs, r, term, trunc))
        if term or trunc:
            out.append(env.reset()[0])
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            np.testing.assert_array_equal(x[0], y[0])
            np.testing.assert_array_equal(x[1], y[1])
            assert x[2:] == y[2:]
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("name", NAMES)
def test_single_adapter_equals_the_jax_env(name):
    actions = np.random.default_rng(1).integers(0, 4, 150)
    assert_same(adapter_trajectory(interop.GridWorldEnv(name), 5, actions), jax_trajectory(name, 5, actions))


@pytest.mark.parametrize("name", ["rg", "sar"])  # the stochastic ones: attacks, deaths
def test_vector_copies_equal_single_envs(name):
    n, steps, seed = 5, 300, 11
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, (steps, n))
    venv = interop.GridWorldVectorEnv(name, num_envs=n)
    obs, _ = venv.reset(seed=seed)
    singles = [interop.GridWorldEnv(name) for _ in range(n)]
    ref_obs = np.stack([s.reset(seed=seed + i)[0] for i, s in enumerate(singles)])
    np.testing.assert_array_equal(obs, ref_obs)
    pending = np.zeros(n, bool)  # NEXT_STEP auto-reset: the step after an end resets
    episodes = 0
    for t in range(steps):
        obs, r, term, trunc, _ = venv.step(actions[t])
        for i, s in enumerate(singles):
            if pending[i]:
                o, rr, te, tr = s.reset()[0], np.zeros_like(r[i]), False, False
            else:
                o, rr, te, tr, _ = s.step(int(actions[t, i]))
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(r[i], rr)
            assert (term[i], trunc[i]) == (te, tr), (t, i)
        pending = term | trunc
        episodes += int(pending.sum())
    assert episodes > n  # the comparison crossed several auto-resets


def test_make_and_make_vec_find_the_ids():
    env = gym.make("immorl/search-rescue-v0")
    assert env.unwrapped.objective_names == ("victim", "fire", "time")
    venv = gym.make_vec("immorl/deep-sea-treasure-v0", num_envs=8, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (8, 2) and venv.observation_space.contains(obs)
    assert isinstance(venv.unwrapped, interop.GridWorldVectorEnv)


@pytest.mark.parametrize("bad", [4, -1, 1.5, np.array([1, 2]), "up", None])
def test_bad_single_actions_are_refused(bad):
    env = interop.GridWorldEnv("dst")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize("bad", [np.array([0, 1]), np.array([0, 1, 4]), np.array([0.0, 1.0, 2.0]), [[0, 1, 2]]])
def test_bad_vector_actions_are_refused(bad):
    venv = interop.GridWorldVectorEnv("dst", num_envs=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        venv.step(bad)


def test_bad_construction_names_the_field():
    with pytest.raises(ValueError, match="env name"):
        interop.GridWorldEnv("deep_sea")
    with pytest.raises(ValueError, match="render_mode"):
        interop.GridWorldEnv("dst", render_mode="human")
    with pytest.raises(ValueError, match="num_envs"):
        interop.GridWorldVectorEnv("dst", num_envs=0)
    with pytest.raises(ValueError, match="seed"):
        interop.GridWorldEnv("dst").reset(seed=-3)
    with pytest.raises(ValueError, match="seed"):
        interop.GridWorldVectorEnv("dst", num_envs=2).reset(seed=2**40)
    with pytest.raises(RuntimeError, match="reset"):
        interop.GridWorldEnv("dst").step(0)
