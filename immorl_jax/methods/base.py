"""What a method is: the one interface every method of Experiment 2 fills in (paper section
5.1.2; SPEC sections 1, 6 and 7).

A method is a subclass of ``Method`` in one module, registered by name
(``immorl_jax.methods.register``). It owns everything about itself:

- **its settings**: ``Settings``, a frozen dataclass of its own config fields, each with its
  default, help line and check (``immorl_jax.settings.setting``); the config
  (``experiments.IMMORLConfig``), the presets and the CLI's options (``immorl-jax run --method
  NAME --help``) take them from there. Of these, ``Static`` (a frozen dataclass) names the
  shape-setting fields its program reads and ``Numbers`` (a ``flax.struct``) the traced numbers.
  A run's program depends on the shared part of the config (``experiments.config.RunStatic``:
  budget, S-QL, test protocol) and on these two only, so a field another method reads does not
  retrace this one;
- **how it trains** (``train``) and **what it holds** at the end (a region bank, a coverage
  set, nothing);
- **how it starts a test preference** (``start``) and **what it keeps doing there**
  (``finish``: IM-MORL's bank goes on committing, OLS's set stays frozen);
- what of its run goes into the results (``summarize``: extra per-seed metrics, printed as
  ``metric_labels`` names them, and extra fields;
  ``held_record``: the arrays of what it holds worth saving; ``experience``: the episodes its
  training used);
- its **label**, **plot colour** and **order** in tables and figures, its **role** in the
  paper's claims, and **the paper's numbers** for it (SPEC 8), if any.

Everything traced (``train``, ``start``, ``finish``) is written for one seed; the runner
(``experiments.program``) ``vmap``s it over seeds.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar, Dict, Mapping, Optional, Tuple

import chex
import jax
from flax import struct

from immorl_jax.envs.layouts import RUN_STREAMS
from immorl_jax.learners import budget

# A method's part in the paper's claims (the report's verdicts are phrased over roles, so a
# new method takes part by declaring one):
PROPOSED = "proposed"  # the method the paper proposes (IM-MORL)
BASELINE = "baseline"  # a baseline the paper compares it with (OLS, TLO)
CONTROL = "control"  # the proposed method with one part replaced (RM-MORL: random proposals)
REFERENCE = "reference"  # not a learner of the paper: a reference row (null: no training)
# a multi-policy method of today's literature beside the paper's (GPI-LS, MPMOQL-OLS): in the
# report's tables, not in the paper's claims
PEER = "peer"
OTHER = "other"  # anything else (an outside package's method)
ROLES = (PROPOSED, BASELINE, CONTROL, REFERENCE, PEER, OTHER)


@dataclasses.dataclass(frozen=True)
class NoSettings:
    """The ``Settings`` of a method with no config field of its own."""


@dataclasses.dataclass(frozen=True)
class NoStatic:
    """The ``Static`` of a method that reads no shape-setting field of its own."""


@struct.dataclass
class NoNumbers:
    """The ``Numbers`` of a method that reads no traced number of its own."""


@struct.dataclass
class Trained:
    """What ``Method.train`` leaves, for one seed (SPEC 1: the runner ``vmap``s it over seeds)."""

    records: Any  # the method's per-step training records (a pytree of arrays)
    held: Any  # what the method holds at the end: its bank, coverage set, ... (a pytree)
    params: Any  # the env params (layout) in force when training ends


def run_streams(env, key: chex.PRNGKey, params):
    """``(layout, (k1, k2, k3))``: the run's initial layout and its three other streams.

    ``params`` is the run's initial layout already (``experiments.layouts.run_layouts`` draws it on
    the host from the first of the key's ``RUN_STREAMS``, screened for a trade-off, before the
    run's program), so all methods of run i start on the same layout: SPEC 7's paired runs.
    Every method splits its run key the same way and uses the other three streams.
    """
    _, *rest = jax.random.split(key, RUN_STREAMS)
    return params, tuple(rest)


class Method(abc.ABC):
    """The interface of a method (SPEC 1: one module per method, registered by name). Subclass it,
    fill in the class attributes, implement ``train`` and ``start`` (and ``finish``, ``summarize``,
    ``check`` where the method needs them), then ``immorl_jax.methods.register(MyMethod())``.

    The traced methods receive ``run`` (``experiments.config.RunStatic``: the shared static
    config, this method's ``Static`` as ``run.own``) and ``numbers``
    (``experiments.config.RunNumbers``: alpha, epsilon, gamma, the condition flag; this
    method's ``Numbers`` as ``numbers.own``), and ``clk`` (``learners.nonstationary.Clock``),
    which they hand to ``learners.nonstationary.segment`` for every stretch of S-QL so the
    non-stationary condition's moves happen on the run's one clock.
    """

    name: ClassVar[str] = ""  # the registry key (the CLI's --method value)
    label: ClassVar[str] = ""  # as tables and figures print it, e.g. "IM-MORL"
    doc: ClassVar[str] = ""  # one line for --help and docs
    order: ClassVar[int] = 100  # position in tables and figures (lower first)
    colour: ClassVar[str] = "tab:gray"  # matplotlib colour of its bars and lines
    role: ClassVar[str] = OTHER  # one of ROLES
    predicts_rewards: ClassVar[bool] = False  # records a reward predictor's error (Table 4)
    metric_labels: ClassVar[Mapping[str, str]] = {}  # printed names of its own per-seed metrics
    # its training splits a step budget over its S-QL segments (``Method.plan``): a config with
    # step_budget is refused for a method that does not say so, rather than run on episodes
    takes_step_budget: ClassVar[bool] = False
    # config fields with which it spends the whole of a training budget (OLS, whose queue may
    # empty first: ols_remainder="refine"): a config with a step_budget takes them where they
    # are not given (IMMORLConfig), so a budget in steps is spent
    whole_budget: ClassVar[Mapping[str, Any]] = {}
    # its own config fields: a frozen dataclass of immorl_jax.settings.setting fields (defaults,
    # help, checks); Static and Numbers name some of them (every one a program reads)
    Settings: ClassVar[type] = NoSettings
    Static: ClassVar[type] = NoStatic
    Numbers: ClassVar[type] = NoNumbers
    # fields of its Static that only choose between computations of the same shapes: traced
    # (``immorl_jax.choices``), so their settings share one program; the code acting on one
    # asks ``choices.is_(run.own.field, allowed, name)``
    traced_choices: ClassVar[Tuple[str, ...]] = ()
    # SPEC 8's numbers for this method: {"prediction_error": {env: (mean, std)}, and for
    # Tables 5-8 {"sum_of_medians" | "hypervolume": {condition: {env: mean}}}}.
    paper: ClassVar[Mapping[str, Mapping]] = {}

    # ---------------------------------------------------------------- config
    def static_of(self, config) -> Any:
        """This method's ``Static`` from a full ``IMMORLConfig`` (its traced choices as
        ``choices.TRACED``: the program's key does not depend on them). SPEC 1's static part."""
        from immorl_jax.choices import TRACED

        return self.Static(**{f.name: TRACED if f.name in self.traced_choices else getattr(config, f.name)
                              for f in dataclasses.fields(self.Static)})

    def numbers_of(self, config) -> Any:
        """This method's ``Numbers`` (Python floats) from a full ``IMMORLConfig``: SPEC 1's traced part."""
        return self.Numbers(**{f.name: float(getattr(config, f.name)) for f in dataclasses.fields(self.Numbers)})

    def fields(self) -> Tuple[str, ...]:
        """The config fields this method reads beyond the shared ones."""
        return tuple(f.name for cls in (self.Static, self.Numbers) for f in dataclasses.fields(cls))

    def check_config(self, config) -> None:
        """Checks across fields of the config, made when an ``IMMORLConfig`` naming this method
        is built, after each field's own check (raise ``ValueError`` naming the field and what
        is allowed)."""

    def check(self, env, config) -> None:
        """Checks that need the env too (e.g. its objective count), made before compiling."""

    # ---------------------------------------------------------------- traced, one seed
    def plan(self, run, numbers, n_segments: int, episodes_per_segment: int):
        """The run's budget over ``n_segments`` stretches of S-QL (``learners.budget.Plan``; SPEC
        7's step budget): hand ``learners.nonstationary.segment`` segment k's
        ``plan.hp_of(k)``, ``plan.rows`` episodes and ``plan.capped``, and a step budget is
        honoured (set ``takes_step_budget``)."""
        return budget.plan(run, numbers, n_segments, episodes_per_segment)

    @abc.abstractmethod
    def train(self, key: chex.PRNGKey, env, clk, params, run, numbers) -> Trained:
        """Trains for ``run.n_episodes`` episodes of the run's clock (episodes 0 .. n - 1): the
        training phase of SPEC 7 (paper section 5.1)."""

    @abc.abstractmethod
    def start(self, env, run, params, held, w) -> Tuple[chex.Array, chex.Array]:
        """``(q_init, source)``: the table S-QL starts from at test preference ``w`` and where it
        came from (a bank region, a coverage-set slot; -1 for a fresh table). SPEC 7's starting
        policy."""

    def acting(self, env, run, params, w):
        """The preference the test phase acts on at ``w`` (its greedy rollouts and S-QL; SPEC 7):
        ``w`` itself (linear scalarization) by default, or a rule of the method's own that
        ``learners.sql`` takes in its place (TLO's ``learners.tlo.TLOPreference``), so a method
        runs at test time the policy its start was chosen by. Returns are scalarized by ``w``
        either way."""
        return w

    def finish(self, env, run, params, held, w, q, returns) -> Any:
        """What the method holds after a test preference's episodes (``params``: the layout in
        force at their end, ``q``: S-QL's table, ``returns``: its scalarized episode returns).
        By default it keeps what it held (SPEC 7: of the paper's methods only IM-MORL's bank goes
        on updating)."""
        return held

    # ---------------------------------------------------------------- results (numpy)
    def summarize(self, train_records) -> Tuple[Dict[str, list], Dict[str, Any]]:
        """``(per_seed_metrics, extra_fields)`` for the results file, from the training
        records (numpy, leading seed axis). Per-seed metrics are lists of one float per
        seed (the runner adds their mean and std); extra fields are JSON-ready."""
        return {}, {}

    def held_record(self, held) -> Dict[str, Any]:
        """The arrays of what the method holds that the results file keeps."""
        return {}

    def experience(self, run, train_records) -> Optional[Dict[str, Any]]:
        """The environment episodes its training used, per seed, from the training records
        (numpy, leading seed axis) and ``run`` (the ``RunStatic``): ``{"learning": S-QL
        episodes whose experience the method kept, "evaluation": greedy rollouts that measured a
        policy's value}``, each (seeds,) ints. A comparison is fair only at equal experience,
        so the results (``result["episodes"]``) and the report carry it. None: not reported."""
        return None

    def env_steps(self, run, train_records) -> Optional[Dict[str, Any]]:
        """The environment steps of the episodes ``experience`` counts, per seed, from the training
        records: ``{"learning": ..., "evaluation": ...}``, each (seeds,) ints
        (``result["env_steps"]``), so experience compares in steps as well as in episodes (a
        method of long episodes sees more of the world per episode). None: not reported."""
        return None

    def __repr__(self) -> str:
        return f"<method {self.name!r}: {self.label}>"
