"""Settings: the frozen dataclasses a run's options are declared in, each field with its default,
its help line and its check (SPEC's opening: every default is a named config field).

The shared part of a run's config (``experiments.config.SharedSettings``) and each method's own
part (``Method.Settings``, in the method's module) are declared the same way::

    @dataclasses.dataclass(frozen=True)
    class Settings:
        episodes_per_weight: int = setting(250, "OLS: S-QL episodes per popped corner weight", positive=True)
        ols_epsilon: float = setting(0.01, "OLS: the improvement a policy needs to join the set", low=0.0)

From these declarations the config checks a value (``check``), the CLI builds its options (help,
choices, type) and the docs list the defaults, so a new setting is one line in one place.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Any, Callable, Dict, Optional, Tuple

from immorl_jax import validation


def setting(default, help: str, *, choices: Optional[Tuple] = None,  # noqa: A002  (argparse's word)
            low: Optional[float] = None, high: Optional[float] = None, low_open: bool = False,
            high_open: bool = False, positive: bool = False,
            check: Optional[Callable[[Any], Any]] = None) -> Any:
    """A settings field: its ``default``, a one-line ``help`` and how a value is checked (SPEC's
    opening: every default a named config field).

    Args:
        default: the value when none is given (SPEC's choice).
        help: one line for ``--help`` and the docs; it names the paper's or SPEC's section.
        choices: the allowed names of a name-valued field.
        low, high, low_open, high_open: the range of a number field (None: unbounded).
        positive: a count, an int >= 1.
        check: ``check(value) -> value`` for anything else (raise ``ValueError`` naming the
            field); what it returns is stored, so it may normalise (a list to a tuple, say).
    """
    meta = {"help": help}
    if choices is not None:
        meta["choices"] = tuple(choices)
    if low is not None or high is not None:
        meta["range"] = (low, high, low_open, high_open)
    if positive:
        meta["positive"] = True
    if check is not None:
        meta["check"] = check
    return dataclasses.field(default=default, metadata=meta)


# Settings classes are read on every config a study builds (hundreds), and resolving their
# annotations is the slow part: each class's tables are built once (classes are immutable).


@functools.lru_cache(maxsize=None)
def names(cls) -> Tuple[str, ...]:
    """The field names of the settings class ``cls``."""
    return tuple(f.name for f in dataclasses.fields(cls))


@functools.lru_cache(maxsize=None)
def _fields(cls) -> Dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def field(cls, name: str) -> dataclasses.Field:
    """The field ``name`` of the settings class ``cls``."""
    return _fields(cls)[name]


@functools.lru_cache(maxsize=None)
def _types(cls) -> Dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def types(cls) -> Dict[str, Any]:
    """``{name: type}`` of ``cls``'s fields (annotations resolved)."""
    return dict(_types(cls))


def check_value(cls, name: str, value):
    """``value`` for the field ``name`` of ``cls``, checked (and normalised by the field's own
    ``check``); a ``ValueError`` names the field and what is allowed."""
    f = field(cls, name)
    meta, kind = f.metadata, _types(cls)[name]
    if "choices" in meta:
        validation.check_choice(name, value, meta["choices"])
    elif kind is bool:
        validation.check_bool(name, value)
    if meta.get("positive"):
        validation.check_positive_int(name, value)
    if "range" in meta:
        low, high, low_open, high_open = meta["range"]
        validation.check_number(name, value, low=low, high=high, low_open=low_open, high_open=high_open, scalar=True)
    if "check" in meta:
        value = meta["check"](value)
    return value


def build(cls, values: Dict[str, Any]):
    """An instance of the settings class ``cls`` from ``values`` (the rest at their defaults),
    every field checked."""
    given = {name: check_value(cls, name, v) for name, v in values.items()}
    return cls(**given)


def as_dict(obj) -> Dict[str, Any]:
    """``{name: value}`` of a settings instance (shallow: tuples stay tuples)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
