"""``benchmarks/peers.py``: its scoring rule by hand, its options, and (with the ``peers`` extra
only) one small morl-baselines agent trained on our Gymnasium env and acting by GPI."""

import numpy as np
import pytest

import peers


def test_solved_is_within_one_percent_of_the_oracles_range():
    """``v >= v_oracle - 0.01 (v_oracle - v_random)``, per preference: with oracle 10 and random
    0 the line is 9.9; with oracle 0 and random -100 it is -1."""
    best = np.array([[10.0, 10.0, 0.0, 0.0]])
    rand = np.array([[0.0, 0.0, -100.0, -100.0]])
    value = np.array([[9.9, 9.89, -1.0, -1.01]])
    assert peers.solved_count(value, best, rand).tolist() == [2]
    assert peers.solved_count(np.stack([best[0], rand[0]]), np.stack([best[0]] * 2),
                              np.stack([rand[0]] * 2)).tolist() == [4, 0]


def test_every_env_has_a_gym_id_and_a_budget():
    assert set(peers.BUDGETS) == set(peers.GYM_IDS)
    assert all(b[0] == 1 for b in peers.BUDGETS.values())


@pytest.mark.parametrize("argv, match", [(["--envs", "dts"], "--envs"), (["--methods", "ols"], "--methods"),
                                         (["--seeds", "0"], "--seeds")])
def test_bad_options_fail_before_any_work(argv, match, capsys):
    with pytest.raises(SystemExit):
        peers.main(argv)
    assert match in capsys.readouterr().err


def test_theirs_trains_on_our_env_and_acts_by_gpi():
    pytest.importorskip("morl_baselines")
    agent, n_random = peers.train_theirs("dst", "ols", 2000, 0, peers.LIKE_FOR_LIKE, 0.01)
    assert agent.global_step == 2000 and 1 <= len(agent.policies) <= peers.WEIGHTS
    assert 0 <= n_random <= peers.WEIGHTS
    agent.use_gpi_policy = True
    obs = np.zeros(2, np.int32)
    for w in (np.array([1.0, 0.0]), np.array([0.2, 0.8])):
        assert agent.eval(obs, w) in range(4)


def test_equal_steps_gives_every_env_a_budget_and_ours_the_same_schedule():
    from immorl_jax.experiments.reproduce import equal_steps_budget

    # a tenth per weight, as theirs' timesteps_per_iteration, at the full budget and --quick's
    assert all(equal_steps_budget(e, q) % peers.WEIGHTS == 0 for e in peers.GYM_IDS for q in (False, True))
    cfg = peers._config("gpi-ls", peers.EPISODES_1X, steps=73_600, epsilon=peers.DECAYED)
    assert (cfg.step_budget, cfg.initial_epsilon, cfg.epsilon, cfg.epsilon_decay_steps) == (73_600, 1.0, 0.05, 73_600)
    flat = peers._config("gpi-ls", peers.EPISODES_1X, steps=73_600)
    assert (flat.epsilon, flat.epsilon_decay_steps) == (0.1, None)


def test_the_spread_verdict_reads_theirs_per_seed_range():
    theirs = {"value_sum": {"per_seed": [60.2, 61.4, 119.0]}}
    verdict = lambda mean: peers.spread_verdict({"value_sum": {"mean": mean}}, theirs)  # noqa: E731
    assert [verdict(x) for x in (59.0, 60.2, 100.0, 119.0, 120.0)] == ["below", "within", "within", "within", "above"]


def test_a_run_with_json_keeps_the_rows_of_the_other_budget(tmp_path):
    # an --equal-steps run rewrites the rows at equal steps and keeps the episode-budget ones,
    # an episode-budget run the other way round; the machine entry is always written again
    path = tmp_path / "peers.json"
    path.write_text('[{"budget": "1x", "impl": "ours"}, {"budget": "steps", "impl": "ours"}, {"machine": {}}]')
    assert peers._kept_rows(str(path), equal_steps=True) == [{"budget": "1x", "impl": "ours"}]
    assert peers._kept_rows(str(path), equal_steps=False) == [{"budget": "steps", "impl": "ours"}]
    assert peers._kept_rows(str(tmp_path / "none.json"), equal_steps=True) == []


def test_keep_theirs_needs_the_file_it_reads(capsys):
    # (the usage line names every option, so the test reads the error's own words)
    with pytest.raises(SystemExit):
        peers.main(["--keep-theirs"])
    assert "reads theirs' rows from --json's file" in capsys.readouterr().err


def test_keep_theirs_names_the_row_its_file_lacks(tmp_path, capsys, monkeypatch):
    # a file without theirs' rows (here: none at all) stops at the first pair it cannot read,
    # naming it, before theirs would run; ours' run is stubbed
    monkeypatch.setattr(peers, "run_ours", lambda *a, **k: {"value_sum": {"mean": 0.0}})
    monkeypatch.setattr(peers, "print_row", lambda *a, **k: None)
    monkeypatch.setattr("immorl_jax.use_host_devices", lambda *a: None)  # the session's devices stay
    with pytest.raises(SystemExit):
        peers.main(["--keep-theirs", "--json", str(tmp_path / "absent.json"), "--envs", "dst",
                    "--methods", "gpi-ls"])
    assert "has no row of theirs for ('dst', 'gpi-ls', '1x', '0.1')" in capsys.readouterr().err
