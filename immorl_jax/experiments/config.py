"""The run config and its presets (paper sections 4-5.1; SPEC sections 3-7).

A run's config is two parts (SPEC's opening: every default a named field, so an ablation is a
changed field, never a code edit):

- the **shared** part, the same for every method: the budget, S-QL, the test protocol and the
  condition (``SharedSettings``, declared here);
- the **method's own** part, declared in the method's module as its ``Settings`` dataclass
  (``immorl_jax.methods``): OLS's ``episodes_per_weight``, IM-MORL's DDPG rates, ...

``IMMORLConfig`` joins them behind one flat namespace of field names, so a field is set the
same way whoever owns it: ``IMMORLConfig(method=name, episodes_per_weight=25)``,
``config.replace(warmup_proposals=40)``, ``preset("quick", method=m)``, ``--episodes-per-weight``.
A config keeps the values given for *other* methods' fields too (a preset sets every method's
budget), so ``replace(method=...)`` carries them over; its run reads the shared part and its own
method's part only (``used_fields``).

What a run's *program* depends on is narrower still: ``RunStatic`` (what sets shapes and loop
lengths: the shared static fields and the method's ``Static``) is the key of one compilation;
``RunNumbers`` (alpha, epsilon, gamma, the condition flag, the method's ``Numbers`` and the
traced choices) is traced, so a sweep over them ``vmap``s in one compiled program, and both
conditions of an (env, method) share a program.

Presets: ``"default"`` (SPEC's choices), ``"quick"`` (a tenth of every budget), ``"paper"`` (the
paper's literal values where they differ and fit a 2,500-episode budget: predictor learning
rate 0.09, 100 episodes per proposal, Eq. 4's robustness on the raw returns) and
``"paper-budget"`` (the paper's literal budget too).
The paper's 200-sample warm-up cannot fit inside its own budget (200 proposals x up to 100
episodes > 2,500 episodes), so ``paper`` keeps the warm-up at a fifth of its 25 proposals;
``paper-budget`` runs all 200 *before* the 2,500 training episodes (section 4.2: "before the
beginning of the training process"; ``warmup_budget="outside"``), so IM-MORL and RM-MORL see
22,500 episodes to the baselines' 2,500, and OLS spends the budget its queue leaves unused
(``ols_remainder="refine"``). Every result records the episodes each method used
(``result["episodes"]``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, Tuple

from flax import struct

from immorl_jax import methods as method_registry
from immorl_jax import settings, validation
from immorl_jax.choices import TRACED
from immorl_jax.choices import index as choice_index
from immorl_jax.learners import budget
from immorl_jax.learners.sql import SQLHyperparams
# the shared part's names are the config's too (experiments.CONDITIONS, protocol's draws, ...)
from immorl_jax.shared_settings import (  # noqa: F401
    CONDITIONS, LAYOUTS, SHARED_FIELDS, SHARED_SETTINGS, TEST_PREFERENCE_DRAWS, SharedSettings,
)


@dataclasses.dataclass(frozen=True)
class RunStatic:
    """The shape-setting part of a run's config: the hashable key of one compilation (a
    ``jit`` static argument; SPEC 1's static part). The shared fields, then the method's own
    ``Static`` (``own``).

    The layout is part of the env (and so of its hash); the condition is traced
    (``RunNumbers.nonstationary``).
    """

    method: str  # a name of immorl_jax.methods.names()
    n_episodes: int  # training episodes of the run (paper 5.1.1: 2,500)
    q_kind: str  # S-QL's table: "scalar" or "vector" (SPEC 3)
    q_init: str  # a fresh table's entries: "zeros" or "optimistic"
    relocate_every: int  # episodes between moves in the non-stationary condition
    relocate_fraction: float  # share of the objects that move (rounded up)
    test_preferences: int  # test preferences per run (paper 5.1.2: 10)
    test_episodes_per_preference: int  # test episodes held at each (paper: 250)
    test_preference_draw: str  # "fixed": one set for every run (SPEC 7); "per-run": from each run's key
    test_preference_seed: int  # the key of the fixed set
    eval_episodes: int  # greedy rollouts measuring a policy's value (zero-shot; OLS's, TLO's set)
    # 0: the episode budget; else the power of two at or above step_budget (learners.budget:
    # the size a step-budgeted program is built for, so a budget in its bucket shares it)
    step_bucket: int
    own: Any  # the method's Static (a frozen dataclass)

    def traced(self, choices) -> "RunStatic":
        """This config inside a compiled run: its traced choices (``TRACED_CHOICES`` and the
        method's ``traced_choices``; ``immorl_jax.choices``) replaced by their traced indices
        from ``RunNumbers.choices``, so the code that acts on them selects, not branches (SPEC 1)."""
        shared = {f: v for f, v in choices.items() if f in TRACED_CHOICES}
        own = {f: v for f, v in choices.items() if f not in TRACED_CHOICES}
        return dataclasses.replace(self, **shared, own=dataclasses.replace(self.own, **own) if own else self.own)


@struct.dataclass
class RunNumbers:
    """The traced part of a run's config (SPEC 1): float32 scalars (or stacked arrays for a vmapped
    sweep). The shared numbers, then the method's own ``Numbers`` (``own``)."""

    alpha: Any  # S-QL learning rate
    epsilon: Any  # S-QL exploration rate
    gamma: Any  # S-QL discount
    nonstationary: Any  # 1.0 for condition="non-stationary", else 0.0: one program serves both
    step_budget: Any  # training steps per run (0: the episode budget; learners.budget)
    initial_epsilon: Any  # epsilon at the run's first step under the schedule
    epsilon_decay_steps: Any  # steps of the linear decay to epsilon (0: no schedule)
    own: Any  # the method's Numbers (a flax struct)
    # the traced choices, {field: index of the value in its allowed names} (immorl_jax.choices):
    # TRACED_CHOICES and the method's own traced_choices
    choices: Any = None

    @property
    def sql(self) -> SQLHyperparams:
        """S-QL's hyperparameters (Algorithm 1): alpha, epsilon, gamma."""
        return SQLHyperparams(alpha=self.alpha, epsilon=self.epsilon, gamma=self.gamma)


# The fields every method shares: those of RunStatic and RunNumbers, the layout (part of the
# env) and the condition (traced as RunNumbers.nonstationary).
SHARED_STATIC_FIELDS = tuple(f.name for f in dataclasses.fields(RunStatic) if f.name not in ("own", "step_bucket"))
# Shared choices between computations of the same shapes: traced (immorl_jax.choices), so a
# setting of one is not a program of its own.
TRACED_CHOICES = ("q_init", "test_preference_draw")
SHARED_NUMBER_FIELDS = ("alpha", "epsilon", "gamma")


# --- the namespace of field names: the shared ones and every registered method's own ---------


def owners() -> Dict[str, Tuple[type, ...]]:
    """``{field: the settings classes declaring it}``: ``SharedSettings`` for the shared fields,
    then every registered method's ``Settings`` (two methods may share a field, as IM-MORL and
    RM-MORL share all of theirs; the registry refuses one that reuses a shared field's name).
    """
    out: Dict[str, Tuple[type, ...]] = {f: (SharedSettings,) for f in SHARED_SETTINGS}
    for m in method_registry.all_methods():
        for f in settings.names(m.Settings):
            if m.Settings not in out.get(f, ()):
                out[f] = out.get(f, ()) + (m.Settings,)
    return out


def field_names() -> Tuple[str, ...]:
    """Every config field: ``method``, the shared ones, then the registered methods' own."""
    return ("method",) + tuple(owners())


def methods_reading(field: str) -> Tuple[str, ...]:
    """The registered methods whose own settings include ``field`` (empty for a shared one)."""
    return tuple(m.name for m in method_registry.all_methods() if field in settings.names(m.Settings))


def default(field: str):
    """The default of a config field (a method's field: that of the first method declaring it)."""
    if field == "method":
        return method_registry.DEFAULT
    validation.check_known_keys("config field", [field], field_names())
    return settings.field(owners()[field][0], field).default


def help_of(field: str) -> str:
    """The one-line help of a config field (the CLI's ``--help``)."""
    if field == "method":
        return "a registered method (immorl_jax.methods.names())"
    validation.check_known_keys("config field", [field], field_names())
    return settings.field(owners()[field][0], field).metadata["help"]


def allowed(field: str) -> Tuple[str, ...]:
    """The allowed names of a name-valued config field (``method``: the registry's)."""
    if field == "method":
        return method_registry.names()
    return settings.field(owners()[field][0], field).metadata["choices"]


def choices() -> Dict[str, Tuple[str, ...]]:
    """The allowed values of every name-valued field, the methods (the registry's) included."""
    out = {"method": method_registry.names()}
    for name, classes in owners().items():
        meta = settings.field(classes[0], name).metadata
        if "choices" in meta:
            out[name] = meta["choices"]
    return out


def traced_fields() -> Tuple[str, ...]:
    """The config fields that are traced for the method that reads them: the shared numbers and
    choices, every registered method's ``Numbers`` and ``traced_choices`` (a sweep over one is
    one program: SPEC 1)."""
    own = {f.name for m in method_registry.all_methods() for f in dataclasses.fields(m.Numbers)}
    own |= {f for m in method_registry.all_methods() for f in m.traced_choices}
    return SHARED_NUMBER_FIELDS + TRACED_CHOICES + tuple(f for f in field_names() if f in own)


class IMMORLConfig:
    """Everything one run needs: ``method``, the shared settings (``SharedSettings``) and the
    method's own (its ``Settings``), behind one flat namespace of field names (SPEC 3-7).

    ``IMMORLConfig(method=name, episodes_per_weight=25)`` builds one; every value is checked on
    the spot (a ``ValueError`` names the field and what is allowed), then the method's checks of
    the whole config (``Method.check_config``). A field of another registered method is kept,
    not used, so that ``replace(method=...)`` and the presets carry it; a name no method
    declares is refused. The config is frozen and hashable.
    """

    __slots__ = ("method", "shared", "own", "others")

    def __init__(self, method: str = method_registry.DEFAULT, **fields):
        m = method_registry.get(method)  # an unknown name: the allowed ones, the closest
        table = owners()
        validation.check_known_keys("config field", fields, ("method",) + tuple(table))
        if fields.get("step_budget") is not None:
            # under a budget in steps a method spends all of it: its whole_budget fields not
            # given take their whole-budget values (OLS's ols_remainder="refine"; SPEC 7)
            fields = {**m.whole_budget, **fields}
        own_names = set(settings.names(m.Settings))
        shared = settings.build(SharedSettings, {k: v for k, v in fields.items() if k in SHARED_SETTINGS})
        own = settings.build(m.Settings, {k: v for k, v in fields.items() if k in own_names})
        others = []
        for k, v in fields.items():
            if k in SHARED_SETTINGS or k in own_names:
                continue
            classes = table[k]
            v = settings.check_value(classes[0], k, v)
            if any(v != settings.field(c, k).default for c in classes):  # only what differs is kept
                others.append((k, v))
        for name, value in (("method", method), ("shared", shared), ("own", own), ("others", tuple(sorted(others)))):
            object.__setattr__(self, name, value)
        _check_step_budget(self)
        # The method's own checks (budget splits, ...): only the method that reads a field checks
        # it, so a short IM-MORL run is not refused for an OLS setting it does not use.
        m.check_config(self)

    # ------------------------------------------------------------ the flat namespace
    def __getattr__(self, name: str):
        if name in IMMORLConfig.__slots__ or name.startswith("__"):
            raise AttributeError(name)
        if name in SHARED_SETTINGS:
            return getattr(self.shared, name)
        if name in settings.names(type(self.own)):
            return getattr(self.own, name)
        for k, v in self.others:
            if k == name:
                return v
        table = owners()
        if name in table:  # another method's field at its default
            return settings.field(table[name][0], name).default
        raise AttributeError(f"IMMORLConfig has no field {name!r}")

    def __setattr__(self, name, value):
        raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}: IMMORLConfig is frozen; use replace")

    def __delattr__(self, name):
        raise dataclasses.FrozenInstanceError(f"cannot delete field {name!r}: IMMORLConfig is frozen")

    def _key(self):
        return (self.method, self.shared, self.own, self.others)

    def __eq__(self, other):
        return isinstance(other, IMMORLConfig) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def __reduce__(self):  # pickled (a Dask task) as the fields it was given
        return (_rebuild, (self.given(),))

    def __repr__(self):
        body = ", ".join(f"{k}={v!r}" for k, v in self.as_dict().items())
        return f"IMMORLConfig({body})" + (f" (other methods' fields: {dict(self.others)})" if self.others else "")

    # ------------------------------------------------------------ views
    def given(self) -> Dict[str, Any]:
        """Every field's value as ``IMMORLConfig(**given())`` rebuilds this config: the method,
        the shared and own fields, and the other methods' fields that differ from their
        defaults."""
        return {**self.as_dict(), **dict(self.others)}

    def as_dict(self) -> Dict[str, Any]:
        """The run's config as a flat dict, as the results file records it: ``method``, the
        shared fields and the method's own."""
        return {"method": self.method, **settings.as_dict(self.shared), **settings.as_dict(self.own)}

    @property
    def n_proposals(self) -> int:
        """IM-MORL / RM-MORL: proposals per run (``n_episodes / episodes_per_proposal``; SPEC 5)."""
        return self.n_episodes // self.episodes_per_proposal

    def replace(self, **changes) -> "IMMORLConfig":
        """A copy with ``changes`` applied (any field: shared, this method's or another's);
        unknown field names are refused."""
        validation.check_known_keys("config field", changes, field_names())
        given = self.given()
        if "step_budget" in changes and (changes["step_budget"] is None) != (self.step_budget is None):
            # a whole_budget field at the value this config's budget gave it follows the new
            # budget (an OLS config's ``replace(step_budget=N)`` spends N)
            m = method_registry.get(changes.get("method", self.method))
            for f, whole in m.whole_budget.items():
                was = whole if self.step_budget is not None else settings.field(m.Settings, f).default
                if f not in changes and given.get(f) == was:
                    given.pop(f, None)
        return IMMORLConfig(**{**given, **changes})

    @property
    def method_object(self) -> method_registry.Method:
        """The registered method this config runs."""
        return method_registry.get(self.method)

    @property
    def numbers(self) -> RunNumbers:
        """The traced fields (shared, and the method's own), as Python floats (SPEC 1)."""
        method = self.method_object
        traced = TRACED_CHOICES + tuple(method.traced_choices)
        return RunNumbers(
            **{f: float(getattr(self, f)) for f in SHARED_NUMBER_FIELDS},
            nonstationary=float(self.condition == "non-stationary"),
            step_budget=float(self.step_budget or 0),
            initial_epsilon=float(self.initial_epsilon),
            epsilon_decay_steps=float(self.epsilon_decay_steps or 0),
            own=method.numbers_of(self),
            choices={f: choice_index(getattr(self, f), allowed(f)) for f in traced},
        )

    @property
    def static(self) -> RunStatic:
        """The shape-setting fields the method's program depends on: the key of one compilation
        (the traced choices as ``choices.TRACED``; SPEC 1)."""
        return RunStatic(**{f: TRACED if f in TRACED_CHOICES else getattr(self, f) for f in SHARED_STATIC_FIELDS},
                         step_bucket=budget.bucket(self.step_budget),
                         own=self.method_object.static_of(self))

    def used_fields(self) -> Tuple[str, ...]:
        """The fields this config's run depends on: the shared ones and its method's own."""
        return tuple(self.as_dict())


def _check_step_budget(config: "IMMORLConfig") -> None:
    """The step budget's and the epsilon schedule's checks across fields (SPEC 7)."""
    if config.epsilon_decay_steps is not None and config.step_budget is None:
        raise ValueError(
            f"epsilon_decay_steps ({config.epsilon_decay_steps}) needs a step_budget: the schedule runs on the "
            "run's step clock, which only a budget in steps fixes in advance (set step_budget, or leave "
            "epsilon_decay_steps=None for a constant epsilon)"
        )
    if config.step_budget is not None and not config.method_object.takes_step_budget:
        raise ValueError(
            f"step_budget ({config.step_budget}) is not taken by method={config.method!r}: its training does not "
            "split a budget in steps (Method.takes_step_budget, Method.plan); use its episode budget"
        )
    if config.step_budget is not None and config.condition != "stationary":
        raise ValueError(
            f"step_budget ({config.step_budget}) needs condition='stationary': the non-stationary condition "
            "moves objects every relocate_every episodes (SPEC 2), a clock a budget in steps does not keep; "
            "use the episode budget (step_budget=None) for condition='non-stationary'"
        )


def _rebuild(given: Dict[str, Any]) -> IMMORLConfig:
    return IMMORLConfig(**given)


PRESETS: Dict[str, Dict[str, object]] = {
    "default": {},
    "paper": {"predictor_lr": 0.09, "episodes_per_proposal": 100, "warmup_proposals": 5,
              "robustness_returns": "raw"},
    "paper-budget": {"predictor_lr": 0.09, "episodes_per_proposal": 100, "warmup_proposals": 200,
                     "warmup_budget": "outside", "robustness_returns": "raw", "ols_remainder": "refine"},
    # A tenth of every budget, for a smoke run of the whole paper (``immorl-jax reproduce
    # --quick``), where compilation, not the runs, is most of the time.
    "quick": {
        "n_episodes": 250, "episodes_per_proposal": 5, "warmup_proposals": 10,
        "predictor_fit_steps": 100, "predictor_steps_per_sample": 5,
        "explorer_updates_per_proposal": 4, "episodes_per_weight": 25,
        "test_episodes_per_preference": 25, "eval_episodes": 5,
    },
}


def preset(name: str = "default", **overrides) -> IMMORLConfig:
    """The named preset with ``overrides`` (config field names) applied (SPEC's opening: a ``paper``
    preset holds the paper's literal values; STYLE 4)."""
    validation.check_choice("preset", name, tuple(PRESETS))
    validation.check_known_keys("config field", overrides, field_names())
    return IMMORLConfig(**{**PRESETS[name], **overrides})
