"""Every docstring example of the four parts runs, and prints what it says (issue 46: four
of them printed numbers the code never gave). The modules are found by their source, so a
new example is run without being listed here."""

from __future__ import annotations

import doctest
import importlib
import os
from pathlib import Path

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PARTS = ("emostudy", "stimuli_gen", "study_app", "analysis")


def _modules_with_examples() -> list[str]:
    found = []
    for part in PARTS:
        for folder, _, files in os.walk(os.path.join(ROOT, part)):
            for name in sorted(files):
                path = os.path.join(folder, name)
                if name.endswith(".py") and ">>> " in Path(path).read_text(encoding="utf-8"):
                    rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                    found.append(rel.removesuffix(".__init__"))
    return sorted(found)


MODULES = _modules_with_examples()


def test_the_examples_are_found():
    assert len(MODULES) >= 13, MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, monkeypatch):
    monkeypatch.chdir(ROOT)  # examples name files as the README does
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    tests = finder.find(module, name)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0, f"{name}: no example ran (all skipped?)"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
