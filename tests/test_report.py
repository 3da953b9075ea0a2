"""The report (immorl_jax.report): tables, verdicts and figures from hand-made results.

The per-seed metrics below are chosen by hand so that each verdict is decided by the data
(means far apart with small spread, or equal): a verdict that came out otherwise would be a
bug in the verdict, not a borderline p-value.
"""

import os
import re
import zlib

import numpy as np
import pytest

from immorl_jax import report
from immorl_jax.experiments import store
from immorl_jax.report import tables

SEEDS, T, P = 4, 3, 6


def fake(env, method, condition, level, digest, m=2):
    """A result shaped like jobs.summarize's, every metric ``level`` plus small noise."""
    rng = np.random.default_rng(zlib.crc32(f"{env} {method} {condition}".encode()))
    noise = lambda: (level + 0.01 * rng.standard_normal(SEEDS)).tolist()  # noqa: E731
    metrics = {"sum_of_medians": noise(), "hypervolume": noise(), "expected_utility": noise()}
    train = {}
    if method in ("im-morl", "rm-morl"):
        metrics["prediction_error"] = noise()
        train = {"error": np.full((SEEDS, P), level).tolist(), "warmup": [[True, True] + [False] * (P - 2)] * SEEDS}
    return {
        "schema": store.SCHEMA, "hash": digest, "label": "", "env": env, "method": method, "condition": condition,
        "seeds": SEEDS, "key": 0, "config": {"n_episodes": 250, "test_preferences": T, "test_episodes_per_preference": 25},
        "objective_names": ["a", "b", "c"][:m], "versions": {"jax": "x"}, "seconds": {"group": 1.0, "group_size": 1},
        "metrics": metrics,
        "mean": {k: float(np.mean(v)) for k, v in metrics.items()},
        "std": {k: float(np.std(v, ddof=1)) for k, v in metrics.items()},
        "per_preference_median": np.full((SEEDS, T), level).tolist(),
        "records": {"train": train, "test": {"vector_return": rng.random((SEEDS, T, m)).tolist()}, "held": {}},
    }


class _Job:  # what store.record_study reads from a job
    def __init__(self, r):
        self.hash, self.env, self.label = r["hash"], r["env"], r["label"]
        self.config = type("cfg", (), {"method": r["method"], "condition": r["condition"]})


def write_study(tmp_path, levels, missing=()):
    """Saves fake results for ``levels[(env, method, condition)]`` and a manifest naming them
    (and ``missing`` ones that were never run)."""
    out = str(tmp_path)
    results = [fake(*k, level=v, digest=f"{i:012x}") for i, (k, v) in enumerate(levels.items())]
    for r in results:
        store.save(out, r)
    ghosts = [fake(*k, level=0, digest=f"f{i:011x}") for i, k in enumerate(missing)]
    store.record_study(out, "paper", [_Job(r) for r in results + ghosts], {"quick": True})
    return out


def runs(levels):
    return {k: fake(*k, level=v, digest="0" * 12) for k, v in levels.items()}


def test_table4_verdicts():
    # DST: IM far below RM (holds); RG: IM far above (fails)
    levels = {("dst", "im-morl", "stationary"): 10, ("dst", "rm-morl", "stationary"): 40,
              ("rg", "im-morl", "stationary"): 40, ("rg", "rm-morl", "stationary"): 10}
    text, holds = tables.table4(runs(levels))
    assert holds == {"dst": True, "rg": False}
    assert re.search(r"\| DST \| 10\.0+ ± 0\.\d+ \| 40\.0+ ± 0\.\d+ \|", text), text
    assert "7.60 ± 2.90 | 38.7 ± 5.1" in text  # the paper's DST row (SPEC 8)
    verdict = tables._verdict(4, holds)
    assert "holds in part" in verdict and "it holds on DST" in verdict and "it fails on RG" in verdict


@pytest.mark.parametrize("condition, im, expected", [
    ("stationary", 5.0, True),  # equal to both baselines: on par
    ("stationary", 1.0, False),  # far below both: not on par
    ("non-stationary", 9.0, True),  # far above both: ahead
    ("non-stationary", 5.0, False),  # equal: not ahead
])
def test_experiment2_verdicts(condition, im, expected):
    levels = {("sar", "ols", condition): 5.0, ("sar", "tlo", condition): 5.0, ("sar", "im-morl", condition): im}
    _, holds = tables.table_exp2(runs(levels), condition, "hypervolume")
    assert holds == {"sar": expected}


def test_the_report_has_every_table_figure_and_missing_run(tmp_path):
    levels = {(e, m, c): 5.0 for e in ("dst", "rg") for m in ("ols", "tlo", "im-morl", "rm-morl")
              for c in ("stationary", "non-stationary")}
    out = write_study(tmp_path, levels, missing=[("sar", "ols", "stationary")])
    text = open(report.render(out)).read()
    for n in (4, 5, 6, 7, 8):
        assert f"### Table {n}:" in text
    assert "1 configuration(s) not run yet:** sar ols stationary" in text
    pngs = sorted(os.listdir(os.path.join(out, "figures")))
    assert pngs == sorted([
        "fig10_prediction_error.png", "fig11_per_preference_medians_stationary.png",
        "fig12_hypervolume_stationary.png", "fig13_per_preference_medians_non-stationary.png",
        "fig14_hypervolume_non-stationary.png", "coverage_sets_stationary.png", "coverage_sets_non-stationary.png",
    ])
    for p in pngs:
        assert f"(figures/{p})" in text
        with open(os.path.join(out, "figures", p), "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_report_without_matplotlib_says_how_to_get_figures(tmp_path, monkeypatch):
    out = write_study(tmp_path, {("dst", "tlo", "stationary"): 1.0})
    monkeypatch.setattr(report.figures, "available", lambda: False)
    text = open(report.render(out)).read()
    assert "No figures: install matplotlib" in text and not os.path.exists(os.path.join(out, "figures"))
    assert "### Table 5:" in text  # the tables need nothing extra


def test_an_empty_folder_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no results"):
        report.render(str(tmp_path))
