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
score summaries (``score_tables.score_summaries``) or the robustness data, and a file path, and
writes one PNG.
"""

from __future__ import annotations

import functools
import gc
import os
import textwrap
import weakref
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


def _drawing(draw):
    """A figure function run with the cyclic garbage collector paused: building and drawing a
    figure makes tens of thousands of small objects, enough to set off full collections, and each
    of those walks every object the process holds (the loaded results, JAX's modules): about a
    sixth of the figures' time. The figure's own cycles are collected after it, as usual."""

    @functools.wraps(draw)
    def run(*args, **kwargs):
        enabled = gc.isenabled()
        gc.disable()
        try:
            return draw(*args, **kwargs)
        finally:
            if enabled:
                gc.enable()

    return run


def _envs(runs, condition=None):
    present = {e for e, _, c in runs if condition is None or c == condition}
    return env_order(present)


# Figures whose extent is not known in advance (the robustness heatmap: its setting names and
# columns vary) are cropped to what they draw, as ``bbox_inches="tight"`` does; it lays the figure
# out once more before drawing it, so the others get fixed margins instead (``_panels``).
_CROP: "weakref.WeakSet" = weakref.WeakSet()


def _save(fig, path: str) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp.png"
    # zlib level 1: a quarter of the level-6 default's encoding time, the files about a fifth larger
    fig.savefig(tmp, dpi=110, bbox_inches="tight" if fig in _CROP else None, pil_kwargs={"compress_level": 1})
    _plt().close(fig)
    os.replace(tmp, path)
    return path


# The fixed margins, in inches (10 pt text is about 0.14 in high and 0.08 in a character wide):
# left of every panel its tick labels and a two-line axis label, above it its title (and the
# figure's title above the top row), below it its tick labels and axis label. Fixed margins let
# savefig draw each figure once, where tight_layout or a tight bounding box lay it out first.
LEFT, TOP, BOTTOM, TITLE, RIGHT = 0.95, 0.62, 0.62, 0.34, 0.15


def _legend_width(labels) -> float:
    """Inches for a figure legend of ``labels`` in the small font (handle, gap, the longest label)."""
    return 0.6 + 0.085 * max((len(t) for t in labels), default=0)


def _panels(rows: int, cols: int, width: float, height: float, *, bottom: float = BOTTOM, legend=()):
    """A figure of ``rows`` x ``cols`` panels, each ``width`` x ``height`` inches with its margins,
    and room on the right for a figure legend of ``legend`` (labels) when there are any."""
    plt = _plt()
    room = _legend_width(legend) if legend else 0.0
    aw, ah = width - LEFT, height - bottom - TITLE
    w = cols * width + RIGHT + room
    h = rows * height + TOP - TITLE
    # A title at a set height (just above its panel, where the default puts it without ticks on
    # top) spares each draw a search through the panel's tick labels for a place to put it.
    with plt.rc_context({"axes.titley": 1.0}):
        fig = plt.figure(figsize=(w, h))
        axes = fig.subplots(rows, cols, squeeze=False, gridspec_kw={
            "left": LEFT / w, "right": 1 - (RIGHT + room) / w, "top": 1 - TOP / h, "bottom": bottom / h,
            "wspace": LEFT / aw, "hspace": (bottom + TITLE) / ah})
    return fig, axes


def _grid(n: int, width: float = 4.2, height: float = 3.3, **kw):
    fig, axes = _panels(1, n, width, height, **kw)
    return fig, axes[0]


def _figure_legend(fig, axes) -> None:
    """One legend for the whole figure, right of its panels (room made by ``_panels(legend=...)``),
    with every label of any panel once: a method keeps its colour in every panel."""
    handles = {}
    for ax in np.ravel(axes):
        for h, t in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(t, h)
    if handles:
        top = 1 - TOP / fig.get_figheight()
        left = 1 - (_legend_width(handles) + RIGHT) / fig.get_figwidth()
        fig.legend(list(handles.values()), list(handles), loc="upper left", bbox_to_anchor=(left, top),
                   fontsize="small", frameon=False, borderaxespad=0.0)


# The figure title's font (matplotlib's "large", 12 pt): inches a character wide, a line high.
TITLE_CHAR, TITLE_LINE = 0.1, 0.22


def _suptitle(fig, text: str) -> None:
    """The figure's title, wrapped to the figure's width; each line past the first makes the
    figure that much taller at the top, its panels and legend keeping their inches."""
    width, height = fig.get_figwidth(), fig.get_figheight()
    lines = textwrap.wrap(text, max(20, int((width - 0.3) / TITLE_CHAR)))
    extra = (len(lines) - 1) * TITLE_LINE
    if extra and fig.axes and fig.axes[0].get_subplotspec() is not None:
        anchors = [lg.get_bbox_to_anchor().x0 / fig.bbox.width for lg in fig.legends]  # before the resize
        grid = fig.axes[0].get_subplotspec().get_gridspec()
        top, bottom = (1 - grid.top) * height + extra, grid.bottom * height  # inches
        fig.set_figheight(height + extra)
        grid.update(top=1 - top / (height + extra), bottom=bottom / (height + extra))
        for lg, x in zip(fig.legends, anchors):
            lg.set_bbox_to_anchor((x, grid.top), transform=fig.transFigure)
    fig.suptitle("\n".join(lines), y=1 - 0.08 / fig.get_figheight(), va="top")


# A method's or variant's name under its bar is wrapped at this many characters (and at its
# hyphens), so a long name stays inside the panel's margin when set at a slant.
NAME_CHARS = 16


def _name_ticks(ax, names) -> None:
    """``names`` under the panel's bars (at 0, 1, ...), wrapped and set at a slant, each ending
    under its bar so that a long name stays inside the figure."""
    ax.set_xticks(np.arange(len(names)), [textwrap.fill(n, NAME_CHARS) for n in names],
                  rotation=30, ha="right", rotation_mode="anchor")


def _log_ticks(ax) -> None:
    """A log axis labelled in plain numbers (0.3, 2, 10), a few of its minor ticks too as the
    default does: the default's a x 10^b labels are mathtext, slow to lay out."""
    from matplotlib.ticker import LogFormatter

    class Plain(LogFormatter):  # LogFormatter picks the ticks to label; its own text is 6e-01
        def __call__(self, x, pos=None):
            return f"{x:g}" if super().__call__(x, pos) else ""

    ax.yaxis.set_major_formatter(Plain())
    ax.yaxis.set_minor_formatter(Plain(labelOnlyBase=False))


@_drawing
def prediction_error(runs, path: str) -> str:
    """Figure 10: prediction error per proposal (mean over runs), IM-MORL against RM-MORL."""
    predicting = registry.predicting()
    envs = [e for e in _envs(runs, "stationary") if any((e, m, "stationary") in runs for m in predicting)]
    fig, axes = _grid(len(envs), legend=[label(m) for m in predicting])
    for ax, env in zip(axes, envs):
        for m in predicting:
            r = runs.get((env, m, "stationary"))
            if r is None:
                continue
            err = np.asarray(r["records"]["train"]["error"], float)  # (seeds, proposals)
            warm = np.asarray(r["records"]["train"]["warmup"], bool)[0]
            x = np.arange(err.shape[1])[~warm]
            ax.plot(x, np.median(err[:, ~warm], axis=0), label=label(m), color=colour(m))
        ax.set(title=env.upper(), xlabel="proposal (after the warm-up)", ylabel="prediction error, %\n(median over runs)")
        ax.set_yscale("log")
        _log_ticks(ax)
    _figure_legend(fig, axes)
    _suptitle(fig, "Figure 10: reward-prediction error during training")
    return _save(fig, path)


def _all_methods(runs, envs, condition):
    return method_order({m for e, m, c in runs if e in envs and c == condition})


@_drawing
def per_preference_medians(runs, condition: str, path: str) -> str:
    """Figures 11 / 13: median scalarized return at each test preference, mean over runs."""
    envs = _envs(runs, condition)
    fig, axes = _grid(len(envs), legend=[label(m) for m in _all_methods(runs, envs, condition)])
    for ax, env in zip(axes, envs):
        methods = _methods(runs, env, condition)
        width = 0.8 / max(1, len(methods))
        for i, m in enumerate(methods):
            med = np.asarray(runs[env, m, condition]["per_preference_median"], float)  # (seeds, T)
            x = np.arange(med.shape[1])
            ax.bar(x + (i - (len(methods) - 1) / 2) * width, med.mean(0), width, label=label(m), color=colour(m))
        ax.set(title=env.upper(), xlabel="test preference", ylabel="median scalarized return\n(mean over runs)")
    _figure_legend(fig, axes)
    number = 11 if condition == "stationary" else 13
    _suptitle(fig, f"Figure {number}: median reward per test preference, {condition}")
    return _save(fig, path)


# Room below a panel whose x tick labels are method or variant names, set at a slant.
NAMES_BOTTOM = 1.15


@_drawing
def hypervolume_bars(runs, condition: str, path: str) -> str:
    """Figures 12 / 14: scaled hypervolume per method, mean ± std over runs."""
    envs = _envs(runs, condition)
    fig, axes = _grid(len(envs), width=3.4, height=3.3 + NAMES_BOTTOM - BOTTOM, bottom=NAMES_BOTTOM)
    for ax, env in zip(axes, envs):
        methods = _methods(runs, env, condition)
        hv = [np.asarray(runs[env, m, condition]["metrics"]["hypervolume"], float) for m in methods]
        ax.bar(np.arange(len(methods)), [h.mean() for h in hv],
               yerr=[h.std(ddof=1) if h.size > 1 else 0 for h in hv], capsize=3,
               color=[colour(m) for m in methods])
        ax.set(title=env.upper(), ylabel="hypervolume\n(scaled to [0, 1])", ylim=(0, 1))
        _name_ticks(ax, [label(m) for m in methods])
    number = 12 if condition == "stationary" else 14
    _suptitle(fig, f"Figure {number}: hypervolume, {condition}")
    return _save(fig, path)


@_drawing
def coverage_sets(runs, condition: str, path: str) -> str:
    """Each method's test-phase points (mean vector return per test preference, every run; the
    points of SPEC 7's hypervolume) in objective space: its first two objectives (the third,
    where there is one, as marker size)."""
    envs = _envs(runs, condition)
    fig, axes = _grid(len(envs), width=4.4, height=3.8, legend=[label(m) for m in _all_methods(runs, envs, condition)])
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
    _figure_legend(fig, axes)
    for h in fig.legends[0].legend_handles if fig.legends else ():
        h.set_sizes([20])  # a method's colour, not one of its points' sizes
    _suptitle(fig, f"Coverage sets in objective space: test-phase mean returns, {condition}")
    return _save(fig, path)


@_drawing
def ablation_bars(results: Sequence[dict], title: str, path: str) -> str:
    """An ablation's variants: each metric's mean ± std over runs, one panel per metric."""
    metric_label = metric_names()
    names = [m for m in metric_label if all(m in r["metrics"] for r in results)]
    fig, axes = _grid(len(names), width=3.6, height=3.3 + NAMES_BOTTOM - BOTTOM, bottom=NAMES_BOTTOM)
    labels = [r["label"].split("=", 1)[-1] for r in results]
    for ax, m in zip(axes, names):
        vals = [np.asarray(r["metrics"][m], float) for r in results]
        ax.bar(np.arange(len(labels)), [v.mean() for v in vals], yerr=[v.std(ddof=1) if v.size > 1 else 0 for v in vals], capsize=3)
        ax.set(title=metric_label[m])
        _name_ticks(ax, labels)
    _suptitle(fig, title)
    return _save(fig, path)


def _conditions(summaries):
    return [c for c in ("stationary", "non-stationary") if any(k[1] == c for k in summaries)]


def _summary_envs(summaries, condition):
    return env_order({e for e, c in summaries if c == condition})


def _summary_methods(summaries):
    return method_order({m for s in summaries.values() for m in s["cells"]})


@_drawing
def normalized_scores(summaries, path: str) -> str:
    """Every method's cell scores (SPEC 7; ``summaries`` from ``score_tables.score_summaries``): the IQM
    over its (run, preference) cells with the stratified bootstrap 95 % interval, one panel per
    (condition, measure), envs side by side; 0 is a random walk, 1 the oracle. No bar where a
    result lacks the values, no panel for a measure none has (``profile_measures``). (The file
    keeps its name, ``normalized_scores.png``, which the README shows.)"""
    conditions = _conditions(summaries)
    measures = profile_measures(summaries)
    fig, axes = _panels(len(conditions), len(measures), 6.0, 3.4, legend=[label(m) for m in _summary_methods(summaries)])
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
            ax.set(title=f"{MEASURE_LABELS[measure]}, {condition}", ylabel="IQM score\n(0 random walk, 1 oracle)")
    _figure_legend(fig, axes)
    _suptitle(fig, "Cell scores (v − random) / (oracle − random): IQM over (run, preference) cells, 95 % stratified "
                   "bootstrap interval")
    return _save(fig, path)


PROFILE_TAUS = np.linspace(-1.0, 1.25, 91)  # the thresholds of the profiles: a random walk is 0, the optimum 1


def profile_measures(summaries):
    """The measures (``compare.MEASURES``) some result of ``summaries`` has cell scores for: each
    gets a panel of ``normalized_scores`` and a ``performance_profiles`` figure."""
    return [k for k in MEASURES if any(cs[k] is not None for s in summaries.values() for cs in s["cells"].values())]


@_drawing
def performance_profiles(summaries, measure: str, path: str) -> str:
    """Performance profiles (Agarwal et al. 2021; SPEC 7) of one measure's cell scores: per
    (condition, env) panel, each method's share of (run, preference) cells scoring above each
    threshold tau, with its stratified bootstrap 95 % band; degenerate preferences left out as
    in the aggregates."""
    from matplotlib.collections import PolyCollection

    conditions = _conditions(summaries)
    envs = env_order({e for e, _ in summaries})
    fig, axes = _panels(len(conditions), len(envs), 4.2, 3.3, legend=[label(m) for m in _summary_methods(summaries)])
    for row, condition in zip(axes, conditions):
        for ax, env in zip(row, envs):
            summ = summaries.get((env, condition))
            if summ is None:
                ax.set_axis_off()
                continue
            bands, colours = [], []
            for m in method_order(summ["cells"]):
                cells = summ["cells"][m][measure]
                if cells is None:
                    continue
                cells = cells[:, ~np.isnan(cells).any(axis=0)]
                if not cells.size:
                    continue
                band = aggregate.performance_profile_ci(cells, PROFILE_TAUS)
                ax.plot(PROFILE_TAUS, band.estimate, label=label(m), color=colour(m))
                bands.append(np.concatenate([np.column_stack([PROFILE_TAUS, band.low]),
                                             np.column_stack([PROFILE_TAUS, band.high])[::-1]]))
                colours.append(colour(m))
            # the panel's bands as one collection (what fill_between draws, without its per-call
            # work), under the lines as fill_between's would be
            ax.add_collection(PolyCollection(bands, facecolors=colours, alpha=0.2, lw=0, zorder=1), autolim=False)
            ax.axvline(0.0, color="black", lw=0.6, ls=":")
            ax.axvline(1.0, color="black", lw=0.6, ls="--")
            ax.set(title=f"{env.upper()}, {condition}", xlabel="score threshold τ", ylabel="share of cells > τ", ylim=(0, 1.02))
    _figure_legend(fig, axes)
    _suptitle(fig, f"Performance profiles of the {MEASURE_LABELS[measure]} cell scores (0 random walk, 1 oracle), "
                   "95 % stratified bootstrap bands")
    return _save(fig, path)


# The robustness heatmap's colours: one per verdict word (SPEC 7), grey where the runs are missing.
VERDICT_COLOURS = {"better": "#2166ac", "worse": "#b2182b", "equivalent": "#1b7837", "inconclusive": "#fee08b"}
MISSING_COLOUR = "#cccccc"


@_drawing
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
    _CROP.add(fig)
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
