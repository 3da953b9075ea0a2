"""Experiment 1's API (paper 5.1.1, Table 4) on a short budget, and the metrics it reports."""

import json

import immorl_jax  # noqa: F401
import numpy as np
import pytest

from immorl_jax import metrics
from immorl_jax.experiments import exp1 as e1

# test_experiment2's small budget (200 episodes, 8 proposals of 25, 2 of them warm-up), so the
# IM-MORL training program is the one test_jobs compares against Experiment 2's runs: compiled
# once per session.
from test_experiment2 import SMALL as SHORT  # noqa: E402


@pytest.fixture(scope="module")
def result():
    return e1.experiment1("dst", seeds=3, key=1, **SHORT)


def test_result_has_the_documented_keys(result):
    assert result["env"] == "dst" and result["seeds"] == 3
    for m in ("im-morl", "rm-morl"):
        r = result[m]
        assert len(r["prediction_error"]) == 3 and all(isinstance(x, float) for x in r["prediction_error"])
        assert np.isclose(r["mean"], np.mean(r["prediction_error"]))
        assert len(r["error_curve"]) == 8  # 200 / 25 proposals (Figure 10's x axis)
        assert r["records"]["error"].shape == (3, 8)
        np.testing.assert_allclose(r["prediction_error"], r["records"]["error"][:, 2:].mean(axis=1), rtol=1e-6)
    assert 0.0 <= result["p_value"] <= 1.0
    assert result["paper"] == {"im-morl": (7.6, 2.9), "rm-morl": (38.7, 5.1)}  # SPEC 8
    assert result["config"]["n_episodes"] == 200


def test_table_prints_ours_beside_the_paper(result):
    table = e1.format_table([result])
    assert "7.6 +- 2.9" in table and "38.7 +- 5.1" in table
    assert f"{result['im-morl']['mean']:.1f}" in table


def test_each_method_carries_its_jobs_result_in_the_one_schema(result):
    for m in ("im-morl", "rm-morl"):
        r = result[m]["result"]
        text = json.dumps(r)  # JSON-ready, as jobs.run saves it
        assert "prediction_error" in text and r["method"] == m and r["seeds"] == 3
        assert r["metrics"]["prediction_error"] == result[m]["prediction_error"]
        assert result[m]["records"]["error"].dtype == np.float32  # as computed, read back exactly
        np.testing.assert_array_equal(np.asarray(r["records"]["train"]["error"], np.float32), result[m]["records"]["error"])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(bogus_budget=3), "bogus_budget"),
        (dict(method="im-morl"), "method"),
        (dict(warmup_proposals=500), "warmup_proposals"),
        (dict(n_episodes=-5), "n_episodes"),
        (dict(tau=0.0), "tau"),
        (dict(robustness="sharpe"), "robustness"),
        (dict(seeds=1), "seeds"),
    ],
)
def test_bad_arguments_raise_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        e1.experiment1("dst", **kwargs)


def test_unknown_env_suggests_a_name():
    with pytest.raises(ValueError, match="dst"):
        e1.experiment1("dts")


def test_prediction_error_by_hand():
    err = np.array([[50.0, 10.0, 20.0, 30.0]])
    warm = np.array([[True, False, False, False]])
    assert metrics.prediction_error(err, warm).tolist() == [20.0]  # (10 + 20 + 30) / 3
    with pytest.raises(ValueError, match="post-warm-up"):
        metrics.prediction_error(err, np.ones_like(warm))


def test_welch_p_value_by_hand():
    from scipy import stats

    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 4.0, 6.0, 8.0, 10.0])
    # Hand: means 2.5 and 6, variances 5/3 and 10; se^2 = 5/12 + 2 = 29/12;
    # t = -3.5 / sqrt(29/12); Welch-Satterthwaite df = (29/12)^2 / ((5/12)^2/3 + 2^2/4).
    t = -3.5 / np.sqrt(29 / 12)
    df = (29 / 12) ** 2 / ((5 / 12) ** 2 / 3 + 4 / 4)
    want = 2 * stats.t.sf(abs(t), df)
    assert np.isclose(metrics.welch_t_test(a, b), want, rtol=1e-10)
    assert metrics.welch_t_test([1.0, 1.0], [1.0, 1.0]) == 1.0
    with pytest.raises(ValueError, match="finite"):
        metrics.welch_t_test([1.0, np.nan], [1.0, 2.0])


def test_public_path_works_after_a_plain_import():
    import immorl_jax as ij

    assert ij.experiments.experiment1 is e1.experiment1
    with pytest.raises(AttributeError):
        ij.no_such_module  # noqa: B018
