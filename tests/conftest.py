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
