"""Issue 15: the README and docs/ as a reader uses them. Every command in a fenced block of README.md and
docs/*.md runs on a tiny budget (flags appended, as a user would shorten it); every relative link and image
resolves; every code link (`name` L12-34 -> file.py#L12-L34) points inside the function or class it names;
the README's first screen holds the quick start, the picture and the file table."""

import ast
import importlib
import re
import shlex
import sys
from functools import lru_cache

import pytest
import tyro

from conftest import REPO, TINY_LIN

sys.path.insert(0, str(REPO / "baselines"))
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

# the tiny budget appended to each script's command: every optimizer step reached, evaluation cut short
TINY = {
    "ibol.py": ["--epochs", "2", "--num-trajectories", "4", "--num-u-samples", "8", "--num-z-samples", "2",
                "--eval-trajectories", "20", "--threads", "1", "--workers", "1"],
    "linearizer_sac.py": [*TINY_LIN, "--threads", "1"],
    "baselines/diayn.py": ["--epochs", "2", "--num-trajectories", "4", "--grad-steps", "3", "--batch-size", "32",
                           "--eval-trajectories", "16", "--threads", "1", "--workers", "1"],
    "baselines/valor.py": ["--epochs", "2", "--num-trajectories", "4", "--eval-trajectories", "16", "--threads", "1",
                           "--workers", "1"],
    "baselines/dads.py": ["--epochs", "2", "--num-trajectories", "4", "--grad-steps", "3", "--batch-size", "32",
                          "--dynamics-steps", "2", "--num-prior-samples", "7", "--eval-trajectories", "16",
                          "--threads", "1", "--workers", "1"],
    "downstream.py": ["--epochs", "2", "--trajectories", "2", "--hidden", "16", "--workers", "1", "--log-every", "1",
                      "--threads", "1"],
}
SKIP = ("pip install", "python -m pytest")  # installing, and the suite itself


def fenced_commands(page):
    """The commands of a page's fenced code blocks, one per line, comments cut off (a block has no line
    continuations: test_every_page_has_commands_and_they_are_known refuses one)."""
    out, inside = [], False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            inside = not inside
            continue
        if inside and line.strip() and not line.strip().startswith("#"):
            out.append(line.split(" #")[0].strip())
    return out


COMMANDS = sorted({c for page in PAGES for c in fenced_commands(page) if not c.startswith(SKIP)})


def test_every_page_has_commands_and_they_are_known():
    assert len(COMMANDS) >= 20, COMMANDS
    for c in COMMANDS:
        words = shlex.split(c)
        assert words[0] == "python" and (words[1] in TINY or words[1] == "ablation.py"), c
        assert not c.endswith("\\"), f"one command per line: {c}"
        assert not re.search(r"RUN|LIN/|DIR|\.\.\.", c), f"a placeholder cannot run: {c}"


def _module(script):
    return importlib.import_module(script.removesuffix(".py").split("/")[-1])


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_block_runs_on_a_tiny_budget(command, tmp_path, monkeypatch):
    """In-process (the interpreter's start-up is most of a tiny run), from the repo root, as written plus the
    tiny flags; ablation.py expands its grid (--dry-run) and every run it prints parses with its script's Args."""
    monkeypatch.chdir(REPO)  # the commands name checkpoints/ relative to the repo
    _, script, *args = shlex.split(command)
    module = _module(script)
    if script == "ablation.py":
        runs = module.main([*args, "--dry-run"])
        assert runs, command
        for r in runs:
            printed = r.command(str(tmp_path / r.name), 1, [])
            assert (REPO / printed[0]).is_file()
            tyro.cli(_module(printed[0]).Args, args=printed[1:])
        return
    run_dir = tmp_path / "r"
    module.main(tyro.cli(module.Args, args=[*args, *TINY[script], "--run-dir", str(run_dir)]))
    assert (run_dir / "metrics.json").is_file()


LINK = re.compile(r"!?\[([^\]]*)\]\(([^)\s]+)\)")


@lru_cache(maxsize=None)
def _spans(path):
    """name -> (first line, last line) of every function, method and class of a Python file."""
    tree = ast.parse(path.read_text())
    return {n.name: (n.lineno, n.end_lineno) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.ClassDef))}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_and_image_resolves(page):
    links = LINK.findall(page.read_text())
    assert links
    for text, target in links:
        if target.startswith(("http://", "https://")):
            continue
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve()
        assert resolved.exists(), f"{page.name}: {target} does not exist"
        if resolved.suffix == ".py" and anchor:
            m = re.fullmatch(r"L(\d+)(?:-L(\d+))?", anchor)
            name = re.match(r"`([A-Za-z_][A-Za-z0-9_]*)`", text)  # a function or class name
            assert m and name, f"{page.name}: a code link is `name` and #La-Lb: [{text}]({target})"
            a, b = int(m.group(1)), int(m.group(2) or m.group(1))
            first, last = _spans(resolved)[name.group(1)]
            assert first <= a <= b <= last, f"{page.name}: {target} is outside {name.group(1)} ({first}-{last})"


def test_the_readme_first_screen_holds_the_quick_start_the_picture_and_the_file_table():
    first = "\n".join((REPO / "README.md").read_text().splitlines()[:60])
    assert "## Quick start" in first and "python ibol.py --env PointEnv --beta 2.25e-3" in first
    assert "pip install -r requirements.txt" in first and "python -m pytest -q" in first
    assert "![" in first and "figures/ibol_pointenv_default.png" in first
    assert "| file |" in first and "docs/ibol.md" in first and "docs/linearizer.md" in first
    assert "download.pytorch.org/whl/cpu" in first  # a CPU user's torch
