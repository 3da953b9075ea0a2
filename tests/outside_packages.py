"""A test helper: an outside package as ``importlib.metadata`` finds an installed one, written to
a temporary folder (the outside-method and outside-env tests load theirs through the entry-point
groups, with no file of ``immorl_jax/`` edited)."""

import os
import textwrap


def write_plugin(root, dist: str, entry_points: str, modules=None) -> str:
    """An installed distribution as ``importlib.metadata`` finds it: ``<dist>.dist-info`` with
    its METADATA and entry_points.txt, beside the modules it ships; returns ``root``."""
    info = os.path.join(root, f"{dist}-0.1.dist-info")
    os.makedirs(info)
    with open(os.path.join(info, "METADATA"), "w") as f:
        f.write(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    with open(os.path.join(info, "entry_points.txt"), "w") as f:
        f.write(textwrap.dedent(entry_points))
    for name, text in (modules or {}).items():
        with open(os.path.join(root, name), "w") as f:
            f.write(text)
    return str(root)
