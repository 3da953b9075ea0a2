"""The CLI's options: one frozen dataclass per command, the single source of every default and
help line, turned into ``argparse`` options by ``add_options``.

We build on ``argparse`` (the standard library) rather than a CLI library such as tyro: the
config's parts are frozen dataclasses with their own validation (``immorl_jax.settings``), and the
generator below is all that turning fields into options needs, without a dependency whose
error format and help layout we would not control (an error here is one line, exit code 2).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import typing
from typing import Optional, Tuple

from immorl_jax import envs, methods, settings
from immorl_jax.experiments import robustness
from immorl_jax.experiments.ablations import ABLATIONS
from immorl_jax.experiments.config import CONDITIONS, PRESETS, SharedSettings


def _opt(default, help: str, **extra):  # noqa: A002  (argparse's name)
    """An option's field. A ``default`` or ``choices`` given as a function (``methods.names``)
    is read when the parser is built, so a method or env registered since the import counts."""
    if callable(default):
        return dataclasses.field(default_factory=default, metadata={"help": help, **extra})
    return dataclasses.field(default=default, metadata={"help": help, **extra})


def _now(value):
    return value() if callable(value) else value


@dataclasses.dataclass(frozen=True)
class Common:
    """Options every running command has."""

    seeds: int = _opt(15, "independent runs per configuration (paper: 15)")
    key: int = _opt(0, "master PRNG seed; run i of every configuration uses split(key(KEY), seeds)[i]")
    devices: str = _opt("all", "devices to shard the runs over: all, or a count such as 1 (results do not depend on it)")
    quiet: bool = _opt(False, "no progress bar, only the final summary")
    cache: bool = _opt(True, "keep traced and compiled programs and the oracle's exact solutions in "
                             "~/.cache/immorl_jax (or $IMMORL_JAX_CACHE_DIR), so a rerun neither traces, compiles "
                             "nor solves them again (--no-compile-cache: the same as --no-cache)",
                       aliases=("--compile-cache",))
    cluster: Optional[str] = _opt(None, "run the tasks on Dask workers: local:N (N worker processes here) or a "
                                        "scheduler address tcp://HOST:PORT (needs the 'cluster' extra)")


@dataclasses.dataclass(frozen=True)
class RunOptions(Common):
    """``immorl-jax run``: one configuration; the shared config fields and the method's own
    settings are options too (``immorl-jax run --method NAME --help`` lists that method's)."""

    env: str = _opt(envs.DEFAULT, "grid world", choices=envs.names)
    preset: str = _opt("default", "config preset the field options are applied to", choices=tuple(PRESETS))
    out: Optional[str] = _opt(None, "results folder; the run is saved there (and reused if it exists)")


@dataclasses.dataclass(frozen=True)
class Budgeted(Common):
    """The options of ``reproduce`` and ``ablate`` beyond the common ones: the budget in
    environment steps (``run`` has it as a config field). Not ``robustness``: its claims include
    the non-stationary condition and its ``paper-budget`` base warms up outside the budget,
    neither of which a step budget takes."""

    step_budget: Optional[int] = _opt(None, "training environment steps per run instead of the episode budget "
                                            "(SPEC 7; stationary condition only), the same as --set step_budget=N")


@dataclasses.dataclass(frozen=True)
class ReproduceOptions(Budgeted):
    """``immorl-jax reproduce``: Experiments 1 and 2, every env, method and condition."""

    quick: bool = _opt(False, "a tenth of every budget (the 'quick' preset): a smoke run of the whole paper")
    out: Optional[str] = _opt(None, "results folder (default: results/paper-quick or results/paper)")
    envs: Tuple[str, ...] = _opt(envs.names, "grid worlds (default: every registered one)", choices=envs.names)
    methods: Tuple[str, ...] = _opt(methods.names, "methods (default: every registered one: the paper's, null "
                                                   "(the scores' reference) and any outside one)",
                                    choices=methods.names)
    conditions: Tuple[str, ...] = _opt(CONDITIONS, "conditions", choices=CONDITIONS)
    set: Tuple[str, ...] = _opt((), "IMMORLConfig overrides as FIELD=VALUE, e.g. --set alpha=0.2 layout=random")
    equal_steps: bool = _opt(True, "also compare IM-MORL, RM-MORL, OLS, TLO and today's peers at one step budget "
                                   "per env (stationary; not with --step-budget)")
    figures: bool = _opt(True, "draw the report's PNG figures (needs matplotlib: the 'report' extra)")


@dataclasses.dataclass(frozen=True)
class AblateOptions(Budgeted):
    """``immorl-jax ablate NAME``: one named ablation as a sweep."""

    name: str = _opt(None, "the ablation: " + "; ".join(f"{k} ({v.doc})" for k, v in ABLATIONS.items()),
                     choices=tuple(ABLATIONS), positional=True)
    env: str = _opt(envs.DEFAULT, "grid world", choices=envs.names)
    method: str = _opt(methods.DEFAULT, "the method whose choice is ablated", choices=methods.names)
    condition: str = _opt("stationary", "the condition of the runs", choices=CONDITIONS)
    quick: bool = _opt(False, "the 'quick' preset's budgets")
    out: Optional[str] = _opt(None, "results folder (default: results/ablation-NAME[-quick])")
    set: Tuple[str, ...] = _opt((), "IMMORLConfig overrides as FIELD=VALUE")
    figures: bool = _opt(True, "draw the ablation's PNG figure (needs matplotlib)")


@dataclasses.dataclass(frozen=True)
class RobustnessOptions(Common):
    """``immorl-jax robustness``: each claim of the paper under every open decision, varied one
    at a time from the default and the paper-budget preset (``experiments.robustness``)."""

    quick: bool = _opt(False, "a tenth of every budget: a smoke run of the whole study")
    out: Optional[str] = _opt(None, "results folder (default: results/robustness or results/robustness-quick)")
    envs: Tuple[str, ...] = _opt(envs.names, "grid worlds (default: every registered one)", choices=envs.names)
    methods: Tuple[str, ...] = _opt(robustness.default_methods, "methods (default: every registered one but today's "
                                    "peers, whose runs no claim reads)", choices=methods.names)
    bases: Tuple[str, ...] = _opt(robustness.BASES, "the presets the decisions are varied from", choices=robustness.BASES)
    decisions: Tuple[str, ...] = _opt(robustness.FIELDS, "the decisions varied (config fields)", choices=robustness.FIELDS)
    set: Tuple[str, ...] = _opt((), "IMMORLConfig overrides as FIELD=VALUE (not a varied decision)")
    figures: bool = _opt(True, "draw the study's heatmap (needs matplotlib)")


@dataclasses.dataclass(frozen=True)
class ReportOptions:
    """``immorl-jax report DIR``: renders a results folder's report again."""

    dir: str = _opt(None, "a results folder written by reproduce, ablate or robustness", positional=True)
    figures: bool = _opt(True, "draw the PNG figures (needs matplotlib)")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_options(parser: argparse.ArgumentParser, cls) -> None:
    """One argparse option per field of the dataclass ``cls``: its default, help and choices."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        meta, hint = f.metadata, hints[f.name]
        kw = {"help": meta["help"]}
        if "choices" in meta:
            kw["choices"] = _now(meta["choices"])
        if meta.get("positional"):
            parser.add_argument(f.name, **kw)
            continue
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        kw["default"] = default
        if hint is bool:  # --name and --no-name (and an older spelling of them, kept working)
            parser.add_argument(_flag(f.name), *meta.get("aliases", ()), action=argparse.BooleanOptionalAction,
                                dest=f.name, **kw)
            continue
        kw["help"] += f" (default: {' '.join(map(str, default)) if isinstance(default, tuple) else default})"
        if typing.get_origin(hint) is tuple:
            kw["nargs"] = "+"
        elif hint in (int, Optional[int]):
            kw["type"] = int
        parser.add_argument(_flag(f.name), dest=f.name, metavar=f.name.upper() if "choices" not in kw else None, **kw)


def build(cls, args: argparse.Namespace):
    """The ``cls`` instance from parsed ``args`` (lists become tuples, so it stays hashable)."""
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


# --- config fields as options of `run`: the shared ones and the chosen method's own ---------------


def _literal(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text  # a name, such as layout=random


def config_settings(method: str) -> Tuple[type, ...]:
    """The settings classes whose fields are ``run``'s options for ``method``: the shared
    settings and the method's own (``Method.Settings``)."""
    return (SharedSettings, methods.get(method).Settings)


def add_config_options(parser: argparse.ArgumentParser, method: str = methods.DEFAULT) -> None:
    """Every shared config field and every field of ``method``'s own settings as
    ``--field-name`` (default: the preset's value), from their declarations
    (``immorl_jax.settings.setting``): help, choices, type."""
    parser.add_argument("--method", default=None, dest="cfg_method", choices=methods.names(),
                        help=f"a registered method (default: the preset's, {methods.DEFAULT}); "
                             "its own settings are the options listed under its name")
    for cls in config_settings(method):
        title = ("shared config fields" if cls is SharedSettings else f"{method}'s own settings") + \
            " (default: the preset's value)"
        group = parser.add_argument_group(title)
        for f in dataclasses.fields(cls):
            hint = settings.types(cls)[f.name]
            kw = {"help": f"{f.metadata['help']} (default: {f.default})", "default": None, "dest": f"cfg_{f.name}"}
            if "choices" in f.metadata:
                kw["choices"] = f.metadata["choices"]
            elif hint is bool:
                kw["action"] = argparse.BooleanOptionalAction
            elif hint in (int, float):
                kw["type"] = hint
                kw["metavar"] = "N" if hint is int else "X"
            else:  # tuples: a Python literal, e.g. --explorer-hidden "(64, 64)"
                kw["type"] = _literal
                kw["metavar"] = "LITERAL"
            group.add_argument(_flag(f.name), **kw)


def config_overrides(args: argparse.Namespace) -> dict:
    """The config fields given on the command line."""
    return {k[len("cfg_"):]: v for k, v in vars(args).items() if k.startswith("cfg_") and v is not None}


def study_sets(o: Budgeted) -> dict:
    """A study's config overrides: its ``--set FIELD=VALUE`` items and ``--step-budget``."""
    sets = parse_sets(o.set)
    if o.step_budget is not None:
        sets["step_budget"] = o.step_budget
    return sets


def parse_sets(items) -> dict:
    """``FIELD=VALUE`` strings as a dict (values as Python literals where they parse)."""
    out = {}
    for item in items:
        field, sep, text = item.partition("=")
        if not sep or not field:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        out[field] = _literal(text)
    return out
