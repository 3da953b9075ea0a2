"""Every notebook in notebooks/ runs top to bottom.

Each notebook's code cells are executed in order in one fresh namespace (what "Run all" does
in a kernel), with the small budgets the notebooks read from ``IMMORL_NOTEBOOK_*`` variables
and matplotlib drawing to files. A cell that raises fails its notebook's test.
"""

import json
import os

import pytest

NOTEBOOKS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "notebooks")
NAMES = sorted(f for f in os.listdir(NOTEBOOKS) if f.endswith(".ipynb"))


def test_the_three_notebooks_are_there():
    assert NAMES == ["01_quickstart.ipynb", "02_reproduce_paper.ipynb", "03_ablations.ipynb"]


@pytest.mark.parametrize("name", NAMES)
def test_a_notebook_runs_top_to_bottom(name, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Small budgets; the same DST grid (quick preset, TLO and RM-MORL, 3 seeds) as tests/test_cli.py.
    for var, value in {"SEEDS": "3", "EPISODES": "200", "ENVS": "dst", "METHODS": "tlo,rm-morl",
                       "METHOD": "tlo", "OUT": str(tmp_path / "paper")}.items():
        monkeypatch.setenv(f"IMMORL_NOTEBOOK_{var}", value)
    monkeypatch.chdir(tmp_path)
    with open(os.path.join(NOTEBOOKS, name)) as f:
        cells = [c for c in json.load(f)["cells"] if c["cell_type"] == "code"]
    assert cells, f"{name} has no code"
    namespace = {"__name__": "__main__"}
    for i, cell in enumerate(cells):
        source = "".join(cell["source"])
        try:
            exec(compile(source, f"{name}[cell {i}]", "exec"), namespace)
        except Exception as err:  # noqa: BLE001  (the notebook's failure, named)
            pytest.fail(f"{name}, code cell {i} raised {type(err).__name__}: {err}")
    assert plt.get_fignums(), f"{name} drew no figure"
    plt.close("all")
