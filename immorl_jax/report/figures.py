"""The reproduction report's figures (matplotlib, the ``report`` extra), drawn from results files.

- ``prediction_error``: per-proposal error of IM-MORL and RM-MORL, mean over runs (Figure 10);
- ``per_preference_medians``: the median scalarized return at each test preference (Figures 11, 13);
- ``hypervolume_bars``: each method's scaled hypervolume, mean ± std (Figures 12, 14);
- ``coverage_sets``: each method's test-phase mean vector returns in objective space, the
  points its hypervolume is measured on;
- ``normalized_scores``: every method's zero-shot and adapted cell scores (0 = a random walk,
  1 = the oracle; SPEC 7), IQM over the (run, preference) cells with its stratified bootstrap
  95 % interval;
- ``performance_profiles``: per (env, condition) the share of a method's cells scoring above
  each threshold, with its 95 % band (Agarwal et al. 2021);
- ``ablation_bars``: an ablation's variants side by side;
- ``robustness_heatmap``: the robustness study's verdict words.

Each function takes ``runs`` (``{(env, method, condition): result}``), a list of results, the
score summaries (``tables.score_summaries``) or the robustness data, and a file path, and
writes one PNG.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from immorl_jax import aggregate
from immorl_jax import methods as registry
from immorl_jax.experiments.compare import MEASURE_LABELS, MEASURES
from immorl_jax.metrics import VERDICTS
from immorl_jax.report.tables import env_order, label, method_order, metric_names


def colour(name: str) -> str:
    """A method's plot colour (its registered one; grey for one this installation lacks)."""
    return registry.get(name).colour if name in registry.names() else "tab:gray"


def _methods(runs, env, condition):
    return method_order({m for e, m, c in runs if e == env and c == condition})


def available() -> bool:
    """True when matplotlib is installed (``pip install "immorl_jax[report]"``)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _plt():
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed, safe in CI and over ssh
    import matplotlib.pyplot as plt

    return plt


def _envs(runs, condition=None):
    present = {e for e, _, c in runs if condition is None or c == condition}
    return env_order(present)


def _save(fig, path: str) -> str:
    import os

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    os.replace(tmp, path)
    return path


def _grid(n: int, width: float = 4.2, height: float = 3.3):
    plt = _plt()
    fig, axes = plt.subplots(1, n, figsize=(width * n, height), squeeze=False)
    return fig, axes[0]


def prediction_error(runs, path: str) -> str:
    """Figure 10: prediction error per proposal (mean over runs), IM-MORL against RM-MORL."""
    predicting = registry.predicting()
    envs = [e for e in _envs(runs, "stationary") if any((e, m, "stationary") in runs for m in predicting)]
    fig, axes = _grid(len(envs))
    for ax, env in zip(axes, envs):
        for m in predicting:
            r = runs.get((env, m, "stationary"))
            if r is None:
                continue
            err = np.asarray(r["records"]["train"]["error"], float)  # (seeds, proposals)
            warm = np.asarray(r["records"]["train"]["warmup"], bool)[0]
            x = np.arange(err.shape[1])[~warm]
            ax.plot(x, np.median(err[:, ~warm], axis=0), label=label(m), color=colour(m))
        ax.set(title=env.upper(), xlabel="proposal (after the warm-up)", ylabel="prediction error, % (median over runs)")
        ax.set_yscale("log")
        ax.legend()
    fig.suptitle("Figure 10: reward-prediction error during training")
    return _save(fig, path)


def per_preference_medians(runs, condition: str, path: str) -> str:
    """Figures 11 / 13: median scalarized return at each test preference, mean over runs."""
    envs = _envs(runs, condition)
    fig, axes = _grid(len(envs))
    for ax, env in zip(axes, envs):
        methods = _methods(runs, env, condition)
        width = 0.8 / max(1, len(methods))
        for i, m in enumerate(methods):
            med = np.asarray(runs[env, m, condition]["per_preference_median"], float)  # (seeds, T)
            x = np.arange(med.shape[1])
            ax.bar(x + (i - (len(methods) - 1) / 2) * width, med.mean(0), width, label=label(m), color=colour(m))
        ax.set(title=env.upper(), xlabel="test preference", ylabel="median scalarized return (mean over runs)")
        ax.legend(fontsize="small")
    number = 11 if condition == "stationary" else 13
    fig.suptitle(f"Figure {number}: median reward per test preference, {condition}")
    return _save(fig, path)


def hypervolume_bars(runs, condition: str, path: str) -> str:
    """Figures 12 / 14: scaled hypervolume per method, mean ± std over runs."""
    envs = _envs(runs, condition)
    fig, axes = _grid(len(envs), width=3.4)
    for ax, env in zip(axes, envs):
        methods = _methods(runs, env, condition)
        hv = [np.asarray(runs[env, m, condition]["metrics"]["hypervolume"], float) for m in methods]
        ax.bar([label(m) for m in methods], [h.mean() for h in hv],
               yerr=[h.std(ddof=1) if h.size > 1 else 0 for h in hv], capsize=3,
               color=[colour(m) for m in methods])
        ax.set(title=env.upper(), ylabel="hypervolume (scaled to [0, 1])", ylim=(0, 1))
        ax.tick_params(axis="x", labelrotation=30)
    number = 12 if condition == "stationary" else 14
    fig.suptitle(f"Figure {number}: hypervolume, {condition}")
    return _save(fig, path)


def coverage_sets(runs, condition: str, path: str) -> str:
    """Each method's test-phase points (mean vector return per test preference, every run; the
    points of SPEC 7's hypervolume) in objective space: its first two objectives (the third,
    where there is one, as marker size)."""
    envs = _envs(runs, condition)
    fig, axes = _grid(len(envs), width=4.4, height=3.8)
    for ax, env in zip(axes, envs):
        names = None
        for m in _methods(runs, env, condition):
            r = runs.get((env, m, condition))
            if r is None:
                continue
            names = r["objective_names"]
            pts = np.asarray(r["records"]["test"]["vector_return"], float).reshape(-1, len(names))
            size = 14 if pts.shape[1] < 3 else 6 + 30 * (pts[:, 2] - pts[:, 2].min()) / (np.ptp(pts[:, 2]) + 1e-9)
            ax.scatter(pts[:, 0], pts[:, 1], s=size, alpha=0.5, label=label(m), color=colour(m))
        if names:
            extra = f" (size: {names[2]})" if len(names) > 2 else ""
            ax.set(title=env.upper() + extra, xlabel=names[0], ylabel=names[1])
        ax.legend(fontsize="small")
    fig.suptitle(f"Coverage sets in objective space: test-phase mean returns, {condition}")
    return _save(fig, path)


def ablation_bars(results: Sequence[dict], title: str, path: str) -> str:
    """An ablation's variants: each metric's mean ± std over runs, one panel per metric."""
    metric_label = metric_names()
    names = [m for m in metric_label if all(m in r["metrics"] for r in results)]
    fig, axes = _grid(len(names), width=3.6)
    labels = [r["label"].split("=", 1)[-1] for r in results]
    for ax, m in zip(axes, names):
        vals = [np.asarray(r["metrics"][m], float) for r in results]
        ax.bar(labels, [v.mean() for v in vals], yerr=[v.std(ddof=1) if v.size > 1 else 0 for v in vals], capsize=3)
        ax.set(title=metric_label[m])
        ax.tick_params(axis="x", labelrotation=30)
    fig.suptitle(title)
    return _save(fig, path)


def _conditions(summaries):
    return [c for c in ("stationary", "non-stationary") if any(k[1] == c for k in summaries)]


def _summary_envs(summaries, condition):
    return env_order({e for e, c in summaries if c == condition})


def normalized_scores(summaries, path: str) -> str:
    """Every method's cell scores (SPEC 7; ``summaries`` from ``tables.score_summaries``): the IQM
    over its (run, preference) cells with the stratified bootstrap 95 % interval, one panel per
    (condition, measure), envs side by side; 0 is a random walk, 1 the oracle. No bar where a
    result lacks the values, no panel for a measure none has (``profile_measures``). (The file
    keeps its name, ``normalized_scores.png``, which the README shows.)"""
    conditions = _conditions(summaries)
    measures = profile_measures(summaries)
    plt = _plt()
    fig, axes = plt.subplots(len(conditions), len(measures), figsize=(6.0 * len(measures), 3.4 * len(conditions)),
                             squeeze=False)
    for row, condition in zip(axes, conditions):
        envs = _summary_envs(summaries, condition)
        names = method_order({m for e in envs for m in summaries[e, condition]["aggregates"]})
        width = 0.8 / max(1, len(names))
        for ax, measure in zip(row, measures):
            for i, m in enumerate(names):
                aggs = [summaries[e, condition]["aggregates"].get(m, {}).get(measure) for e in envs]
                x = np.arange(len(envs)) + (i - (len(names) - 1) / 2) * width
                est = np.array([a["iqm"] if a else np.nan for a in aggs])
                err = np.array([[a["iqm"] - a["iqm_ci"][0], a["iqm_ci"][1] - a["iqm"]] if a else [0.0, 0.0] for a in aggs]).T
                ax.bar(x, np.nan_to_num(est), width, yerr=err, capsize=2, label=label(m), color=colour(m))
            ax.axhline(0.0, color="black", lw=0.8)
            ax.axhline(1.0, color="black", lw=0.8, ls="--")
            ax.set_xticks(np.arange(len(envs)), [e.upper() for e in envs])
            ax.set(title=f"{MEASURE_LABELS[measure]}, {condition}", ylabel="IQM score: 0 random walk, 1 oracle")
        row[0].legend(fontsize="small")
    fig.suptitle("Cell scores (v − random) / (oracle − random): IQM over (run, preference) cells, 95 % stratified "
                 "bootstrap interval")
    fig.tight_layout()
    return _save(fig, path)


PROFILE_TAUS = np.linspace(-1.0, 1.25, 91)  # the thresholds of the profiles: a random walk is 0, the optimum 1


def profile_measures(summaries):
    """The measures (``compare.MEASURES``) some result of ``summaries`` has cell scores for: each
    gets a panel of ``normalized_scores`` and a ``performance_profiles`` figure."""
    return [k for k in MEASURES if any(cs[k] is not None for s in summaries.values() for cs in s["cells"].values())]


def performance_profiles(summaries, measure: str, path: str) -> str:
    """Performance profiles (Agarwal et al. 2021; SPEC 7) of one measure's cell scores: per
    (condition, env) panel, each method's share of (run, preference) cells scoring above each
    threshold tau, with its stratified bootstrap 95 % band; degenerate preferences left out as
    in the aggregates."""
    conditions = _conditions(summaries)
    envs = env_order({e for e, _ in summaries})
    plt = _plt()
    fig, axes = plt.subplots(len(conditions), len(envs), figsize=(4.2 * len(envs), 3.3 * len(conditions)), squeeze=False)
    for row, condition in zip(axes, conditions):
        for ax, env in zip(row, envs):
            summ = summaries.get((env, condition))
            if summ is None:
                ax.set_axis_off()
                continue
            for m in method_order(summ["cells"]):
                cells = summ["cells"][m][measure]
                if cells is None:
                    continue
                cells = cells[:, ~np.isnan(cells).any(axis=0)]
                if not cells.size:
                    continue
                band = aggregate.performance_profile_ci(cells, PROFILE_TAUS)
                ax.plot(PROFILE_TAUS, band.estimate, label=label(m), color=colour(m))
                ax.fill_between(PROFILE_TAUS, band.low, band.high, color=colour(m), alpha=0.2, lw=0)
            ax.axvline(0.0, color="black", lw=0.6, ls=":")
            ax.axvline(1.0, color="black", lw=0.6, ls="--")
            ax.set(title=f"{env.upper()}, {condition}", xlabel="score threshold τ", ylabel="share of cells > τ", ylim=(0, 1.02))
        row[0].legend(fontsize="small")
    fig.suptitle(f"Performance profiles of the {MEASURE_LABELS[measure]} cell scores (0 random walk, 1 oracle), "
                 "95 % stratified bootstrap bands")
    fig.tight_layout()
    return _save(fig, path)


# The robustness heatmap's colours: one per verdict word (SPEC 7), grey where the runs are missing.
VERDICT_COLOURS = {"better": "#2166ac", "worse": "#b2182b", "equivalent": "#1b7837", "inconclusive": "#fee08b"}
MISSING_COLOUR = "#cccccc"


def robustness_heatmap(data: dict, path: str) -> str:
    """The robustness study (``experiments.robustness.summary``'s ``data``; SPEC 7's verdicts
    under each open decision): one row per setting, one column per claim and env; each cell
    coloured by its verdict word (``VERDICT_COLOURS``; grey where its runs or values are missing) and
    marked ✓ where the claim holds there (its direction's word), ✗ where it fails."""
    plt = _plt()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    claims = data["claims"]
    settings = list(dict.fromkeys(cell["setting"] for c in claims for cell in c["cells"]))
    envs = list(dict.fromkeys(cell["env"] for c in claims for cell in c["cells"]))
    cols = [(c["name"], e) for c in claims for e in envs]
    grid = np.full((len(settings), len(cols)), np.nan)
    marks = {}
    for j, (name, env) in enumerate(cols):
        claim = next(c for c in claims if c["name"] == name)
        for cell in claim["cells"]:
            if cell["env"] != env or cell.get("verdict") is None:
                continue
            i = settings.index(cell["setting"])
            grid[i, j] = VERDICTS.index(cell["verdict"])
            marks[i, j] = "✓" if cell["holds"] else "✗"
    fig, ax = plt.subplots(figsize=(0.42 * len(cols) + 3.5, 0.3 * len(settings) + 2.6))
    cmap = ListedColormap([VERDICT_COLOURS[w] for w in VERDICTS]).with_extremes(bad=MISSING_COLOUR)
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=-0.5, vmax=len(VERDICTS) - 0.5, aspect="auto")
    for (i, j), m in marks.items():
        dark = VERDICTS[int(grid[i, j])] != "inconclusive"
        ax.text(j, i, m, ha="center", va="center", fontsize=7, color="white" if dark else "black")
    ax.set_yticks(range(len(settings)), settings, fontsize=7)
    ax.set_xticks(range(len(cols)), [f"{n} · {e.upper()}" for n, e in cols], rotation=70, ha="right", fontsize=7)
    for j in range(len(envs), len(cols), len(envs)):
        ax.axvline(j - 0.5, color="white", lw=2)
    handles = [Patch(color=VERDICT_COLOURS[w], label=w) for w in VERDICTS] + [Patch(color=MISSING_COLOUR, label="not testable (runs or values missing)")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.set_title("The paper's claims under every setting: the verdict of IM-MORL against the decisive method "
                 "(✓ the claim holds, ✗ it fails)", fontsize=8)
    return _save(fig, path)
