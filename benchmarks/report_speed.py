"""The report's speed (``immorl_jax.report.render``): renders a copy of a results folder and
times its figures apart from the rest.

Copies ``--results`` (default ``docs/results``, the full paper grid; never written to) into a
temporary folder and calls ``report.render`` on the copy once, in this fresh process, as
``immorl-jax report DIR`` would. Each figure function of ``immorl_jax.report.figures`` that
``render`` calls is wrapped with a clock: ``figures_s`` is their sum (matplotlib's import and
font cache included, as the first figure pays them), ``tables_s`` is the rest of ``render``
(loading the results, the tables and their statistics, report.md), ``render_s`` the whole call;
``per_figure_s`` gives each PNG's seconds. ``import_s`` is the import of ``immorl_jax.report``
before the clock starts. ``other_processes_cores`` is the CPU other processes kept busy
meanwhile (the timings assume the machine is ours). Prints one JSON line.

    python benchmarks/report_speed.py [--results docs/results] [--keep DIR]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import shutil
import tempfile
import time

from _common import OtherLoad

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--results", default=os.path.join(HERE, "..", "docs", "results"),
                   help="a results folder (runs/*.json, manifest.json); only its copy is written")
    p.add_argument("--keep", default=None, help="render into this folder (a fresh copy) and keep it, to look at the PNGs")
    args = p.parse_args()
    t0 = time.perf_counter()
    from immorl_jax import report
    from immorl_jax.report import figures

    import_s = time.perf_counter() - t0
    per_figure: dict[str, float] = {}

    def clocked(fn):
        @functools.wraps(fn)
        def wrapper(*a):
            start = time.perf_counter()
            path = fn(*a)
            per_figure[os.path.basename(a[-1])] = time.perf_counter() - start
            return path
        return wrapper

    # render looks each figure function up on the module when it draws it, so wrapping them there
    # times every PNG without touching the report's code.
    for name in ("prediction_error", "per_preference_medians", "hypervolume_bars", "coverage_sets",
                 "normalized_scores", "performance_profiles", "ablation_bars", "robustness_heatmap"):
        setattr(figures, name, clocked(getattr(figures, name)))

    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or os.path.join(tmp, "results")
        if os.path.exists(out):
            shutil.rmtree(out)
        # the copy leaves out the committed figures and report, so nothing is reused from them
        shutil.copytree(args.results, out, ignore=shutil.ignore_patterns("figures", "report.md"))
        load = OtherLoad()
        start = time.perf_counter()
        report.render(out)
        render_s = time.perf_counter() - start
        other = load.cores()
        n_figures = len(os.listdir(os.path.join(out, "figures"))) if os.path.isdir(os.path.join(out, "figures")) else 0
    figures_s = sum(per_figure.values())
    print(json.dumps({"results": os.path.relpath(os.path.abspath(args.results)), "figures_s": round(figures_s, 2),
                      "tables_s": round(render_s - figures_s, 2), "render_s": round(render_s, 2),
                      "n_figures": n_figures, "import_s": round(import_s, 2),
                      "per_figure_s": {k: round(v, 2) for k, v in per_figure.items()},
                      "cores": os.cpu_count(), "other_processes_cores": None if other is None else round(other, 2)}),
          flush=True)


if __name__ == "__main__":
    main()
