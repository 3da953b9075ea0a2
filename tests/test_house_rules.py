"""The package's rooms own their things (STYLE 9-10): checks on the source itself.

- a method's or an env's name is spelled only in its own room (``methods/``, ``envs/``): every
  other module asks the registries, so an outside method or env reaches every study;
- the config and the ablations import no method, baseline, bank or predictor module, and
  neither ``experiments/`` nor ``baselines/`` imports ``explorers/`` (data flows one way);
- a layer imports only the layers below it (docs/architecture.md's layers), inside functions
  too;
- comments say why, not when: no issue numbers or dates in code (measurements live in docs/);
- the benchmarks share helpers through ``benchmarks/_common.py``, not a ``sys.path`` edit.

Each check names the file and line it finds. What each looks for was there before these rules
(checked with ``git grep`` on the code before them): ``ENVS = ("sar", "dst", "rg")`` in
``reproduce.py`` and ``NULL = "null"`` in ``compare.py``; ``config.py`` importing OLS's, the
bank's and the predictor's constants; ``protocol.py`` and ``baselines/tlo.py`` importing the
explorers' preference draw; "issue 20" in ``program.py``; ten ``sys.path.insert`` lines.
"""

import ast
import pathlib
import re

from immorl_jax import envs, methods

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "immorl_jax"


def _sources(folder: pathlib.Path):
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def _imports(path: pathlib.Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def test_no_method_or_env_name_is_spelled_outside_its_room():
    names = set(methods.names()) | set(envs.names()) | set(envs.aliases())
    quoted = re.compile(r"""["'](%s)["']""" % "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True)))
    found = []
    for path in _sources(PACKAGE):
        rel = path.relative_to(PACKAGE).parts
        if rel[0] in ("methods", "envs"):
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if quoted.search(line):
                found.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not found, "\n".join(found)


def test_the_config_and_ablations_import_no_method_bank_or_predictor():
    forbidden = ("immorl_jax.methods.", "immorl_jax.baselines", "immorl_jax.rfpb", "immorl_jax.explorers")
    for name in ("config.py", "ablations.py"):
        path = PACKAGE / "experiments" / name
        bad = [m for m in _imports(path) if m.startswith(forbidden)]
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_experiments_and_baselines_do_not_import_the_explorers():
    for folder in ("experiments", "baselines"):
        for path in _sources(PACKAGE / folder):
            bad = [m for m in _imports(path) if m.startswith("immorl_jax.explorers")]
            assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_code_names_no_issue_numbers_or_dates():
    pattern = re.compile(r"issue #?[0-9]+|20[0-9]{2}-[0-9]{2}-[0-9]{2}")
    found = [f"{p.relative_to(ROOT)}:{i}"
             for p in _sources(PACKAGE) + sorted((ROOT / "benchmarks").glob("*.py"))
             for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert not found, found


def test_no_sys_path_edits_in_benchmarks_or_tests():
    found = [f"{p.relative_to(ROOT)}:{i}"
             for p in sorted((ROOT / "benchmarks").glob("*.py")) + _sources(ROOT / "tests")
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if "sys.path.insert" in line and p.name != "test_house_rules.py"]
    assert not found, found


# docs/architecture.md's layers, bottom up (its table lists the oracle beside the metrics; the
# protocol scores with it, so it sits below the protocol here): a module may import its own
# layer and those before it. The helpers beside the layers (validation, settings, host,
# parallel, the caches, metrics, ...) are below all of them and are not listed.
LAYERS = [
    ("envs", ["envs"]),
    ("learners", ["learners"]),
    ("region bank, explorers", ["rfpb", "explorers"]),
    ("baselines", ["baselines"]),
    ("methods", ["methods"]),
    ("oracle", ["oracle", "oracle_store"]),
    ("protocol, runner, studies", ["experiments", "evaluate"]),
    ("report", ["report"]),
    ("CLI", ["cli"]),
]


def _layer_of(top: str):
    return next((i for i, (_, parts) in enumerate(LAYERS) if top in parts), None)


def _imports_by_line(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module == "immorl_jax":
            yield from ((node.lineno, f"immorl_jax.{a.name}") for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module


def test_no_module_imports_a_layer_above_its_own():
    wrong = []
    for path in _sources(PACKAGE):
        own = _layer_of(path.relative_to(PACKAGE).parts[0].removesuffix(".py"))
        if own is None:
            continue
        for line, name in _imports_by_line(path):
            parts = name.split(".")
            theirs = _layer_of(parts[1]) if parts[0] == "immorl_jax" and len(parts) > 1 else None
            if theirs is not None and theirs > own:
                wrong.append(f"{path.relative_to(ROOT)}:{line} ({LAYERS[own][0]}) imports {name} ({LAYERS[theirs][0]})")
    assert not wrong, "\n".join(wrong)
    assert all(any((PACKAGE / p).exists() or (PACKAGE / f"{p}.py").exists() for p in parts) for _, parts in LAYERS)


def test_the_layer_check_sees_an_import_inside_a_function(tmp_path):
    bad = tmp_path / "bad.py"  # an env module that imports the oracle in a function, as the screen once did
    bad.write_text("def f():\n    from immorl_jax import oracle\n    return oracle\n")
    assert [name for _, name in _imports_by_line(bad)] == ["immorl_jax.oracle"]
    assert _layer_of("oracle") > _layer_of("envs")


def test_no_source_file_is_over_500_lines():
    # a room per thing: a module that grows past this is two things (the brief's house rule)
    sources = _sources(PACKAGE) + _sources(ROOT / "tests") + sorted((ROOT / "benchmarks").glob("*.py"))
    long = [f"{p.relative_to(ROOT)}: {n}" for p in sources if (n := len(p.read_text().splitlines())) > 500]
    assert not long, long
