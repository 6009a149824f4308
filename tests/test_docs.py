"""Every ```python block of docs/*.md runs as written, in page order (a page's blocks share one
namespace); a page whose ``<!-- requires: ... -->`` libraries are absent is skipped.  Every
link of the README and of the pages to a file of the repository leads to one."""

import re
import warnings
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES = sorted(DOCS.glob("*.md"))
FACES = {"parallel", "aec", "gymnasium", "sb3", "torchrl", "rllib", "agilerl", "benchmarl"}
"""The pages of a library's face: each shows it in a snippet.  The README's other pages
(results, paper, architecture, benchmarks, ...) may have none."""


def test_there_is_a_page_per_face():
    assert {p.stem for p in PAGES} >= FACES


@pytest.mark.parametrize("page", PAGES, ids=[p.stem for p in PAGES])
def test_page_snippets_run(page, tmp_path, monkeypatch):
    text = page.read_text()
    needs = re.search(r"<!-- requires: (.*?) -->", text)
    for module in (needs.group(1).split() if needs else []):
        pytest.importorskip(module)
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks or page.stem not in FACES, f"{page.name} has no runnable snippet"
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": f"docs_{page.stem}"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for block in blocks:
            exec(compile(block, str(page), "exec"), namespace)


def test_no_page_calls_a_policy_robot_by_robot():
    """The README's rule (call a policy once with every agent's observation: the stateful ones
    refuse a call per robot) holds in every page's snippets."""
    per_robot = re.compile(r"\{\s*\w+\s*:\s*\w+\.act\(")
    for page in PAGES:
        for block in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S):
            assert not per_robot.search(block), f"{page.name}: {per_robot.search(block)[0]}"


def test_links_lead_to_files():
    """The README sends a newcomer to docs/ for everything else: each relative link (and
    image) of the README and of the pages names a file that exists."""
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    for page in [DOCS.parent / "README.md", *PAGES]:
        for target in link.findall(page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.name}: link to {target}"
