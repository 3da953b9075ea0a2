"""Every bad input we try at a public entry point, the error it gets, and the docs table of them.

Each case names what must appear in the message, written by hand from the rule being broken:
the field (or option) and what is allowed (the values, the range, the closest name). The test
checks the error's type and those words; it also checks no case reaches jax or XLA (every error
is raised before anything is traced, so its traceback ends in our code, not theirs).

``docs/errors.md`` is this table rendered with the messages the library prints today;
``test_the_docs_table_is_current`` fails when a message changes without the docs. Rewrite it
with ``IMMORL_WRITE_DOCS=1 python -m pytest tests/test_bad_inputs.py``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import traceback
from typing import Callable, Optional, Sequence, Tuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import immorl_jax
from immorl_jax import metrics
from immorl_jax.baselines import coverage_set, ols
from immorl_jax.envs.layouts import random_layout, relocate
from immorl_jax.experiments import ablations, experiment1, experiment2, jobs, program, training
from immorl_jax.experiments import robustness as study
from immorl_jax.experiments import config as C
from immorl_jax.explorers import ddpg, predictor, replay
from immorl_jax.learners import sql, tlo
from immorl_jax.preferences import uniform_preference
from immorl_jax.rfpb import RFPB, FuzzySets, robustness

DOCS = os.path.join(os.path.dirname(__file__), os.pardir, "docs", "errors.md")
NAN = float("nan")
KEY = jax.random.key(0)
DST, DST_P = immorl_jax.make("dst")
RG, RG_P = immorl_jax.make("rg")
HALF = [0.5, 0.5]


@dataclasses.dataclass(frozen=True)
class Case:
    entry: str  # the entry point, as a user would write it
    bad: str  # what is wrong with the input
    call: Optional[Callable] = None  # raises the error (Python API) ...
    argv: Tuple[str, ...] = ()  # ... or the command line that fails (immorl-jax ...)
    words: Sequence[str] = ()  # must all appear in the message
    error: type = ValueError


def cli(*argv, words):
    return Case("immorl-jax " + argv[0], " ".join(argv[1:]), argv=argv, words=words, error=SystemExit)


CASES = [
    # --- environments
    Case("make", "unknown env name", lambda: immorl_jax.make("dsx"),
         words=["env name='dsx'", "'dst'", "'rg'", "'sar'", "did you mean 'dst'"]),
    Case("make", "misspelt override", lambda: immorl_jax.make("dst", colums=11),
         words=["override for env 'dst'", "'colums'", "did you mean 'columns'"]),
    Case("make", "unknown layout", lambda: immorl_jax.make("rg", layout="randm"),
         words=["layout='randm'", "'canonical'", "did you mean 'random'"]),
    Case("make", "max_steps of 0", lambda: immorl_jax.make("sar", max_steps=0), words=["max_steps", "positive integer"]),
    Case("make", "9 treasure values", lambda: immorl_jax.make("dst", values=[1.0] * 9), words=["values", "10 treasure values"]),
    Case("make", "a NaN treasure value", lambda: immorl_jax.make("dst", values=[NAN] + [1.0] * 9),
         words=["values", "finite"]),
    Case("make", "unknown value set", lambda: immorl_jax.make("dst", values="concav"),
         words=["values='concav'", "did you mean 'concave'"]),
    Case("make", "attack probability 1.5", lambda: immorl_jax.make("rg", attack_prob=1.5), words=["attack_prob", "[0, 1]"]),
    Case("env.step", "action 4", lambda: DST.step(KEY, DST.reset(KEY, DST_P)[1], 4, DST_P), words=["action", "0..3"]),
    Case("env.check_params", "another env's params", lambda: DST.check_params(RG_P),
         words=["params", "DSTParams", "'dst'", "RGParams"]),
    Case("env.check_params", "a NaN in the params", lambda: DST.check_params(DST_P.replace(time_penalty=jnp.float32(NAN))),
         words=["params.time_penalty", "finite"]),
    Case("envs.layouts.relocate", "a fraction of 0", lambda: relocate(DST, KEY, DST_P, 0.0), words=["fraction", "(0, 1]"]),
    Case("envs.layouts.random_layout", "RG's params for DST", lambda: random_layout(DST, KEY, RG_P),
         words=["params", "DSTParams", "RGParams"]),
    # --- learners
    Case("learners.train", "preference summing to 1.1", lambda: sql.train(KEY, DST, DST_P, [0.5, 0.6], 10),
         words=["w", "sum to 1", "1e-06", "normalize=True", "1.1"]),
    Case("learners.train", "3 weights for 2 objectives", lambda: sql.train(KEY, DST, DST_P, [0.2, 0.3, 0.5], 10),
         words=["w", "2 entries", "(3,)"]),
    Case("learners.train", "a NaN weight", lambda: sql.train(KEY, DST, DST_P, [NAN, 1.0], 10), words=["w", "finite"]),
    Case("learners.train", "a negative weight", lambda: sql.train(KEY, DST, DST_P, [-0.5, 1.5], 10), words=["w", ">= 0"]),
    Case("learners.train", "a string preference", lambda: sql.train(KEY, DST, DST_P, "0.5,0.5", 10),
         words=["w", "array of numbers"]),
    Case("learners.train", "normalize=True of all zeros", lambda: sql.train(KEY, DST, DST_P, [0.0, 0.0], 10, normalize=True),
         words=["w", "cannot be normalized", "sum to 0"]),
    Case("learners.train", "0 episodes", lambda: sql.train(KEY, DST, DST_P, HALF, 0), words=["n_episodes", "positive integer"]),
    Case("learners.train", "alpha 1.5", lambda: sql.train(KEY, DST, DST_P, HALF, 10, sql.SQLHyperparams(alpha=1.5)),
         words=["alpha", "[0, 1]", "1.5"]),
    Case("learners.train", "an int for a key", lambda: sql.train(0, DST, DST_P, HALF, 10),
         words=["key", "PRNG key", "jax.random.key(seed)"]),
    Case("learners.train", "RG's params for DST", lambda: sql.train(KEY, DST, RG_P, HALF, 10), words=["params", "DSTParams"]),
    Case("learners.train", "a Q-table of the wrong shape", lambda: sql.train(KEY, DST, DST_P, HALF, 10, q_init=np.zeros((5, 4))),
         words=["q_init", "(110, 4)", "(5, 4)"]),
    Case("learners.train", "unknown q_kind", lambda: sql.train(KEY, DST, DST_P, HALF, 10, q_kind="vec"),
         words=["q_kind='vec'", "did you mean 'vector'"]),
    Case("learners.train_batch", "one key for a batch", lambda: sql.train_batch(KEY, DST, DST_P, HALF, 10),
         words=["keys", "1-D array of typed PRNG keys", "jax.random.split"]),
    Case("learners.tlo.train", "preference summing to 0.9", lambda: tlo.train(KEY, DST, DST_P, [0.4, 0.5], 10),
         words=["w", "sum to 1"]),
    # --- the region bank
    Case("rfpb.RFPB", "1 objective", lambda: RFPB(1), words=["n_objectives", ">= 2"]),
    Case("rfpb.RFPB", "unknown robustness metric", lambda: RFPB(2, robustness="mean/sd"),
         words=["robustness='mean/sd'", "'mean/std'", "did you mean"]),
    Case("rfpb.RFPB.region_of", "preference summing to 0.4", lambda: RFPB(2).region_of([0.2, 0.2]),
         words=["w", "sum to 1", "normalize=True"]),
    Case("rfpb.FuzzySets", "medium set with b < a", lambda: FuzzySets(((0.0, 0.18, 0.35), (0.45, 0.28, 0.65), (0.57, 0.75, 1.0))),
         words=["medium", "a < b < c"]),
    Case("rfpb.robustness", "unknown metric", lambda: robustness(jnp.zeros(3), jnp.ones(3, bool), "median"),
         words=["metric='median'", "'mean'"]),
    # --- explorers
    Case("explorers.predictor.init", "0 regions", lambda: predictor.init(KEY, 0, 1e-3), words=["n_regions", "positive integer"]),
    Case("explorers.predictor.init", "learning rate 0", lambda: predictor.init(KEY, 7, 0.0), words=["learning_rate", "(0, 1]"]),
    Case("explorers.predictor.fit", "dropout 1.0",
         lambda: predictor.fit(KEY, predictor.init(KEY, 7, 1e-3), predictor.empty_dataset(4), 7, 5, 1.0),
         words=["dropout_rate", "[0, 1)"]),
    Case("explorers.ddpg.init", "a 0-wide state", lambda: ddpg.init(KEY, ddpg.DDPG(0, 2), ddpg.DDPGHyperparams()),
         words=["state_dim", "positive integer"]),
    Case("explorers.ddpg.init", "tau 0", lambda: ddpg.init(KEY, ddpg.DDPG(7, 2), ddpg.DDPGHyperparams(tau=0.0)),
         words=["tau", "(0, 1]"]),
    Case("explorers.ddpg.init", "negative OU sigma", lambda: ddpg.init(KEY, ddpg.DDPG(7, 2), ddpg.DDPGHyperparams(ou_sigma=-0.1)),
         words=["ou_sigma", "[0, inf)"]),
    Case("explorers.replay.empty", "capacity 0", lambda: replay.empty(0, 7, 2), words=["capacity", "positive integer"]),
    Case("preferences.uniform_preference", "0 objectives", lambda: uniform_preference(KEY, 0),
         words=["n_objectives", "positive integer"]),
    # --- baselines
    Case("baselines.ols.corner_weights", "a NaN value", lambda: ols.corner_weights([[NAN, 1.0], [0.0, 1.0]]),
         words=["values", "finite"]),
    Case("baselines.coverage_set.empty", "capacity 0", lambda: coverage_set.empty(0, (110, 4), 2), words=["capacity"]),
    Case("baselines.coverage_set.best", "preference summing to 2",
         lambda: coverage_set.best(coverage_set.empty(3, (110, 4), 2), jnp.asarray([1.0, 1.0])), words=["w", "sum to 1"]),
    # --- the config
    Case("IMMORLConfig", "unknown method", lambda: C.IMMORLConfig(method="im-mrl"),
         words=["method='im-mrl'", "'rm-morl'", "'ols'", "'tlo'", "did you mean 'im-morl'"]),
    Case("IMMORLConfig", "alpha NaN", lambda: C.IMMORLConfig(alpha=NAN), words=["alpha", "finite"]),
    Case("IMMORLConfig", "gamma 1.01", lambda: C.IMMORLConfig(gamma=1.01), words=["gamma", "[0, 1]"]),
    Case("IMMORLConfig", "alpha as a string", lambda: C.IMMORLConfig(alpha="0.1"), words=["alpha", "number"]),
    Case("IMMORLConfig", "step_budget of 0", lambda: C.IMMORLConfig(step_budget=0), words=["step_budget", "[1, "]),
    Case("IMMORLConfig", "initial_epsilon 1.5", lambda: C.IMMORLConfig(initial_epsilon=1.5),
         words=["initial_epsilon", "[0, 1]"]),
    Case("IMMORLConfig", "a negative epsilon decay", lambda: C.IMMORLConfig(step_budget=9000, epsilon_decay_steps=-1),
         words=["epsilon_decay_steps", "[1, "]),
    Case("IMMORLConfig", "an epsilon decay without a step budget", lambda: C.IMMORLConfig(epsilon_decay_steps=500),
         words=["epsilon_decay_steps", "step_budget"]),
    Case("IMMORLConfig", "a step budget in the non-stationary condition",
         lambda: C.IMMORLConfig(step_budget=9000, condition="non-stationary"), words=["step_budget", "stationary"]),
    Case("IMMORLConfig", "budget not a multiple of the proposal length",
         lambda: C.IMMORLConfig(n_episodes=100, episodes_per_proposal=30, warmup_proposals=1),
         words=["n_episodes (100)", "multiple of episodes_per_proposal (30)"]),
    Case("IMMORLConfig", "warm-up as long as the run", lambda: C.IMMORLConfig(warmup_proposals=100),
         words=["warmup_proposals (100)", "smaller", "100 proposals"]),
    Case("IMMORLConfig", "dropout 1.0", lambda: C.IMMORLConfig(predictor_dropout=1.0), words=["predictor_dropout", "[0, 1)"]),
    Case("IMMORLConfig", "bootstrap 'yes'", lambda: C.IMMORLConfig(bootstrap="yes"), words=["bootstrap", "True or False"]),
    Case("IMMORLConfig", "0 test preferences", lambda: C.IMMORLConfig(test_preferences=0),
         words=["test_preferences", "positive integer"]),
    Case("IMMORLConfig", "OLS budget not a multiple of its per-weight episodes",
         lambda: C.IMMORLConfig(method="ols", episodes_per_weight=300), words=["episodes_per_weight (300)", "method='ols'"]),
    Case("IMMORLConfig.replace", "misspelt field", lambda: C.IMMORLConfig().replace(alpah=0.1),
         words=["config field='alpah'", "did you mean 'alpha'"]),
    Case("preset", "unknown preset", lambda: C.preset("quik"), words=["preset='quik'", "did you mean 'quick'"]),
    # --- runners
    Case("experiment1", "0 seeds", lambda: experiment1("dst", seeds=0), words=["seeds", "positive integer"]),
    Case("experiment1", "more devices than the host has", lambda: experiment1("dst", seeds=2, devices=64),
         words=["devices=64", "local device"]),
    Case("experiment2", "unknown condition", lambda: experiment2("dst", "stationry"),
         words=["condition='stationry'", "'non-stationary'", "did you mean 'stationary'"]),
    Case("experiment2", "unknown method", lambda: experiment2("dst", "stationary", methods=["moead"]),
         words=["method='moead'", "'im-morl'"]),
    Case("experiment2", "1 seed (no t-test)", lambda: experiment2("dst", "stationary", seeds=1), words=["seeds", ">= 2"]),
    Case("training.run", "a baseline method", lambda: training.run(KEY, DST, DST_P, C.IMMORLConfig(method="ols", layout="canonical")),
         words=["method='ols'", "im-morl", "rm-morl"]),
    Case("program.run_seeds", "config layout unlike the env's",
         lambda: program.run_seeds(jax.random.split(KEY, 2), DST, DST_P, C.IMMORLConfig(layout="random")),
         words=["config.layout='random'", "layout='canonical'"]),
    Case("program.run_seeds", "one key for a batch", lambda: program.run_seeds(KEY, DST, DST_P, C.IMMORLConfig(layout="canonical")),
         words=["keys", "1-D array"]),
    Case("ablation_jobs", "unknown ablation", lambda: ablations.ablation_jobs("robustnes"),
         words=["ablation='robustnes'", "did you mean 'robustness'"]),
    Case("ablation_jobs", "another method's setting", lambda: ablations.ablation_jobs("ols-remainder", method="im-morl"),
         words=["ols_remainder", "method='im-morl'", "one of ols"]),
    Case("IMMORLConfig", "the paper's 200 warm-up proposals inside the budget",
         lambda: C.preset("paper-budget", warmup_budget="inside"), words=["warmup_proposals (200)", "warmup_budget='outside'"]),
    Case("IMMORLConfig", "unknown OLS remainder", lambda: C.IMMORLConfig(ols_remainder="spend"),
         words=["ols_remainder='spend'", "'stop'", "'refine'"]),
    Case("robustness.study_jobs", "unknown base", lambda: study.study_jobs(bases=["paper"]),
         words=["base='paper'", "'paper-budget'"]),
    Case("jobs.sweep", "misspelt field", lambda: jobs.sweep("dst", "alpah", [0.1]), words=["sweep field='alpah'", "'alpha'"]),
    Case("jobs.Job", "0 seeds", lambda: jobs.Job("dst", C.preset("quick"), seeds=0), words=["seeds", "positive integer"]),
    # --- metrics
    Case("metrics.hypervolume", "a NaN point", lambda: metrics.hypervolume([[1.0, NAN]], DST.objective_bounds(DST_P)),
         words=["points", "finite"]),
    Case("metrics.hypervolume", "3 objectives for a 2-objective env",
         lambda: metrics.hypervolume([[1.0, 2.0, 3.0]], DST.objective_bounds(DST_P)), words=["points", "2 columns"]),
    Case("metrics.hypervolume", "bounds with hi = lo", lambda: metrics.hypervolume([[1.0, 2.0]], ((0, 0), (0, 1))),
         words=["objective_bounds", "hi > lo"]),
    Case("metrics.expected_utility", "weights off the simplex",
         lambda: metrics.expected_utility([[1.0, 2.0]], [[0.5, 0.6]]), words=["weights", "sum to 1"]),
    Case("metrics.welch_t_test", "a single run", lambda: metrics.welch_t_test([1.0], [2.0, 3.0]), words=[">= 2 values"]),
    # --- the command line (exit code 2, one line on stderr)
    cli("run", "--method", "im-mrl", words=["--method", "'im-morl'", "did you mean 'im-morl'"]),
    cli("run", "--alpha", "1.5", words=["alpha", "[0, 1]", "--alpha"]),
    cli("run", "--seeds", "0", words=["--seeds", "positive integer"]),
    cli("run", "--relocate-fraction", "nan", words=["relocate_fraction", "finite", "--relocate-fraction"]),
    cli("run", "--n-episodes", "2400", "--episodes-per-proposal", "7",
        words=["n_episodes (2400)", "episodes_per_proposal (7)", "--n-episodes"]),
    cli("reproduce", "--set", "gama=0.9", words=["--set", "'gama'", "did you mean 'gamma'"]),
    cli("reproduce", "--envs", "dsx", words=["--envs", "'dst'", "did you mean 'dst'"]),
    cli("ablate", "robustnes", words=["name", "did you mean 'robustness'"]),
    cli("robustness", "--decisions", "q-init", words=["--decisions", "'q_init'", "did you mean 'q_init'"]),
    cli("robustness", "--set", "epsilon=0.3", words=["epsilon is what the study varies", "--decisions"]),
    cli("report", "/no/such/folder", words=["/no/such/folder"]),
]


def message_of(case: Case) -> Tuple[type, str, list]:
    """(error type, message, traceback frames' file names) of a case, API or command line."""
    if case.argv:
        from immorl_jax import cli as cli_main

        err = io.StringIO()
        with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_info:
            cli_main.main(list(case.argv))
        assert exit_info.value.code == 2, f"{case.argv}: exit code {exit_info.value.code}"
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1, f"{case.argv}: a one-line error expected, got {lines}"
        return SystemExit, lines[0], []
    with pytest.raises(Exception) as info:
        case.call()
    files = [frame.filename for frame in traceback.extract_tb(info.value.__traceback__)]
    return type(info.value), str(info.value), files


@pytest.mark.parametrize("case", CASES, ids=[f"{c.entry}: {c.bad}" for c in CASES])
def test_a_bad_input_gets_a_clear_error(case):
    kind, message, files = message_of(case)
    assert issubclass(kind, case.error), f"{kind.__name__}: {message}"
    for word in case.words:
        assert word in message, f"{word!r} missing from: {message}"
    assert "\n" not in message.strip()
    # Raised in our own code, before jax saw the input: no frame of jax's (or XLA's) internals
    # is the one that raised.
    assert not files or "immorl_jax" in files[-1], f"raised from {files[-1]}"


def render_table() -> str:
    rows = ["| Entry point | Bad input | Error |", "|---|---|---|"]
    for case in CASES:
        kind, message, _ = message_of(case)
        text = message.replace("|", "\\|")
        what = "exit code 2" if case.argv else kind.__name__
        rows.append(f"| `{case.entry}` | `{' '.join(case.argv[1:])}` | {what}: {text} |" if case.argv else
                    f"| `{case.entry}` | {case.bad} | {what}: {text} |")
    return "\n".join(rows) + "\n"


BEGIN, END = "<!-- table: tests/test_bad_inputs.py -->\n", "<!-- end of table -->\n"


def test_the_docs_table_is_current():
    table = render_table()
    with open(DOCS) as f:
        text = f.read()
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    if os.environ.get("IMMORL_WRITE_DOCS"):
        with open(DOCS, "w") as f:
            f.write(head + BEGIN + table + END + tail)
        with open(DOCS) as f:  # what was written is checked like any other run's docs
            rest = f.read().split(BEGIN)[1]
    assert rest.split(END)[0] == table, "docs/errors.md is out of date: rerun with IMMORL_WRITE_DOCS=1"
