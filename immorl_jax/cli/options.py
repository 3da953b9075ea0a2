"""The CLI's options: one frozen dataclass per command, the single source of every default and
help line, turned into ``argparse`` options by ``add_options``.

We build on ``argparse`` (the standard library) rather than a CLI library such as tyro: the
config is already a frozen dataclass with its own validation (``IMMORLConfig``), and the
generator below is all that turning fields into options needs, without a dependency whose
error format and help layout we would not control (an error here is one line, exit code 2).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import typing
from typing import Optional, Tuple

from immorl_jax import methods
from immorl_jax.envs import ENV_NAMES
from immorl_jax.experiments import robustness
from immorl_jax.experiments.ablations import ABLATIONS
from immorl_jax.experiments.config import CONDITIONS, FIELD_HELP, PRESETS, IMMORLConfig, choices
from immorl_jax.experiments.reproduce import REPRODUCE_METHODS


def _opt(default, help: str, **extra):  # noqa: A002  (argparse's name)
    return dataclasses.field(default=default, metadata={"help": help, **extra})


@dataclasses.dataclass(frozen=True)
class Common:
    """Options every running command has."""

    seeds: int = _opt(15, "independent runs per configuration (paper: 15)")
    key: int = _opt(0, "master PRNG seed; run i of every configuration uses split(key(KEY), seeds)[i]")
    devices: str = _opt("all", "devices to shard the runs over: all, or a count such as 1 (results do not depend on it)")
    quiet: bool = _opt(False, "no progress bar, only the final summary")
    compile_cache: bool = _opt(True, "keep compiled programs in ~/.cache/immorl_jax/xla (or $IMMORL_JAX_CACHE_DIR), "
                                     "so a second run skips XLA compilation")
    cluster: Optional[str] = _opt(None, "run the tasks on Dask workers: local:N (N worker processes here) or a "
                                        "scheduler address tcp://HOST:PORT (needs the 'cluster' extra)")


@dataclasses.dataclass(frozen=True)
class RunOptions(Common):
    """``immorl-jax run``: one configuration; every IMMORLConfig field is an option too."""

    env: str = _opt("dst", "grid world", choices=ENV_NAMES)
    preset: str = _opt("default", "config preset the field options are applied to", choices=tuple(PRESETS))
    out: Optional[str] = _opt(None, "results folder; the run is saved there (and reused if it exists)")


@dataclasses.dataclass(frozen=True)
class ReproduceOptions(Common):
    """``immorl-jax reproduce``: Experiments 1 and 2, every env, method and condition."""

    quick: bool = _opt(False, "a tenth of every budget (the 'quick' preset): a smoke run of the whole paper")
    out: Optional[str] = _opt(None, "results folder (default: results/paper-quick or results/paper)")
    envs: Tuple[str, ...] = _opt(("sar", "dst", "rg"), "grid worlds", choices=ENV_NAMES)
    methods: Tuple[str, ...] = _opt(REPRODUCE_METHODS, "methods (default: the paper's and null, the scores' reference)",
                                    choices=methods.names())
    conditions: Tuple[str, ...] = _opt(CONDITIONS, "conditions", choices=CONDITIONS)
    set: Tuple[str, ...] = _opt((), "IMMORLConfig overrides as FIELD=VALUE, e.g. --set alpha=0.2 layout=random")
    figures: bool = _opt(True, "draw the report's PNG figures (needs matplotlib: the 'report' extra)")


@dataclasses.dataclass(frozen=True)
class AblateOptions(Common):
    """``immorl-jax ablate NAME``: one named ablation as a sweep."""

    name: str = _opt(None, "the ablation: " + "; ".join(f"{k} ({v.doc})" for k, v in ABLATIONS.items()),
                     choices=tuple(ABLATIONS), positional=True)
    env: str = _opt("dst", "grid world", choices=ENV_NAMES)
    method: str = _opt(methods.DEFAULT, "the method whose choice is ablated", choices=methods.names())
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
    envs: Tuple[str, ...] = _opt(("sar", "dst", "rg"), "grid worlds", choices=ENV_NAMES)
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
            kw["choices"] = meta["choices"]
        if meta.get("positional"):
            parser.add_argument(f.name, **kw)
            continue
        kw["default"] = f.default
        if hint is bool:
            parser.add_argument(_flag(f.name), action=argparse.BooleanOptionalAction, dest=f.name, **kw)
            continue
        kw["help"] += f" (default: {' '.join(map(str, f.default)) if isinstance(f.default, tuple) else f.default})"
        if typing.get_origin(hint) is tuple:
            kw["nargs"] = "+"
        elif hint is int:
            kw["type"] = int
        parser.add_argument(_flag(f.name), dest=f.name, metavar=f.name.upper() if "choices" not in kw else None, **kw)


def build(cls, args: argparse.Namespace):
    """The ``cls`` instance from parsed ``args`` (lists become tuples, so it stays hashable)."""
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


# --- IMMORLConfig fields as options of `run` ------------------------------------------------------


def _literal(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text  # a name, such as layout=random


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """Every ``IMMORLConfig`` field as ``--field-name`` (default: the preset's value)."""
    group = parser.add_argument_group("config fields (IMMORLConfig; default: the preset's value)")
    hints = typing.get_type_hints(IMMORLConfig)
    for f in dataclasses.fields(IMMORLConfig):
        hint = hints[f.name]
        kw = {"help": f"{FIELD_HELP[f.name]} (default: {f.default})", "default": None, "dest": f"cfg_{f.name}"}
        allowed = choices()
        if f.name in allowed:
            kw["choices"] = allowed[f.name]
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
    return {f.name: getattr(args, f"cfg_{f.name}") for f in dataclasses.fields(IMMORLConfig)
            if getattr(args, f"cfg_{f.name}") is not None}


def parse_sets(items) -> dict:
    """``FIELD=VALUE`` strings as a dict (values as Python literals where they parse)."""
    out = {}
    for item in items:
        field, sep, text = item.partition("=")
        if not sep or not field:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        out[field] = _literal(text)
    return out
