"""The front page and docs/*.md point only at files that exist, and the front page stays short.

No JAX work: the pages are read as text. Checked in README.md and docs/*.md (not
docs/results/**, which ``immorl-jax reproduce`` generates):

- every relative markdown link or image, ``[x](path)`` / ``![x](path)``, resolves (from the
  page's folder, any ``#anchor`` dropped) to a file or folder; http(s), mailto and pure
  ``#anchor`` links are not checked;
- every repository path written in backticks outside code blocks (a word starting with
  ``immorl_jax/``, ``benchmarks/``, ``tests/``, ``notebooks/``, ``docs/`` or ``.ci/``, read from
  the repository root; ``{a,b}`` alternatives expanded, ``*`` matched) exists;
- README.md has at most 200 lines (issue 31: a front page read in five minutes).
"""

import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 200
PATH_PREFIXES = ("immorl_jax/", "benchmarks/", "tests/", "notebooks/", "docs/", ".ci/")

_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.M | re.S)
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_CODE_SPAN = re.compile(r"(`+)(.+?)\1", re.S)
_BRACES = re.compile(r"\{([^{}]*)\}")


def pages(root: Path = ROOT) -> list:
    """README.md and the hand-written docs pages (docs/*.md, not docs/results/**)."""
    return [root / "README.md"] + sorted((root / "docs").glob("*.md"))


def _prose(text: str) -> str:
    """The page without its fenced code blocks (code there is examples, not references)."""
    return _FENCE.sub("", text)


def broken_links(root: Path = ROOT) -> list:
    """``(page, target)`` for every relative link or image whose file or folder is missing."""
    bad = []
    for page in pages(root):
        text = _CODE_SPAN.sub("", _prose(page.read_text(encoding="utf-8")))  # `x[0](y)` is no link
        for target in _LINK.findall(text):
            if re.match(r"(https?:|mailto:|#)", target):
                continue
            path = target.split("#", 1)[0]
            if path and not (page.parent / path).exists():
                bad.append((page.relative_to(root).as_posix(), target))
    return bad


def _expand(word: str) -> list:
    """``immorl_jax/envs/{dst,rg}.py`` -> both paths (shell brace expansion, nested too)."""
    match = _BRACES.search(word)
    if not match:
        return [word]
    head, tail = word[: match.start()], word[match.end():]
    return [p for alt in match.group(1).split(",") for p in _expand(head + alt + tail)]


def repo_paths(text: str) -> list:
    """The repository paths written in the page's inline code spans."""
    found = []
    for _, span in _CODE_SPAN.findall(_prose(text)):
        for word in span.split():
            word = word.lstrip("\"'([").rstrip("\"')],;:.")
            if not word.startswith(PATH_PREFIXES):
                continue
            word = re.split(r"::|#", word, maxsplit=1)[0]  # tests/x.py::test_y, a#anchor
            found.extend(_expand(word))
    return found


def missing_paths(root: Path = ROOT) -> list:
    """``(page, path)`` for every backticked repository path that does not exist."""
    bad = []
    for page in pages(root):
        for path in repo_paths(page.read_text(encoding="utf-8")):
            exists = any(root.glob(path)) if "*" in path else (root / path).exists()
            if not exists:
                bad.append((page.relative_to(root).as_posix(), path))
    return bad


def test_pages_found():
    names = [p.relative_to(ROOT).as_posix() for p in pages()]
    for name in ("README.md", "docs/guide.md", "docs/decisions.md", "docs/speed.md", "docs/scale.md"):
        assert name in names
    assert not any(n.startswith("docs/results/") for n in names)


def test_links_resolve():
    assert broken_links() == []


def test_backticked_paths_exist():
    assert missing_paths() == []


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines; the front page keeps to {README_MAX_LINES}"


def test_checks_can_fail(tmp_path):
    """A broken link, a broken image and a missing backticked path, each in a copy, are found."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "immorl_jax" / "envs").mkdir(parents=True)
    for name in ("dst.py", "rg.py"):
        (tmp_path / "immorl_jax" / "envs" / name).write_text("")
    (tmp_path / "docs" / "a.md").write_text("# a\n")
    (tmp_path / "README.md").write_text(
        "[ok](docs/a.md#top) [web](https://example.org/x.md) [here](#usage)\n"
        "`immorl_jax/envs/{dst,rg}.py` `immorl_jax/envs/` `docs/*.md`\n"
        "```\n[in code](nowhere.md) `docs/nowhere.md`\n```\n"
    )
    assert broken_links(tmp_path) == [] and missing_paths(tmp_path) == []

    page = tmp_path / "docs" / "a.md"
    page.write_text("[gone](missing.md#x) ![fig](../docs/figures/none.png)\n")
    assert broken_links(tmp_path) == [("docs/a.md", "missing.md#x"), ("docs/a.md", "../docs/figures/none.png")]

    page.write_text("see `immorl_jax/envs/{dst,sar}.py` and `tests/test_none.py::test_x`.\n")
    assert missing_paths(tmp_path) == [("docs/a.md", "immorl_jax/envs/sar.py"), ("docs/a.md", "tests/test_none.py")]


def test_checks_catch_a_broken_link_in_a_copy_of_the_docs(tmp_path):
    """The real pages, copied, with one link broken: the check finds exactly that link."""
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns("results"))
    for sub in ("docs/results", "immorl_jax", "benchmarks", "tests", "notebooks", ".ci"):
        (tmp_path / sub).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / sub).symlink_to(ROOT / sub)
    before = broken_links(tmp_path)
    guide = tmp_path / "docs" / "guide.md"
    guide.write_text(guide.read_text(encoding="utf-8") + "\n[broken](no-such-page.md)\n", encoding="utf-8")
    assert broken_links(tmp_path) == before + [("docs/guide.md", "no-such-page.md")]


if __name__ == "__main__":
    raise SystemExit(pytest.main([__file__, "-n", "0", "-q"]))
