import json
import os
import select
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# A tiny budget that still reaches every optimizer step: 2 epochs x 4 gradient steps on 4 trajectories.
SMALL = ["--num-trajectories", "4", "--num-u-samples", "8", "--num-z-samples", "2", "--threads", "1"]
TINY = ["--epochs", "2", *SMALL]


class _Warm:
    """This test process's warm interpreter (tests/warm_start.py): a child that has imported torch and the rest
    of the scripts' stack once and forks a fresh process for each script run. IBOL_TESTS_COLD=1, or a platform
    without fork, runs every script in a new interpreter instead."""

    proc = None
    pending = b""

    @classmethod
    def usable(cls):
        return hasattr(os, "fork") and os.environ.get("IBOL_TESTS_COLD") != "1"

    @classmethod
    def reply(cls, timeout=None):
        """The next JSON line from the warm interpreter, or None after timeout seconds."""
        while b"\n" not in cls.pending:
            if not select.select([cls.proc.stdout], [], [], timeout)[0]:
                return None
            chunk = os.read(cls.proc.stdout.fileno(), 4096)
            if not chunk:
                raise RuntimeError("tests/warm_start.py exited")
            cls.pending += chunk
        line, cls.pending = cls.pending.split(b"\n", 1)
        return json.loads(line)

    @classmethod
    def run(cls, path, args, cwd, env, timeout):
        if cls.proc is None or cls.proc.poll() is not None:
            cls.proc = subprocess.Popen([sys.executable, str(REPO / "tests" / "warm_start.py")], env=env,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
            cls.pending = b""
        with tempfile.TemporaryDirectory() as d:
            out, err = os.path.join(d, "stdout"), os.path.join(d, "stderr")
            request = dict(script=str(path), args=args, cwd=str(cwd), env=env, stdout=out, stderr=err)
            cls.proc.stdin.write((json.dumps(request) + "\n").encode())
            pid = cls.reply()["pid"]
            done = cls.reply(timeout)
            if done is None:  # as subprocess.run's timeout: kill the script's process, then raise
                os.kill(pid, signal.SIGKILL)
                cls.reply()
                raise subprocess.TimeoutExpired([str(path), *args], timeout)
            return subprocess.CompletedProcess([sys.executable, str(path), *args], done["status"],
                                               Path(out).read_text(), Path(err).read_text())


def run(script, *args, cwd, check=True):
    """Run a script of the repo (or a copy of it in cwd) as a user would, and return the finished process: a
    process of its own with its own cwd, argv and exit status, forked from the warm interpreter (_Warm)."""
    path = Path(cwd) / script if (Path(cwd) / script).exists() else REPO / script
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    args = [str(a) for a in args]
    if _Warm.usable():
        proc = _Warm.run(path, args, cwd, env, timeout=600)
    else:
        proc = subprocess.run([sys.executable, str(path), *args], cwd=cwd, env=env, capture_output=True, text=True,
                              timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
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
