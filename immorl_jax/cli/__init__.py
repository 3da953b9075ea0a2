"""``immorl-jax``: the command line (``immorl-jax --help``; options in ``cli.options``).

- ``immorl-jax run``: one configuration (env, method, condition, any config field), its metrics;
- ``immorl-jax reproduce [--quick] [--out DIR]``: Experiments 1 and 2 on every env, method and
  condition, each configuration saved as it finishes, then ``DIR/report.md`` with figures;
- ``immorl-jax ablate NAME``: a named ablation (``experiments.ablations``) as a sweep;
- ``immorl-jax robustness [--quick] [--out DIR]``: each claim of the paper under every decision
  it leaves open, varied one at a time (``experiments.robustness``), then ``DIR/report.md``;
- ``immorl-jax report DIR``: renders a results folder's report again;
- ``immorl-jax sql``: multi-seed S-QL on one env and preference, a per-seed table and the
  compile / run times (``cli.sql``).

``python -m immorl_jax`` and ``python -m immorl_jax.cli`` are the same command line.

A rerun of an interrupted ``reproduce``, ``ablate`` or ``robustness`` with the same options reuses every
finished configuration (``experiments.store``). A bad option value is one line on stderr that
names the option and what is allowed, exit code 2.
"""

from __future__ import annotations

import argparse
import difflib
import os
import re
import sys
from typing import List, Optional

import immorl_jax
from immorl_jax import methods, validation

from immorl_jax.cli import cluster
from immorl_jax.cli import options as opts
from immorl_jax.cli import sql as sql_command

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse, with an error as one line (and a pointer to --help) instead of the usage."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {_with_suggestion(message)} (see {self.prog} --help)\n")


_INVALID_CHOICE = re.compile(r"invalid choice: '(?P<value>[^']*)' \(choose from (?P<allowed>.*)\)$")


def _with_suggestion(message: str) -> str:
    """argparse's "invalid choice" error with the closest allowed name added (as
    ``validation.check_choice`` does for the Python API); an unrecognized option that is another
    method's setting says whose it is."""
    if message.startswith("unrecognized arguments:"):
        from immorl_jax.experiments.config import methods_reading

        owned = {a: methods_reading(a[2:].split("=")[0].replace("-", "_")) for a in message.split()[2:] if a.startswith("--")}
        notes = [f"{a} is a setting of {', '.join(ms)} (choose it with --method; `immorl-jax run --method NAME --help` "
                 "lists a method's settings)" for a, ms in owned.items() if ms]
        return "; ".join([message] + notes)
    m = _INVALID_CHOICE.search(message)
    if not m:
        return message
    allowed = re.findall(r"'([^']*)'", m["allowed"])
    close = difflib.get_close_matches(m["value"], allowed, n=1, cutoff=validation.SUGGEST_CUTOFF)
    return f"{message}; did you mean {close[0]!r}?" if close else message


def _run_method(argv: List[str]) -> str:
    """The method a ``run`` command line names (``--method NAME`` or ``--method=NAME``), whose
    own settings become its options; the default method's when none (or no known one) is named,
    so argparse then reports a bad name itself."""
    for i, arg in enumerate(argv):
        name = argv[i + 1] if arg == "--method" and i + 1 < len(argv) else \
            arg.split("=", 1)[1] if arg.startswith("--method=") else None
        if name in methods.names():
            return name
    return methods.DEFAULT


def _parser(method: Optional[str] = None) -> argparse.ArgumentParser:
    p = _Parser(
        prog="immorl-jax",
        description="IM-MORL (Abdelfattah, Kasmarik & Hu 2018) and its baselines in JAX: many seeds, "
                    "one compiled program.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = sub.add_parser("run", help="one configuration: train + test, print its metrics",
                         description="Runs one configuration for --seeds seeds (training, then Experiment 2's "
                                     "test phase) and prints its metrics.")
    opts.add_options(run, opts.RunOptions)
    opts.add_config_options(run, method or methods.DEFAULT)
    rep = sub.add_parser("reproduce", help="Experiments 1 and 2 (Tables 4-8), then the report",
                         description="Experiments 1 and 2 for every env, method and condition; each "
                                     "configuration is saved as it finishes and reused on a rerun.")
    opts.add_options(rep, opts.ReproduceOptions)
    abl = sub.add_parser("ablate", help="a named ablation of the paper's choices, as a sweep",
                         description="A named ablation: one config field swept; traced fields run as one program.")
    opts.add_options(abl, opts.AblateOptions)
    rob = sub.add_parser("robustness", help="each claim of the paper under every open decision, paired",
                         description="Each claim of the paper (Tables 4-8, and the zero-shot score) judged by "
                                     "paired tests in every env, for each setting of the decisions the paper "
                                     "leaves open, varied one at a time from the default and the paper-budget "
                                     "preset; saved as it goes and reused on a rerun.")
    opts.add_options(rob, opts.RobustnessOptions)
    rpt = sub.add_parser("report", help="render a results folder's report.md again")
    opts.add_options(rpt, opts.ReportOptions)
    sq = sub.add_parser("sql", help="multi-seed S-QL (Algorithm 1) on one env and preference",
                        description="Scalarized Q-learning over many seeds in one compiled JAX program: "
                                    "a per-seed table, compile and run time apart.")
    sql_command.add_arguments(sq)
    return p


def _devices(text: str):
    from immorl_jax import parallel

    if text != "all" and not (text.isdigit() and int(text) >= 1):
        raise ValueError(f"--devices must be 'all' or a positive integer, got {text!r}")
    devices = text if text == "all" else int(text)
    try:
        parallel.resolve_devices(devices)
    except ValueError as err:
        raise ValueError(f"--devices: {err}") from None
    return devices


def _option_hint(message: str, command: str) -> str:
    """Names the option behind a config error (``alpha must ...`` -> ``... (option --alpha)``;
    outside ``run``, config fields come from ``--set``)."""
    from immorl_jax.experiments.config import field_names

    m = re.match(r"[\w]+", message)
    if m and m.group(0) in ("seeds", "key"):
        return f"{message} (option --{m.group(0)})"
    if m and m.group(0) in field_names():
        if command == "run":
            return f"{message} (option --{m.group(0).replace('_', '-')})"
        if m.group(0) == "step_budget":  # the studies' own option
            return f"{message} (option --step-budget)"
        return f"{message} (from --set {m.group(0)}=...)"
    if message.startswith("config field=") and command != "run":
        return f"{message} (from --set)"
    return message


def _cache(enabled: bool) -> None:
    """The on-disk cache (``immorl_jax.disk_cache``: programs, XLA's compile cache, the
    oracle's solutions) in ``$IMMORL_JAX_CACHE_DIR`` or ``~/.cache/immorl_jax``, unless
    ``--no-cache``."""
    if enabled:
        from immorl_jax import disk_cache

        disk_cache.enable()


def _print_metrics(result: dict) -> None:
    from immorl_jax.report.tables import fmt, metric_names

    cfg = result["config"]
    budget = (f"{cfg['step_budget']:,} training steps" if cfg.get("step_budget") is not None
              else f"{cfg['n_episodes']} training episodes")
    print(f"{result['env']} {result['method']} {result['condition']}: {result['seeds']} seeds, "
          f"{budget} each (key {result['key']})")
    for m, name in metric_names().items():
        if m in result["mean"]:
            per_seed = ", ".join(f"{v:.3g}" for v in result["metrics"][m])
            print(f"  {name:<24} {fmt(result['mean'][m], result['std'][m]):>18}   per seed: {per_seed}")


# Each command is prepared (every input checked: a ValueError here is a usage error) and
# returns the action that runs it, so an error from a run itself is never passed off as one.


def _cmd_run(o: opts.RunOptions, overrides: dict):
    from immorl_jax.experiments import jobs
    from immorl_jax.experiments.config import preset

    job = jobs.Job(o.env, preset(o.preset, **overrides), seeds=o.seeds, key=o.key)
    jobs.check([job])
    devices = _devices(o.devices)
    if o.cluster:
        cluster.check(o.cluster)

    def action():
        _cache(o.cache)
        with cluster.executor(o.cluster) as executor:
            result = jobs.run([job], o.out, devices=devices, progress=not o.quiet, executor=executor)[0]
        _print_metrics(result)
        if o.out:
            print(f"saved: {os.path.join(o.out, 'runs')}")
        return 0

    return action


def _run_study(o, study: str, job_list, out: str, options: dict):
    from immorl_jax.experiments import jobs

    jobs.check(job_list)
    devices = _devices(o.devices)
    if o.cluster:
        cluster.check(o.cluster)
    return lambda: _execute_study(o, study, job_list, out, options, devices)


def _execute_study(o, study: str, job_list, out: str, options: dict, devices) -> int:
    from immorl_jax import report
    from immorl_jax.experiments import jobs, store

    store.record_study(out, study, job_list, options)
    _cache(o.cache)

    def told(job, result, reused):
        if o.quiet:
            return
        how = "reused" if reused else f"done ({result['seconds']['group']:.1f} s for {result['seconds']['group_size']} config(s) in one program)"
        from tqdm import tqdm

        tqdm.write(f"{job.name}: {how}", file=sys.stderr)

    try:
        with cluster.executor(o.cluster) as executor:
            jobs.run(job_list, out, devices=devices, progress=not o.quiet, on_result=told, executor=executor)
    except KeyboardInterrupt:
        n = sum(store.find(out, j.hash) is not None for j in job_list)
        print(f"interrupted: {n} of {len(job_list)} configurations are saved in {out}; "
              "run the same command again to finish the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    path = report.render(out, draw=o.figures)
    print(f"report: {path}")
    return 0


def _cmd_reproduce(o: opts.ReproduceOptions):
    from immorl_jax.experiments.reproduce import equal_experience_jobs, paper_jobs

    job_list = paper_jobs(quick=o.quick, seeds=o.seeds, key=o.key, envs=o.envs, methods=o.methods,
                          conditions=o.conditions, **opts.study_sets(o))
    equal = o.equal_steps and o.step_budget is None and "stationary" in o.conditions
    if equal:
        job_list += equal_experience_jobs(quick=o.quick, seeds=o.seeds, key=o.key, envs=o.envs, methods=o.methods,
                                          **opts.parse_sets(o.set))
    out = o.out or os.path.join("results", "paper-quick" if o.quick else "paper")
    options = {"quick": o.quick, "envs": list(o.envs), "methods": list(o.methods), "conditions": list(o.conditions),
               "set": list(o.set), "step_budget": o.step_budget, "equal_steps": equal}
    return _run_study(o, "paper", job_list, out, options)


def _cmd_ablate(o: opts.AblateOptions):
    from immorl_jax.experiments.ablations import ABLATIONS, ablation_jobs
    from immorl_jax.experiments.config import preset

    sets = opts.study_sets(o)
    job_list = ablation_jobs(o.name, env=o.env, quick=o.quick, seeds=o.seeds, key=o.key, method=o.method,
                             condition=o.condition, **sets)
    ab = ABLATIONS[o.name]
    base = preset("quick" if o.quick else "default", method=o.method, condition=o.condition, **sets)
    # The variant with the base config's own value is the one the others are tested against.
    baseline = next((j.label for j in job_list if getattr(j.config, ab.field) == getattr(base, ab.field)), job_list[0].label)
    out = o.out or os.path.join("results", f"ablation-{o.name}" + ("-quick" if o.quick else ""))
    options = {"env": o.env, "method": o.method, "condition": o.condition, "quick": o.quick,
               "set": list(o.set), "step_budget": o.step_budget, "baseline_label": baseline}
    return _run_study(o, f"ablation/{o.name}", job_list, out, options)


def _cmd_robustness(o: opts.RobustnessOptions):
    from immorl_jax.experiments import robustness

    job_list = robustness.study_jobs(quick=o.quick, seeds=o.seeds, key=o.key, envs=o.envs, methods=o.methods,
                                     bases=o.bases, decisions=o.decisions, **opts.parse_sets(o.set))
    out = o.out or os.path.join("results", "robustness-quick" if o.quick else "robustness")
    options = {"quick": o.quick, "envs": list(o.envs), "methods": list(o.methods), "bases": list(o.bases),
               "decisions": list(o.decisions), "set": list(o.set)}
    return _run_study(o, robustness.STUDY, job_list, out, options)


def _cmd_report(o: opts.ReportOptions):
    from immorl_jax import report
    from immorl_jax.experiments import store

    if not os.path.isdir(o.dir):
        raise ValueError(f"DIR={o.dir!r} is not a folder")
    if not store.read_manifest(o.dir)["studies"]:
        raise ValueError(f"DIR={o.dir!r} holds no results ({store.MANIFEST} is missing); "
                         "it must be a folder written by `immorl-jax reproduce` or `ablate`")

    def action():
        print(f"report: {report.render(o.dir, draw=o.figures)}")
        return 0

    return action


def main(argv: Optional[List[str]] = None) -> int:
    immorl_jax.use_host_devices()  # one XLA CPU device per core, before any JAX work
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser(_run_method(argv) if argv[:1] == ["run"] else None)
    args = parser.parse_args(argv)
    # The command's own parser, so an error names it (``immorl-jax run: error: ...``).
    sub = parser._subparsers._group_actions[0].choices[args.command]
    try:
        if args.command == "run":
            action = _cmd_run(opts.build(opts.RunOptions, args), opts.config_overrides(args))
        elif args.command == "reproduce":
            action = _cmd_reproduce(opts.build(opts.ReproduceOptions, args))
        elif args.command == "ablate":
            action = _cmd_ablate(opts.build(opts.AblateOptions, args))
        elif args.command == "robustness":
            action = _cmd_robustness(opts.build(opts.RobustnessOptions, args))
        elif args.command == "sql":
            action = sql_command.prepare(args)
        else:
            action = _cmd_report(opts.build(opts.ReportOptions, args))
    except ValueError as err:
        sub.error(_option_hint(str(err), args.command))  # usage + one line, exit code 2
    return action()


if __name__ == "__main__":
    sys.exit(main())
