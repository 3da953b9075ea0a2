"""The report (immorl_jax.report): tables, verdicts and figures from hand-made results.

The per-seed metrics below are chosen by hand so that each verdict is decided by the data
(means far apart with small spread, or equal): a verdict that came out otherwise would be a
bug in the verdict, not a borderline p-value. The cell-score tables are checked against
``immorl_jax.aggregate`` (itself checked against rliable) on cells computed here by hand.
"""

import os
import re
import zlib

import numpy as np
import pytest

from immorl_jax import aggregate, report
from immorl_jax.experiments import compare, store
from immorl_jax.report import score_tables, tables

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
    text, judged = tables.table4(runs(levels))
    assert {e: (j.verdict, j.holds) for e, j in judged.items()} == {"dst": ("better", True), "rg": ("worse", False)}
    assert re.search(r"\| DST \| 10\.0+ ± 0\.\d+ \| 40\.0+ ± 0\.\d+ \|", text), text
    assert re.search(r"\| DST \|[^\n]*, p [^|]*: \*\*better\*\* \|", text), text  # the word beside the paired cell
    assert "7.60 ± 2.90 | 38.7 ± 5.1" in text  # the paper's DST row (SPEC 8)
    verdict = tables._verdict(4, judged)
    assert "holds in part" in verdict and "it holds on DST" in verdict and "it fails on RG" in verdict
    assert "DST: **better** vs RM-MORL (margin 5.00), holds; RG: **worse** vs RM-MORL (margin 5.00), fails" in verdict
    assert "margin ±5 percentage points" in verdict


@pytest.mark.parametrize("condition, im, word, expected", [
    # noise sd 0.01 a method, 4 runs: a difference's 90 % interval is about +-0.02, inside +-0.05
    ("stationary", 5.0, "equivalent", True),  # equal to both baselines: on par
    ("stationary", 1.0, "worse", False),  # far below both: not on par
    ("non-stationary", 9.0, "better", True),  # far above both: ahead
    ("non-stationary", 5.0, "equivalent", False),  # equal: not ahead
])
def test_experiment2_verdicts(condition, im, word, expected):
    levels = {("sar", "ols", condition): 5.0, ("sar", "tlo", condition): 5.0, ("sar", "im-morl", condition): im}
    text, judged = tables.table_exp2(runs(levels), condition, "hypervolume")
    assert {e: (j.verdict, j.holds) for e, j in judged.items()} == {"sar": (word, expected)}
    assert all(t["verdict"] == word for t in judged["sar"].tests.values())
    assert text.count(f": **{word}** |") == 2  # the word beside both paired cells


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


# ------------------------------------------------------------------ cell scores (SPEC 7)
PREFS = [[0.5, 0.5], [0.2, 0.8], [0.8, 0.2]]


def scored_fake(method, condition, zero, adapted=None, digest="0" * 12):
    """``fake`` with the values the cell scores need: DST's bounds, the oracle at 10 and the
    random walk at 0 at every (run, preference), so a cell's score is its value / 10; the
    adapted values if given (else none: a file from before them)."""
    r = fake("dst", method, condition, 5.0, digest)
    r.update(objective_bounds=[[-100.0, 0.0], [-1.0, 124.0]], test_preferences=PREFS,
             per_preference_zero_shot=np.asarray(zero, float).tolist(),
             oracle={k: np.full((SEEDS, T), 10.0).tolist() for k in ("zero_shot", "adaptation", "adapted")},
             random={k: np.zeros((SEEDS, T)).tolist() for k in ("zero_shot", "adapted")})
    r["oracle"].update(zero_shot_sum=[30.0] * SEEDS, adaptation_sum=[30.0] * SEEDS)
    r["random"]["zero_shot_sum"] = [0.0] * SEEDS
    if adapted is not None:
        r["adapted"] = {"value": np.asarray(adapted, float).tolist()}
    return r


ZERO = {  # (SEEDS, T) zero-shot values; score = value / 10
    "im-morl": [[10.0, 5.0, 8.0], [9.0, -20.0, 7.0], [10.0, 6.0, 4.0], [2.0, 10.0, 9.0]],
    "ols": [[4.0, 5.0, 6.0], [7.0, 3.0, 5.0], [6.0, 6.0, 2.0], [1.0, 8.0, 5.0]],
    "null": [[0.0] * T] * SEEDS,
}


def test_the_score_tables_equal_the_aggregate_module():
    rs = {("dst", m, "stationary"): scored_fake(m, "stationary", z, adapted=np.asarray(z) / 2) for m, z in ZERO.items()}
    quality = dict(score_tables.quality_tables(rs))
    zero = quality["Zero-shot cell scores: the greedy value of the start policies (no learning)"]
    cells = {m: np.asarray(z) / 10.0 for m, z in ZERO.items()}  # (v - 0) / (10 - 0), by hand
    ci = aggregate.stratified_bootstrap_ci(cells["im-morl"], "iqm")
    row = next(line for line in zero.splitlines() if line.startswith("| DST | stationary | IM-MORL |"))
    mean_, gap = aggregate.mean(cells["im-morl"]), aggregate.optimality_gap(cells["im-morl"])
    # sums over the preferences: 23, -4, 20, 21 -> mean 15, std sqrt(486 / 3) = 12.73 (by hand;
    # halved for the adapted values: 7.50 ± 6.36); 1 cell below 0,
    # 1 outside +-1.5 (the -2.0)
    assert row == (f"| DST | stationary | IM-MORL | 15.0 ± 12.7 | {ci.estimate:.2f} [{ci.low:.2f}, {ci.high:.2f}] | "
                   f"{mean_:.2f} | {gap:.2f} | 1 of 12 | 1 | – |")  # no value vectors: loops unknown
    assert "| DST | stationary | oracle | 30.0 ± 0.0 | 1 | 1 | 0 | | | |" in zero
    assert "| DST | stationary | random walk | 0.000 ± 0.000 | 0 | 0 | 1 | | | |" in zero
    assert "null | 0.000 ± 0.000 | 0.00 [0.00, 0.00] | 0.00 | 1.00 | 0 of 12 | 0 | – |" in zero
    assert "Degenerate cells" in zero and ": 0." in zero
    adapted = quality["Adapted cell scores: the greedy value after the 250 episodes of continued learning"]
    a_ci = aggregate.stratified_bootstrap_ci(cells["im-morl"] / 2, "iqm")
    assert f"| DST | stationary | IM-MORL | 7.50 ± 6.36 | {a_ci.estimate:.2f} [{a_ci.low:.2f}, {a_ci.high:.2f}] |" in adapted
    # the probability of improvement, P(IM-MORL > OLS) and its interval, from the same cells
    poi = aggregate.probability_of_improvement_ci(cells["im-morl"], cells["ols"])
    pairs = quality["Probability of improvement and paired verdicts between methods, on the cell scores"]
    row = next(line for line in pairs.splitlines() if line.startswith("| DST | stationary | IM-MORL vs OLS |"))
    assert f"| {poi.estimate:.2f} [{poi.low:.2f}, {poi.high:.2f}] |" in row
    # the paired verdict on the run means: IM-MORL - OLS per run, by hand, 0.767 - 0.5,
    # -0.133 - 0.5, 0.667 - 0.467, 0.7 - 0.467 = 0.267, -0.633, 0.2, 0.233 (mean +0.017, sd 0.43):
    # the 95 % interval holds 0, the 90 % one reaches past +-0.05; halved for the adapted values
    assert row.endswith("| inconclusive (+0.02) | " + f"{poi.estimate:.2f} [{poi.low:.2f}, {poi.high:.2f}]"
                        + " | inconclusive (+0.01) |")
    assert "| DST | stationary | IM-MORL vs null |" in pairs  # every pair
    losses = quality["Utility loss against the exact coverage set (stationary)"]
    assert "| DST | stationary | every method | – | – |" in losses  # no coverage set in these results


def test_the_peers_section_sets_the_peers_beside_the_proposed_method():
    # GPI-LS given OLS's hand-made values: its IQM, P(IM-MORL > GPI-LS) and the paired verdict
    # are the ones computed by hand above for OLS, from the same cells
    zero = {"im-morl": ZERO["im-morl"], "gpi-ls": ZERO["ols"], "null": ZERO["null"]}
    rs = {("dst", m, "stationary"): scored_fake(m, "stationary", z, adapted=np.asarray(z) / 2) for m, z in zero.items()}
    quality = dict(score_tables.quality_tables(rs))
    [title] = [t for t in quality if t.startswith("Today's peers")]
    assert title == "Today's peers beside IM-MORL: the cell scores of GPI-LS"
    [row] = [line for line in quality[title].splitlines() if line.startswith("| DST |")]
    cells = {m: np.asarray(z) / 10.0 for m, z in zero.items()}
    peer_ci = aggregate.stratified_bootstrap_ci(cells["gpi-ls"], "iqm")
    poi = aggregate.probability_of_improvement_ci(cells["im-morl"], cells["gpi-ls"])
    im = aggregate.stratified_bootstrap_ci(cells["im-morl"], "iqm").estimate
    assert row.startswith(f"| DST | stationary | GPI-LS | {peer_ci.estimate:.2f} [{peer_ci.low:.2f}, {peer_ci.high:.2f}] | "
                          f"{im:.2f} | {poi.estimate:.2f} [{poi.low:.2f}, {poi.high:.2f}] | inconclusive (+0.02) |")
    assert row.endswith("| inconclusive (+0.01) | – |")  # no slots recorded in these results
    # the slots its set holds, counted over runs by hand: 3 runs with one policy, 1 with two
    rs[("dst", "gpi-ls", "stationary")]["records"]["held"] = {"mask": [[1, 0, 0], [1, 0, 0], [0, 1, 1], [1, 0, 0]]}
    quality = dict(score_tables.quality_tables(rs))
    [row] = [line for line in quality[title].splitlines() if line.startswith("| DST |")]
    assert row.endswith("| inconclusive (+0.01) | 1: 3, 2: 1 |")
    # no peer, no section
    assert not [t for t in dict(score_tables.quality_tables({k: v for k, v in rs.items() if k[1] != "gpi-ls"}))
                if t.startswith("Today's peers")]


def test_results_without_the_adapted_values_render_with_dashes(tmp_path):
    out = str(tmp_path)
    results = [scored_fake(m, c, z, digest=f"{i:012x}")
               for i, (m, c, z) in enumerate((m, c, z) for m, z in ZERO.items() for c in ("stationary", "non-stationary"))]
    for r in results:
        store.save(out, r)
    store.record_study(out, "paper", [_Job(r) for r in results], {})
    with open(report.render(out), encoding="utf-8") as f:
        text = f.read()
    assert "### Adapted cell scores" in text and "| DST | non-stationary | IM-MORL | – | – | – | – | – | – | – |" in text
    assert "a results file written before the adapted greedy values were recorded" in text
    assert "| DST | non-stationary | every method | – | – |" in text.split("### Utility loss", 1)[1]  # non-stationary
    figs = os.listdir(os.path.join(out, "figures"))
    assert "normalized_scores.png" in figs and "performance_profiles_zero_shot.png" in figs
    assert "performance_profiles_adapted.png" not in figs  # nothing to draw


def test_the_trade_off_line_counts_layouts_with_two_or_more_points():
    # hand-made: two DST runs with 2 and 1 coverage-set points, one RG run with 3
    from immorl_jax.report import score_tables

    runs = {("dst", "ols", "stationary"): {"coverage_set": [[[0, 1], [1, 0]], [[1, 1]]], "config": {"layout": "random"}},
            ("dst", "ols", "non-stationary"): {"coverage_set": None, "config": {"layout": "random"}},
            ("rg", "tlo", "stationary"): {"coverage_set": [[[0, 1], [1, 0], [0.6, 0.6]]], "config": {"layout": "canonical"}}}
    line = score_tables.trade_off_line(runs)
    assert "DST 1 of 2 (random layouts; 1 points: 1, 2 points: 1)" in line
    assert "RG 1 of 1 (canonical layouts; 3 points: 1)" in line
    assert score_tables.trade_off_line({("dst", "ols", "stationary"): {"coverage_set": None, "config": {}}}) == ""


def test_the_score_notes_read_as_a_researcher_reads_them():
    rs = {("dst", m, c): scored_fake(m, c, z, adapted=np.asarray(z) / 2)
          for m, z in ZERO.items() for c in ("stationary", "non-stationary")}
    quality = dict(score_tables.quality_tables(rs))
    zero = quality["Zero-shot cell scores: the greedy value of the start policies (no learning)"]
    # the smallest gap per env: oracle - random = 10 at every cell, over the largest return range
    # of PREFS (w . hi - w . lo with scored_fake's bounds, time in [-100, -1], treasure in
    # [0, 124]), by hand: 0.2 * 99 + 0.8 * 124 = 119
    ranges = [w[0] * 99.0 + w[1] * 124.0 for w in PREFS]
    assert f"per env: DST {10.0 / max(ranges):.3g} " in zero
    # no method's optimality gap is above 1 here (null's is exactly 1: its cells are the random walk's)
    assert "optimality gap above 1" not in zero
    # a method below the random walk at every cell (value -50: score -5, gap 1 - (-5) = 6)
    worse = {**rs, ("dst", "tlo", "stationary"): scored_fake("tlo", "stationary", np.full((SEEDS, T), -50.0))}
    zero = dict(score_tables.quality_tables(worse))["Zero-shot cell scores: the greedy value of the start policies (no learning)"]
    assert "| 6.00 |" in next(line for line in zero.splitlines() if line.startswith("| DST | stationary | TLO |"))
    assert "An optimality gap above 1 means" in zero
    # no result holds a coverage set: one line per (env, condition), not a row of dashes per method
    losses = quality["Utility loss against the exact coverage set (stationary)"]
    assert "| DST | non-stationary | every method | – | – |" in losses
    assert "| DST | non-stationary | IM-MORL |" not in losses


def test_looping_cells_are_counted_from_the_time_objective():
    # DST's time objective (0) pays -1 a step, the cap is 100 steps: a greedy policy whose
    # rollouts all reach the cap has mean time return -100 there (by hand); -99 ended a step
    # before it. Two looping zero-shot cells, one looping adapted cell.
    z = scored_fake("ols", "stationary", ZERO["ols"], adapted=np.asarray(ZERO["ols"]) / 2)
    vec = np.zeros((SEEDS, T, 2))
    vec[..., 0] = -12.0
    vec[0, 1, 0] = vec[2, 0, 0] = -100.0
    vec[1, 1, 0] = -99.0
    z["records"]["test"] = {"zero_shot_vector": vec.tolist()}
    adapted = np.full((SEEDS, T, 2), -5.0)
    adapted[0, 2, 0] = -100.0
    z["adapted"]["vector"] = adapted.tolist()
    assert compare.looping_cells(z, "zero_shot").sum() == 2
    assert compare.looping_cells(z, "adapted").sum() == 1
    quality = dict(score_tables.quality_tables({("dst", "ols", "stationary"): z}))
    row = next(line for line in quality["Zero-shot cell scores: the greedy value of the start policies (no learning)"]
               .splitlines() if line.startswith("| DST | stationary | OLS |"))
    assert row.endswith("| 2 |")
    # RG pays nothing a step: a loop cannot be told from its returns
    assert compare.looping_cells({**z, "env": "rg"}, "zero_shot") is None
