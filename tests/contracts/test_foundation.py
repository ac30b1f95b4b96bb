"""The foundation the parts share: a cheap CLI, one input-error base, the per-process cache,
the progress type, lazy sub-packages, and no part reaching into another's private names."""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from emostudy.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("emostudy", "stimuli_gen", "study_app", "analysis")
HEAVY = (
    "flask",
    "matplotlib",
    "scipy",
    "statsmodels",
    "onnxruntime",
    "moderngl",
    "torch",
    "sqlalchemy",
    "pandas",
)


def test_help_loads_no_heavy_library():
    code = (
        "import sys, contextlib, io\nfrom emostudy.cli import main\n"
        "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['--help'])\n"
        f"print(__import__('json').dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    ).stdout
    assert json.loads(out) == []


# Exceptions that are not the user's input to a command, and where they end instead.
NOT_INPUT_ERRORS = {
    "study_app.forms.AnswerError": "a participant's form field: a 400 naming it",
    "study_app.bot_http.BotError": "the server a bot talks to answered wrongly",
    "stimuli_gen.frontend.live_web.FrameError": "a frame the live page posted: a 400",
}


def _exception_classes() -> list[str]:
    """Every class the parts define whose bases name an exception (found in the source, so
    that a new error class cannot be left out of the list by hand)."""
    found = []
    for part in PARTS:
        for path in sorted((ROOT / part).rglob("*.py")):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                bases = [
                    getattr(b, "id", getattr(b, "attr", "")) for b in getattr(node, "bases", [])
                ]
                if isinstance(node, ast.ClassDef) and any(
                    b.endswith(("Error", "Exception", "Mismatch")) for b in bases
                ):
                    found.append(f"{module}.{node.name}")
    return found


def test_every_part_input_error_is_an_input_error():
    classes = _exception_classes()
    assert len(classes) >= 20 and set(NOT_INPUT_ERRORS) <= set(classes)
    for name in classes:
        module, _, cls_name = name.rpartition(".")
        cls = getattr(importlib.import_module(module), cls_name)
        assert issubclass(cls, BaseException), name
        if name in NOT_INPUT_ERRORS:
            assert not issubclass(cls, InputError), name
        else:
            assert issubclass(cls, InputError), name


def test_an_input_error_is_exit_2_and_one_line(capsys, tmp_path):
    from emostudy.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("id: [unclosed\n")
    assert main(["simulate", "--protocol", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("emostudy simulate: error: ") and "bad.yaml" in err
    assert "Traceback" not in err and not (tmp_path / "x.csv").exists()


def test_per_process_makes_once_and_a_slot_keeps_one():
    from emostudy import cache

    cache.clear()
    made = []
    for _ in range(3):
        assert cache.per_process("k", lambda: made.append(1) or len(made)) == 1
    assert made == [1]
    cache.per_process(("big", 1), lambda: "one", slot="big")
    assert cache.per_process(("big", 2), lambda: "two", slot="big") == "two"
    assert cache.per_process(("big", 1), lambda: "again", slot="big") == "again"  # dropped
    cache.clear()


def test_track_shows_the_items_and_passes_them_through():
    from emostudy.progress import track

    seen = []

    def progress(items, desc, total):
        seen.append((desc, total))
        return items

    assert list(track([1, 2, 3], progress, "things")) == [1, 2, 3]
    assert list(track(iter([4]), progress, "more", 1)) == [4]
    assert seen == [("things", 3), ("more", 1)]
    assert list(track([5], None, "none")) == [5]


@pytest.mark.parametrize(
    "package",
    [
        "analysis",
        "study_app",
        "stimuli_gen.characters",
        "stimuli_gen.humans",
        "stimuli_gen.render",
        "stimuli_gen.methods",
        "stimuli_gen.training",
        "stimuli_gen.frontend",
        "stimuli_gen.build",
    ],
)
def test_every_exported_name_resolves(package):
    mod = importlib.import_module(package)
    assert mod.__all__ == sorted(mod.__all__) and dir(mod) == mod.__all__
    for name in mod.__all__:
        assert getattr(mod, name) is not None, f"{package}.{name}"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = mod.nope


def _part(module: str) -> str | None:
    head = module.split(".")[0]
    return head if head in PARTS else None


def test_no_part_imports_another_parts_private_names():
    found = []
    for part in PARTS:
        for path in sorted((ROOT / part).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.ImportFrom) or not node.module or node.level:
                    continue
                other = _part(node.module)
                if other is None or other == part:
                    continue
                private = [c for c in node.module.split(".") if c.startswith("_")]
                private += [
                    a.name
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
                if private:
                    found.append(f"{path.relative_to(ROOT)}: {node.module} {private}")
    assert found == []
