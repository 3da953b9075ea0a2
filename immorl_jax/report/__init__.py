"""The reproduction report: ``render(DIR)`` writes ``DIR/report.md`` and ``DIR/figures/*.png``
from a results folder (``experiments.store``), for every study its manifest names: the paper's
Tables 4-8 beside SPEC 8's numbers with p-values and a verdict per table (SPEC 7's four words),
the cell scores with their aggregates (SPEC 7, docs/scores.md), and each ablation's table. A folder can be rendered again at any time (``immorl-jax report DIR``), also while a
run is still filling it; missing configurations are listed, not guessed.
"""

from __future__ import annotations

import datetime
import os

from immorl_jax.experiments import store
from immorl_jax.report import equal_steps, figures, score_tables, tables

REPORT = "report.md"
DIFFERENCES = (
    "Our numbers need not match the paper's: its layouts, reward scales and several "
    "hyperparameters are unpublished (SPEC 8 and docs/decisions.md), so the "
    "comparison that matters is the ordering of the methods within a table, and whether the "
    "paper's claim about it survives our runs."
)


def _load(out_dir: str, study: dict) -> tuple[list[dict], list[dict]]:
    done, missing = [], []
    for j in study["jobs"]:
        path = store.find(out_dir, j["hash"])
        if path:
            r = store.load(path)
            r["label"] = j["label"]  # a run shared by two studies keeps each study's name for it
            done.append(r)
        else:
            missing.append(j)
    return done, missing


def _settings(results: list[dict], options: dict) -> str:
    r = results[0]
    cfg = r["config"]
    budget = (f"{cfg['n_episodes']} training episodes per run, {cfg['test_preferences']} test preferences x "
              f"{cfg['test_episodes_per_preference']} episodes, {r['seeds']} runs per configuration, key {r['key']}")
    versions = ", ".join(f"{k} {v}" for k, v in r["versions"].items())
    extra = ", ".join(f"{k}={v}" for k, v in options.items() if v not in (None, [], ()))
    return f"- Budget: {budget}.\n- Options: {extra or 'defaults'}.\n- Versions: {versions}."


def _figure(lines: list[str], draw, rel: str, out_dir: str, *args) -> None:
    draw(*args, os.path.join(out_dir, rel))
    lines += [f"![{rel}]({rel})", ""]


def _missing(lines: list[str], missing: list[dict]) -> None:
    if missing:
        lines += [f"**{len(missing)} configuration(s) not run yet:** " +
                  ", ".join(f"{j['env']} {j['method']} {j['condition']}" + (f" [{j['label']}]" if j["label"] else "")
                            for j in missing), ""]


SCORES_TEXT = (
    "The paper's metric runs 250 episodes of S-QL at every test preference, which can wash out "
    "what a method's coverage set held; so each (run, test preference) cell is also scored on two "
    "greedy values (epsilon 0, no learning): *zero-shot*, of the policy the method starts from, "
    "and *adapted*, of its table after the 250 episodes. The cell score is (v − random) / "
    "(oracle − random): 0 is the uniform random policy's exact value on that layout, 1 the "
    "optimum (exact dynamic programming on the layout in force; for SAR a bound, as it sees the "
    "step count), with no floor and no clipping (SPEC 7, docs/scores.md). The aggregates are "
    "Agarwal et al. 2021's, as rliable computes them, over all (run, preference) cells: the "
    "interquartile mean (IQM) with a stratified bootstrap 95 % interval (runs resampled within "
    "each preference), the mean and the optimality gap (the mean shortfall below 1); the "
    "probability of improvement P(X > Y); performance profiles (the share of cells scoring above "
    "each threshold). The paired verdicts test X − Y on each run's run score, the ratio of its "
    "sums over the test preferences, (Σ v − Σ random) / (Σ oracle − Σ random), which a loop at "
    "one preference cannot blow up as it can a cell (every method of run i shares its layout, "
    "moves and test preferences); they are SPEC 7's four words: better, worse, equivalent "
    "(within ±0.05) or inconclusive."
)


EXPERIENCE_TEXT = (
    "A comparison is fair only at equal experience. IM-MORL and RM-MORL spend their warm-up inside "
    "the budget by default, or before it (`warmup_budget=\"outside\"`, the paper's reading: "
    "the `paper-budget` preset); OLS stops when its queue empties and leaves the rest of its "
    "budget unused, unless `ols_remainder=\"refine\"` spends it on its corners; OLS and TLO also "
    "measure each policy with greedy rollouts. Episodes differ in length, so their steps differ "
    "more: the section at equal experience below compares every method at one budget in steps."
)


def _paper_section(out_dir: str, study: dict, draw: bool) -> list[str]:
    results, missing = _load(out_dir, study)
    lines = ["## The paper's experiments", ""]
    _missing(lines, missing)
    # the grid's runs; those at equal steps (labelled) have their own section
    at_equal_steps = [r for r in results if r["label"] in equal_steps.LABELS]
    results = [r for r in results if r["label"] not in equal_steps.LABELS]
    if not results:
        return lines + _equal_steps_section(at_equal_steps)
    runs: dict[tuple, dict] = {(r["env"], r["method"], r["condition"]): r for r in results}
    lines += [_settings(results, study["options"]), "", DIFFERENCES, "",
              ("Table 4 comes from the training phase of Experiment 2's stationary IM-MORL and "
               "RM-MORL runs: the same config and run keys as `experiment1`, hence the same runs."), ""]
    for number, title, table, verdict in tables.paper_tables(runs):
        lines += [f"### {title}", "", table, "", verdict, ""]
        if not draw:
            continue
        if number == 4:
            _figure(lines, figures.prediction_error, "figures/fig10_prediction_error.png", out_dir, runs)
        elif number in (5, 7):
            cond = "stationary" if number == 5 else "non-stationary"
            fig = 11 if number == 5 else 13
            _figure(lines, figures.per_preference_medians, f"figures/fig{fig}_per_preference_medians_{cond}.png",
                    out_dir, runs, cond)
        else:
            cond = "stationary" if number == 6 else "non-stationary"
            fig = 12 if number == 6 else 14
            _figure(lines, figures.hypervolume_bars, f"figures/fig{fig}_hypervolume_{cond}.png", out_dir, runs, cond)
            _figure(lines, figures.coverage_sets, f"figures/coverage_sets_{cond}.png", out_dir, runs, cond)
    used = tables.experience_table(runs)
    if used:
        lines += ["### Experience: the episodes each method's training used", "", EXPERIENCE_TEXT, "", used, ""]
    summaries = score_tables.score_summaries(runs)
    quality = score_tables.quality_tables(runs, summaries)
    if quality:
        lines += ["## What the coverage sets are worth: cell scores between a random walk (0) and the oracle (1)", "",
                  SCORES_TEXT, ""]
        for title, table in quality:
            lines += [f"### {title}", "", table, ""]
        if draw:
            _figure(lines, figures.normalized_scores, "figures/normalized_scores.png", out_dir, summaries)
            for measure in figures.profile_measures(summaries):
                _figure(lines, figures.performance_profiles, f"figures/performance_profiles_{measure}.png", out_dir,
                        summaries, measure)
    return lines + _equal_steps_section(at_equal_steps)


def _equal_steps_section(results: list[dict]) -> list[str]:
    table = equal_steps.equal_steps_table(results)
    if table is None:
        return []
    return ["## At equal experience: every method at one budget in environment steps", "", equal_steps.TEXT, "",
            table, ""]


def _ablation_section(out_dir: str, name: str, study: dict, draw: bool) -> list[str]:
    from immorl_jax.experiments.ablations import ABLATIONS

    results, missing = _load(out_dir, study)
    ab = ABLATIONS.get(name)
    lines = [f"## Ablation: {name}", "", (f"{ab.doc if ab else ''}; {study['options'].get('method', '')} on "
                                          f"{study['options'].get('env', '').upper()}, {study['options'].get('condition', '')}."), ""]
    _missing(lines, missing)
    if not results:
        return lines
    base = study["options"].get("baseline_label")
    idx = next((i for i, r in enumerate(results) if r["label"] == base), 0)
    lines += [_settings(results, study["options"]), "", tables.ablation_table(results, idx), "",
              f"p-values: Welch, against `{results[idx]['label']}`."
              + (" All variants ran as one compiled program." if ab and ab.traced else ""), ""]
    if draw:
        _figure(lines, figures.ablation_bars, f"figures/ablation_{name}.png", out_dir, results, f"Ablation: {name}")
    return lines


ROBUSTNESS_TEXT = (
    "Each claim of the paper, judged run by run (paired tests; `experiments.claims`) in every env, "
    "under each setting of the decisions the paper leaves open, varied one at a time from our "
    "defaults (`default`) and from the paper's literal budget (`paper-budget`: the 200-proposal "
    "warm-up before the 2,500 training episodes, 100 episodes per proposal, the predictor's "
    "learning rate 0.09, Eq. 4 on the raw returns, OLS spending its whole budget). Each claim is "
    "judged on the paper's metric and on the zero-shot and adapted cell scores. Each comparison "
    "gets one of SPEC 7's four words: better / worse (the paired 95 % t interval of IM-MORL minus "
    "the other method excludes 0), equivalent (a paired TOST within the claim's margin) or "
    "inconclusive; \"above\" needs better, \"below\" worse and \"on par\" equivalent against "
    "every method. A cell gives the word of the decisive comparison, whether the claim holds, the "
    "decisive paired difference (IM-MORL minus the named method), its 95 % bootstrap interval and "
    "p (t / Wilcoxon)."
)


def _robustness_section(out_dir: str, study: dict, draw: bool) -> list[str]:
    from immorl_jax.experiments import robustness

    results, missing = _load(out_dir, study)
    lines = ["## Robustness: the paper's claims under every decision it leaves open", "", ROBUSTNESS_TEXT, ""]
    _missing(lines, missing)
    if not results:
        return lines
    data = robustness.summary(results)
    store.write_json(os.path.join(out_dir, robustness.SUMMARY), data)
    lines += [_settings(results, study["options"]), f"- The verdicts as data: `{robustness.SUMMARY}`.", ""]
    if draw:
        _figure(lines, figures.robustness_heatmap, "figures/robustness.png", out_dir, data)
    lines += ["### Verdicts", ""] + [f"- **{c['name']}** (margin {c['margin']}): {c['verdict']}" for c in data["claims"]] + [""]
    for c in data["claims"]:
        lines += [f"### {tables.claim_title(c)}", "", tables.robustness_table(c), ""]
    return lines


def render(out_dir: str, *, draw: bool = True) -> str:
    """Writes ``out_dir/report.md`` (and, with matplotlib and ``draw``, its figures); returns its path.

    The report sets our paper Tables 4-8 beside the paper's numbers (SPEC 8), with the verdicts
    of SPEC 7.

    Raises:
        ValueError: ``out_dir`` holds no results manifest.
    """
    manifest = store.read_manifest(out_dir)
    if not manifest["studies"]:
        raise ValueError(f"DIR={out_dir!r} holds no results (no {store.MANIFEST}); run `immorl-jax reproduce --out DIR` first")
    lines = ["# immorl_jax: reproduction report", "",
             f"Rendered {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')} from `{store.runs_dir(out_dir)}`.", ""]
    if draw and not figures.available():
        draw = False
        lines += ["*(No figures: install matplotlib, `pip install \"immorl_jax[report]\"`, then `immorl-jax report DIR`.)*", ""]
    studies = manifest["studies"]
    if "paper" in studies:
        lines += _paper_section(out_dir, studies["paper"], draw)
    if "robustness" in studies:
        lines += _robustness_section(out_dir, studies["robustness"], draw)
    for study in sorted(s for s in studies if s.startswith("ablation/")):
        lines += _ablation_section(out_dir, study.split("/", 1)[1], studies[study], draw)
    path = os.path.join(out_dir, REPORT)
    store.atomic_write(path, "\n".join(lines))
    return path
