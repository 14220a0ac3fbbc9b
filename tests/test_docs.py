"""The README and docs/ as a reader uses them. Every command in a fenced block of README.md and
docs/*.md runs on a tiny budget (flags appended, as a user would shorten it); every relative link and image
resolves; every code link (`name` L12-34 -> file.py#L12-L34) points inside the function or class it names;
the README's first screen holds the quick start, the picture and the file table."""

import ast
import fcntl
import importlib
import json
import os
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
    """The commands of a page's ```bash blocks, one per line, comments cut off (a block has no line
    continuations: test_every_page_has_commands_and_they_are_known refuses one). Other blocks (```sh for
    cluster set-up, ```yaml for a config) are shown, not run here."""
    out, inside, runnable = [], False, False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            inside, runnable = not inside, line.strip() in ("```bash", "```")
            continue
        if inside and runnable and line.strip() and not line.strip().startswith("#"):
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


GRIDS = [c for c in COMMANDS if shlex.split(c)[1] == "ablation.py"]
SCRIPTS = [c for c in COMMANDS if c not in GRIDS]
# A grid is tens of runs, so a grid command's tiny budget also shortens the grid: --epochs 2 everywhere; the
# PointEnv comparison on two seeds (enough for its mean and std), the MuJoCo grids on one; the downstream grid on one task (the three tasks share every line but their
# GoalTask, which tests/test_downstream.py checks); the xyo grid on DADS (DIAYN's and VALOR's --xyo runs are
# in tests/test_baselines.py and in the commands above). Every run of the whole grid still parses, below.
GRID_CUT = {"compare": ["--seeds", "1", "2"], "ibol": [], "baselines": [], "init": [], "coverage": ["--seeds", "1"],
            "xyo": ["--seeds", "1", "--methods", "DADS"], "downstream": ["--seeds", "1", "--tasks", "AntGoal"],
            "marginal-u": ["--seeds", "1"], "compare-paper": ["--seeds", "1", "--methods", "IBOL"]}
COMPOSED = {"compare": "compare_table.md", "ibol": "ibol_traces.png", "baselines": "baselines_traces.png",
            "init": "init_curves.png", "coverage": "coverage_coverage.png", "xyo": "xyo_traces.png",
            "downstream": "downstream_curves.md", "marginal-u": "marginal-u_curves.png",
            "compare-paper": "compare-paper_curves.png"}


@pytest.mark.parametrize("command", SCRIPTS)
def test_every_command_block_runs_on_a_tiny_budget(command, tmp_path, monkeypatch):
    """In-process (the interpreter's start-up is most of a tiny run), from the repo root, as written plus the
    tiny flags."""
    monkeypatch.chdir(REPO)  # the commands name checkpoints/ relative to the repo
    _, script, *args = shlex.split(command)
    module = _module(script)
    run_dir = tmp_path / "r"
    module.main(tyro.cli(module.Args, args=[*args, *TINY[script], "--run-dir", str(run_dir)]))
    assert (run_dir / "metrics.json").is_file()


# A grid's cut to fewer runs where its runs differ only in flags that other tests cover (the coverage grid's
# reward x l: tests/test_linearizer.py runs both rewards and every l); the composer then draws the runs it has.
GRID_RUNS = {"coverage": {"lin_inner_l1_s1", "lin_euclidean_l100_s1"},
             "marginal-u": {"ant_ibol_u-pair_s1"}}  # its u-shared run is the compare grid's IBOL run


def _run_grid(args, out):
    """ablation.py ARGS on a tiny budget: expand the grid (--dry-run), run each printed run in-process with its
    script's tiny flags, each evaluated once (at its last epoch: the learning-curve composer has its own test,
    tests/test_ablation.py), then ablation.py itself, which finds every run finished and composes the figure."""
    ablation = _module("ablation.py")
    runs = ablation.main([*args, "--out", str(out), "--dry-run"])
    assert runs, args
    cut = GRID_RUNS.get(args[0])
    for r in runs if cut is None else [r for r in runs if r.name in cut]:
        script, *printed = r.command(str(out / r.name), 1, [])
        module = _module(script)
        once = ["--eval-every", TINY[script][TINY[script].index("--epochs") + 1]] if "eval_every" in vars(
            module.Args) else []
        module.main(tyro.cli(module.Args, args=[*printed, *TINY[script], *once]))
        assert ablation.is_finished(str(out / r.name), r.epochs), r.name
    composed = ablation.main([*args, "--out", str(out), *([] if cut is None else ["--compose-only"])])
    assert composed == runs  # nothing left to run: it composes
    return runs


def _tiny_ant_compare(tmp_path_factory):
    """The compare --env Ant grid of docs/ablation.md on one seed, made once for every xdist worker (a file
    lock in the directory they share): its table, and the skills the downstream grid needs."""
    base = tmp_path_factory.getbasetemp()  # under xdist, gwN/ inside this session's folder
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "docs_ant_compare"
    root.mkdir(exist_ok=True)
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / "done").exists():
            command = next(c for c in GRIDS if "compare --env Ant" in c)
            _run_grid([*shlex.split(command)[2:], "--epochs", "2", "--seeds", "1"], root / "compare_Ant")
            (root / "done").touch()
    return root


@pytest.mark.parametrize("command", GRIDS)
def test_every_grid_command_runs_on_a_tiny_budget_and_composes(command, tmp_path, tmp_path_factory, monkeypatch,
                                                               capsys):
    """Each ablation.py command of the docs on a tiny budget (GRID_CUT), run by this test and composed by
    ablation.py; and every run of the whole grid, as the command gives it, parses with its script's Args."""
    monkeypatch.chdir(REPO)
    _, _, *args = shlex.split(command)
    for flag in ("--ray", "--records"):  # the same grid by the local executor (tests/test_cluster.py runs
        if flag in args:  # --ray), and no tiny records beside the repo's
            i = args.index(flag)
            args = args[:i] + args[i + 2:]
    grid, ablation = args[0], _module("ablation.py")
    monkeypatch.setattr(ablation.STOP, "install", lambda: None)  # the test process keeps its own signals
    skills_from = ["--skills-from", str(_tiny_ant_compare(tmp_path_factory))] if grid == "downstream" else []
    for r in ablation.main([*args, *skills_from, "--out", str(tmp_path / "all"), "--dry-run"]):
        printed = r.command(str(tmp_path / r.name), 1, [])
        assert (REPO / printed[0]).is_file()
        tyro.cli(_module(printed[0]).Args, args=printed[1:])
    if "compare" == grid and "--env" in args:
        out = _tiny_ant_compare(tmp_path_factory) / "compare_Ant"
        table = (out / "compare_table.md").read_text()
        for method in ("IBOL", "DIAYN-L", "VALOR-L", "DADS-L"):  # the '-L' names on a linearizer
            assert f"| {method} | 1 |" in table
        for f in ("compare_vs_bins.png", "compare_returns.png", "compare_traces.png", "compare_curves.png"):
            assert (out / f).stat().st_size > 10_000, f
        m = json.loads((out / "ant_dads_s1" / "metrics.json").read_text())
        assert m["env"] == "Ant" and m["external_return"]["n"] == 16 and m["visited_cells_1m"] >= 1
        return
    out = tmp_path / "g"
    runs = _run_grid([*args, "--epochs", "2", *GRID_CUT[grid], *skills_from], out)
    assert "composed" in capsys.readouterr().out
    assert (out / COMPOSED[grid]).stat().st_size > 500, COMPOSED[grid]
    if grid == "downstream":  # the four methods' skills, the goal space and random z
        assert len(runs) == 6 and len((out / "downstream_curves.md").read_text().splitlines()) == 2 + 6


LINK = re.compile(r"!?\[([^\]]*)\]\(([^)\s]+)\)")


@lru_cache(maxsize=None)
def _spans(path):
    """name -> (first line, last line) of every function, method and class of a Python file."""
    tree = ast.parse(path.read_text())
    return {n.name: (n.lineno, n.end_lineno) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.ClassDef))}


@lru_cache(maxsize=None)
def _slugs(path):
    """The anchors GitHub gives a page's headings: lower case, punctuation dropped, spaces to hyphens."""
    heads = re.findall(r"^#+ (.+)$", path.read_text(), flags=re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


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
        if resolved.suffix == ".md" and anchor:
            assert anchor in _slugs(resolved), f"{page.name}: {target}: no such heading in {resolved.name}"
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
