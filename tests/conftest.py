import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# A tiny budget that still reaches every optimizer step: 2 epochs x 4 gradient steps on 4 trajectories.
SMALL = ["--num-trajectories", "4", "--num-u-samples", "8", "--num-z-samples", "2", "--threads", "1"]
TINY = ["--epochs", "2", *SMALL]


def run(script, *args, cwd, check=True):
    """Run a script of the repo (or a copy of it in cwd) as a user would, and return the finished process."""
    path = Path(cwd) / script if (Path(cwd) / script).exists() else REPO / script
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, str(path), *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture
def repo():
    return REPO


# A linearizer run of 2 epochs x 4 SAC steps (linearizer_sac.py), shared by the linearizer and baseline tests;
# one process steps MuJoCo (--workers N gives the same run, tests/test_device.py, without N processes to start).
TINY_LIN = ["--epochs", "2", "--trajectories", "2", "--hidden", "32", "--eval-trajectories", "6",
            "--norm-trajectories", "2", "--batch-size", "64", "--grad-steps", "4", "--workers", "1"]


@pytest.fixture(scope="session")
def tiny_linearizer(tmp_path_factory):
    """An Ant linearizer in the paper's goal space (all 29 dims) and its no-buffer mode."""
    d = tmp_path_factory.mktemp("lin")
    run("linearizer_sac.py", "--env", "Ant", *TINY_LIN, "--replay-buffer", "False", "--goal-dims", "all",
        "--run-dir", "r", cwd=d)
    return d / "r"


@pytest.fixture(scope="session")
def tiny_skills(tiny_linearizer, tmp_path_factory):
    """ibol.py's skill_policy.pt2 after 1 tiny epoch on the tiny Ant linearizer (downstream.py's input)."""
    d = tmp_path_factory.mktemp("skills")
    run("ibol.py", "--env", "Ant", "--linearizer", str(tiny_linearizer / "linearizer.pt2"), "--epochs", "1",
        "--num-trajectories", "2", "--num-u-samples", "4", "--num-z-samples", "2", "--eval-trajectories", "4",
        "--threads", "1", "--workers", "1", "--run-dir", "r", cwd=d)
    return d / "r" / "skill_policy.pt2"
