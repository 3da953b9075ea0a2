"""The report's figures (immorl_jax.report.figures), drawn from test_report's hand-made results:
each writes a PNG with one panel per (env | measure | metric, condition) and one legend naming
every method once; with fixed margins (no tight bounding box) nothing is cut off at the figure's
edge and no panel's labels run into its neighbour's.
"""

import os

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from test_report import ZERO, fake, runs, scored_fake  # noqa: E402

from immorl_jax.report import figures, score_tables, tables  # noqa: E402
from immorl_jax.report.tables import label  # noqa: E402

METHODS = ("ols", "tlo", "im-morl", "rm-morl")
LEVELS = {(e, m, c): 5.0 for e in ("dst", "rg") for m in METHODS for c in ("stationary", "non-stationary")}


def _inside(box, fig_box, tol=1.0):
    return (box.x0 >= fig_box.x0 - tol and box.y0 >= fig_box.y0 - tol
            and box.x1 <= fig_box.x1 + tol and box.y1 <= fig_box.y1 + tol)


@pytest.fixture
def drawn(monkeypatch):
    """{file name: what the figure held when it was saved}: its panels, legend labels, and the
    texts or panels that leave the figure or overlap another panel."""
    seen = {}
    real_save = figures._save

    def keep(fig, path):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        whole = fig.bbox
        panels = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
        # a panel's tight box holds what it draws: its tick labels, axis labels, title and legend
        boxes = [ax.get_tightbbox(renderer) for ax in panels]
        outside = [ax.get_title() or "a panel" for ax, box in zip(panels, boxes) if not _inside(box, whole)]
        outside += [t.get_text() for lg in fig.legends for t in lg.get_texts() if not _inside(t.get_window_extent(renderer), whole)]
        outside += [t.get_text() for t in fig.texts if not _inside(t.get_window_extent(renderer), whole)]
        overlaps = [(i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes)) if boxes[i].overlaps(boxes[j])]
        legends = [[t.get_text() for t in lg.get_texts()] for lg in fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]]
        seen[os.path.basename(path)] = {"panels": len(panels), "titles": [ax.get_title() for ax in panels],
                                        "legends": legends, "outside": outside, "overlaps": overlaps}
        return real_save(fig, path)

    monkeypatch.setattr(figures, "_save", keep)
    return seen


def _png(path):
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def _check(drawn, name, panels, legend):
    got = drawn[name]
    assert got["panels"] == panels, got
    assert got["legends"] == ([legend] if legend else []), got
    assert not got["outside"], f"{name}: cut off at the figure's edge: {got['outside']}"
    assert not got["overlaps"], f"{name}: panels overlapping: {got['overlaps']}"


def test_each_runs_figure_has_its_panels_and_one_legend(tmp_path, drawn):
    rs = runs(LEVELS)
    names = [label(m) for m in METHODS]
    for fn, args, name, panels, legend in [
        (figures.prediction_error, (), "fig10.png", 2, [label("im-morl"), label("rm-morl")]),
        (figures.per_preference_medians, ("stationary",), "fig11.png", 2, names),
        (figures.hypervolume_bars, ("non-stationary",), "fig14.png", 2, None),
        (figures.coverage_sets, ("stationary",), "coverage.png", 2, names),
    ]:
        path = str(tmp_path / name)
        assert fn(rs, *args, path) == path
        w, h = _png(path)
        assert w > 300 * panels and h > 300  # the panels side by side, each over 2.7 inches at 110 dpi
        _check(drawn, name, panels, legend)
        assert drawn[name]["titles"][:2] == ["DST", "RG"]
    assert not [p for p in os.listdir(tmp_path) if ".tmp" in p]  # written through a temporary file


def test_a_long_method_name_stays_inside_the_figure(tmp_path, drawn):
    long = {k: v for k, v in runs(LEVELS).items() if k[0] == "dst"}
    long = {**long, ("dst", "an-outside-method-with-a-long-name", "stationary"):
            fake("dst", "an-outside-method-with-a-long-name", "stationary", 3.0, "1" * 12)}
    figures.per_preference_medians(long, "stationary", str(tmp_path / "f.png"))
    figures.hypervolume_bars(long, "stationary", str(tmp_path / "h.png"))
    _check(drawn, "f.png", 1, [label(m) for m in METHODS] + ["an-outside-method-with-a-long-name"])
    _check(drawn, "h.png", 1, None)


def test_the_score_figures_have_a_panel_per_condition_and_measure(tmp_path, drawn):
    rs = {("dst", m, c): scored_fake(m, c, z, adapted=np.asarray(z) / 2)
          for m, z in ZERO.items() for c in ("stationary", "non-stationary")}
    summaries = score_tables.score_summaries(rs)
    measures = figures.profile_measures(summaries)
    assert measures == ["zero_shot", "adapted"]
    names = [label(m) for m in tables.method_order(ZERO)]
    figures.normalized_scores(summaries, str(tmp_path / "scores.png"))
    _check(drawn, "scores.png", 2 * len(measures), names)
    for measure in measures:
        figures.performance_profiles(summaries, measure, str(tmp_path / f"{measure}.png"))
        _check(drawn, f"{measure}.png", 2, names)  # DST under both conditions
        _png(str(tmp_path / f"{measure}.png"))


def test_an_ablation_has_a_panel_per_metric(tmp_path, drawn):
    results = [{**fake("dst", "im-morl", "stationary", v, f"{i:012x}"), "label": f"im-morl: q_init={v}"}
               for i, v in enumerate((1.0, 2.0, 3.0))]
    figures.ablation_bars(results, "Ablation: q_init", str(tmp_path / "ablation.png"))
    shared = [m for m in tables.metric_names() if all(m in r["metrics"] for r in results)]
    _check(drawn, "ablation.png", len(shared), None)
