"""Long runs fail loudly and resume: signals, non-finite losses and flags, dead workers, --resume for every
training script, and the grid runner's resume and lock. Every check runs the real CLI in a subprocess, as a
user would, with real signals and a really killed worker."""

import filecmp
import json
import math
import os
import shlex
import signal
import subprocess
import sys
import time

import pytest
import torch

import runs
from conftest import REPO, run

# tiny budgets, long enough in epochs to be interrupted mid-way (startup is most of their time)
TINY = {
    "ibol.py": ["--epochs", "150", "--num-trajectories", "4", "--num-u-samples", "8", "--num-z-samples", "2",
                "--threads", "1", "--eval-trajectories", "16", "--checkpoint-every", "5"],
    "baselines/diayn.py": ["--epochs", "60", "--num-trajectories", "4", "--threads", "1", "--eval-trajectories", "16",
                           "--grad-steps", "3", "--batch-size", "32", "--checkpoint-every", "5"],
    "baselines/dads.py": ["--epochs", "60", "--num-trajectories", "4", "--threads", "1", "--eval-trajectories", "16",
                          "--grad-steps", "3", "--batch-size", "32", "--dynamics-steps", "2",
                          "--num-prior-samples", "7", "--checkpoint-every", "5"],
    "baselines/valor.py": ["--epochs", "100", "--num-trajectories", "4", "--threads", "1", "--eval-trajectories", "16",
                           "--checkpoint-every", "5"],
    "linearizer_sac.py": ["--env", "Ant", "--epochs", "12", "--trajectories", "2", "--hidden", "32",
                          "--eval-trajectories", "6", "--norm-trajectories", "2", "--batch-size", "64",
                          "--grad-steps", "4", "--checkpoint-every", "3"],
}


def start(script, *args, cwd):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.Popen([sys.executable, str(REPO / script), *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(path, proc, timeout=300, poll=0.02):
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout
        time.sleep(poll)


def last_line(text):
    return [line for line in text.strip().splitlines() if "WARNING" not in line and line.strip()][-1]


def weights(path):
    return torch.load(path, map_location="cpu", weights_only=True)["model"]


@pytest.mark.parametrize("script, sig", [("ibol.py", signal.SIGINT), ("baselines/diayn.py", signal.SIGTERM),
                                         ("baselines/dads.py", signal.SIGINT), ("baselines/valor.py", signal.SIGTERM),
                                         ("linearizer_sac.py", signal.SIGINT)])
def test_a_signal_stops_at_an_epoch_boundary_and_the_printed_resume_is_bit_exact(tmp_path, script, sig):
    proc = start(script, *TINY[script], "--run-dir", "x", cwd=tmp_path)
    wait_for(tmp_path / "x" / "checkpoint.pt", proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + sig and "Traceback" not in err
    line = last_line(err)
    assert f"stopped by {sig.name} after epoch" in line, err
    stopped_at = int(line.split("after epoch ")[1].split(";")[0])
    total = int(TINY[script][TINY[script].index("--epochs") + 1])
    assert 0 < stopped_at < total and torch.load(tmp_path / "x" / "checkpoint.pt", weights_only=True)["epoch"] == stopped_at
    assert not (tmp_path / "x" / "metrics.json").exists()  # stopped before the final evaluation
    cmd = shlex.split(line.split("resume with: ")[1])  # the exact command the line gives
    assert cmd[0] == "python" and os.path.isfile(os.path.join(tmp_path, cmd[1])), cmd  # runs where it is printed
    resumed = run(cmd[1], *cmd[2:], cwd=tmp_path, check=False)
    assert resumed.returncode == 0, resumed.stderr
    run(script, *TINY[script], "--run-dir", "y", cwd=tmp_path)  # the same run, uninterrupted
    assert filecmp.cmp(tmp_path / "x" / "metrics.json", tmp_path / "y" / "metrics.json", shallow=False)
    a, b = weights(tmp_path / "x" / "checkpoint.pt"), weights(tmp_path / "y" / "checkpoint.pt")
    for net in a:
        items = a[net].items() if isinstance(a[net], dict) else [("", a[net])]
        for k, v in items:
            assert torch.equal(v, b[net][k] if k else b[net]), (net, k)


def test_a_second_signal_stops_at_once_and_keeps_the_last_checkpoint(tmp_path):
    proc = start("ibol.py", *TINY["ibol.py"], "--epochs", "100000", "--num-trajectories", "1000",
                 "--checkpoint-every", "1", "--run-dir", "x",
                 cwd=tmp_path)  # epochs of a fraction of a second
    wait_for(tmp_path / "x" / "checkpoint.pt", proc)
    proc.send_signal(signal.SIGINT)
    assert "stopping after this epoch" in proc.stderr.readline() + proc.stderr.readline()  # the first was heard
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err
    assert "second SIGINT: stopping now" in err and "resume with: python" in err
    assert torch.load(tmp_path / "x" / "checkpoint.pt", weights_only=True)["epoch"] >= 1  # the last periodic one


@pytest.mark.parametrize("script", list(TINY))
def test_a_non_finite_loss_stops_the_run_and_leaves_the_last_finite_checkpoint_untouched(tmp_path, script):
    """A run that diverges (here: its checkpoint's learning rate set to 1e4, then resumed) stops at the first
    non-finite loss with one line naming the epoch and the term, exit 1, and never writes its checkpoint."""
    args = [a for a in TINY[script]]
    args[args.index("--epochs") + 1] = "2"
    run(script, *args, "--run-dir", "r", cwd=tmp_path)
    path = tmp_path / "r" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    opts = [ckpt["optimizer"]] if "param_groups" in ckpt["optimizer"] else ckpt["optimizer"].values()
    for opt in opts:
        for group in opt["param_groups"]:
            group["lr"] = 1e4
    ckpt["args"]["checkpoint_every"] = 1  # a checkpoint after every epoch, up to the one that diverges
    torch.save(ckpt, path)
    before = path.read_bytes()
    proc = run(script, "--resume", "r/checkpoint.pt", "--epochs", "40", cwd=tmp_path, check=False)
    err = "\n".join(line for line in proc.stderr.splitlines() if "WARNING" not in line and line.strip())
    assert proc.returncode == 1 and len(err.splitlines()) == 1 and "Traceback" not in err, proc.stderr
    assert "error: non-finite loss at epoch" in err and "losses/" in err
    bad_epoch = int(err.split("at epoch ")[1].split()[0])
    assert bad_epoch > 2
    kept = torch.load(path, weights_only=True)  # the epoch before the bad one, whose weights are finite
    assert kept["epoch"] == bad_epoch - 1
    tensors = [t for m in kept["model"].values() for t in (m.values() if isinstance(m, dict) else [m])]
    assert all(torch.isfinite(t).all() for t in tensors if t.is_floating_point())
    if bad_epoch == 3:
        assert path.read_bytes() == before  # untouched


def test_non_finite_weights_are_never_checkpointed(capsys):
    control = runs.RunControl("test")
    net = torch.nn.Linear(2, 2)
    control.check_weights(1, {"net": net})  # finite: nothing happens
    with torch.no_grad():
        net.weight[0, 0] = math.inf
    with pytest.raises(SystemExit) as e:
        control.check_weights(7, {"net": net})
    assert e.value.code == 1 and "non-finite weights in net after epoch 7; not written" in capsys.readouterr().err


def worker_pids(pid):
    """The pids of process pid's LinearizedBatch workers: the children of its multiprocessing forkserver
    (pointenv's start method on Linux), or its own spawned children where it has none."""
    def children(p):
        out = subprocess.run(["pgrep", "-P", str(p)], capture_output=True, text=True).stdout.split()
        return [(int(c), open(f"/proc/{c}/cmdline").read()) for c in out]
    server = [c for c, cmd in children(pid) if "forkserver" in cmd]
    if server:
        return sorted(c for c, _ in children(server[0]))
    return sorted(c for c, cmd in children(pid) if "spawn_main" in cmd)


def test_a_killed_worker_is_one_line_within_seconds(tiny_linearizer, tmp_path):
    proc = start("ibol.py", *TINY["ibol.py"], "--env", "Ant", "--linearizer", tiny_linearizer / "linearizer.pt2",
                 "--checkpoint-every", "1", "--run-dir", "w", cwd=tmp_path)
    wait_for(tmp_path / "w" / "checkpoint.pt", proc)
    workers = worker_pids(proc.pid)
    assert len(workers) == 2
    os.kill(workers[1], signal.SIGKILL)
    t0 = time.time()
    _, err = proc.communicate(timeout=60)
    assert time.time() - t0 < 10 and proc.returncode == 1
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"Ant worker 2 of 2 (pid {workers[1]}) died (exit code -9, killed by signal 9)" in lines[0]
    assert "resume with: python" in lines[0]


def test_ablation_resumes_interrupted_runs_passes_signals_on_and_locks_its_folder(tmp_path):
    grid = ["compare", "--methods", "IBOL", "--seeds", "1", "--epochs", "150", "--workers", "1", "--out", "g",
            "--extra", "--num-trajectories 4 --num-u-samples 8 --num-z-samples 2 --eval-trajectories 16 "
                       "--checkpoint-every 5 --eval-every 150"]
    first = start("ablation.py", *grid, cwd=tmp_path)
    name = "ibol_s1"  # the grid's one run
    wait_for(tmp_path / "g" / f"{name}.log", first)  # the runner holds the lock; its run is starting
    second = run("ablation.py", *grid, cwd=tmp_path, check=False)  # a second runner on the same folder
    assert second.returncode == 2 and "another ablation.py (pid" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    # the signal right after the first checkpoint (epoch 5 of 150): a tiny epoch takes tens of milliseconds,
    # so waiting for anything slower here (the second runner above) could let the run finish first
    wait_for(tmp_path / "g" / name / "checkpoint.pt", first, poll=0.002)
    first.send_signal(signal.SIGINT)
    out, err = first.communicate(timeout=120)
    assert first.returncode == 130 and "Traceback" not in err, err
    assert f"{name}: stopped with a checkpoint (exit 130)" in out
    stopped_at = torch.load(tmp_path / "g" / name / "checkpoint.pt", weights_only=True)["epoch"]
    assert 0 < stopped_at < 150
    again = run("ablation.py", *grid, cwd=tmp_path)  # the same command resumes the grid
    assert "from their checkpoints)" in again.stdout and f"{name}: done" in again.stdout
    assert "(resumed)" in again.stdout.split(f"{name}: done")[1].splitlines()[0]
    assert not list((tmp_path / "g").glob("*.interrupted-*"))  # resumed, not moved aside and restarted
    # (that a resumed run equals the uninterrupted one is checked per script by the signal test above)
    assert torch.load(tmp_path / "g" / name / "checkpoint.pt", weights_only=True)["epoch"] == 150


PROBE = """
import os, sys
print(__name__, os.getcwd(), sys.argv[1:], sys.path[0], os.environ.get("IBOL_PROBE"))
print(sorted(m for m in ("pointenv", "metrics", "runs", "ibol", "conftest") if m in sys.modules))
if sys.argv[1] == "exit":
    sys.exit(3)
if sys.argv[1] == "raise":
    raise ValueError("probe")
"""


@pytest.mark.parametrize("mode", ["exit", "raise", "ok"])
def test_a_warm_run_is_the_same_process_as_a_cold_one(tmp_path, monkeypatch, mode):
    """conftest.run forks each script from a warm interpreter (tests/warm_start.py): the script sees the same
    __name__, cwd, argv, sys.path[0], environment and no module of the repo, and ends with the same exit status
    and output as in a new interpreter (IBOL_TESTS_COLD=1), a SystemExit or a traceback included."""
    (tmp_path / "probe.py").write_text(PROBE)
    monkeypatch.setenv("IBOL_PROBE", "set by the test")
    warm = run("probe.py", mode, "a b", cwd=tmp_path, check=False)
    monkeypatch.setenv("IBOL_TESTS_COLD", "1")
    cold = run("probe.py", mode, "a b", cwd=tmp_path, check=False)
    assert warm.returncode == cold.returncode == {"exit": 3, "raise": 1, "ok": 0}[mode]
    assert warm.stdout == cold.stdout, (warm.stdout, cold.stdout)
    first, second = cold.stdout.splitlines()
    here = os.path.realpath(tmp_path)
    assert first == f"__main__ {here} ['{mode}', 'a b'] {here} set by the test" and second == "[]", first
    last = lambda p: p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ""  # noqa: E731
    assert last(warm) == last(cold) == ("ValueError: probe" if mode == "raise" else "")


def test_progress_prints_a_line_when_stdout_is_not_a_terminal(monkeypatch):
    """Off a terminal the epoch loop prints 'script: epoch n/total (p%)  t min  figures' every `every`
    seconds (here 0: after every epoch), with the last set_postfix, and iterates start..total-1."""
    import io

    out = io.StringIO()
    bar = runs.LogProgress("ibol.py", 2, 5, every=0.0, out=out)
    seen = []
    for epoch in bar:
        seen.append(epoch)
        bar.set_postfix(ret="-1.25", sps="900", refresh=False)
    bar.close()
    lines = out.getvalue().splitlines()
    assert seen == [2, 3, 4] and len(lines) == 3
    assert lines[0].startswith("ibol.py: epoch 3/5 (60%)  ") and lines[-1].startswith("ibol.py: epoch 5/5 (100%)")
    assert lines[-1].endswith("ret=-1.25 sps=900")
    quiet = io.StringIO()
    assert list(runs.LogProgress("x", 0, 3, every=3600.0, out=quiet)) == [0, 1, 2] and quiet.getvalue() == ""
    monkeypatch.setattr("sys.stdout", io.StringIO())  # not a terminal: the line printer, not tqdm
    assert isinstance(runs.progress("ibol.py", 0, 3), runs.LogProgress)


def test_new_run_dir_writes_args_and_never_reuses_a_directory(tmp_path, monkeypatch):
    """runs.new_run_dir: runs/{parts}__{time} or --run-dir, with args.json; an existing one is refused."""
    from types import SimpleNamespace

    monkeypatch.chdir(tmp_path)
    args = SimpleNamespace(run_dir=None, seed=3, lr=1e-3)
    monkeypatch.setattr(runs.time, "time", lambda: 1234.5)
    d = runs.new_run_dir(args, "PointEnv", "ibol", 3)
    assert d == os.path.join("runs", "PointEnv__ibol__3__1234")
    assert (tmp_path / d / "args.json").read_text() == '{\n "run_dir": null,\n "seed": 3,\n "lr": 0.001\n}'
    with pytest.raises(ValueError, match="exists; a run never overwrites another"):
        runs.new_run_dir(args, "PointEnv", "ibol", 3)
    args.run_dir = str(tmp_path / "mine")
    assert runs.new_run_dir(args, "ignored") == args.run_dir and (tmp_path / "mine" / "args.json").is_file()


def test_check_args_refuses_each_bad_value_with_one_line(capsys):
    from types import SimpleNamespace

    def refused(**fields):
        args = SimpleNamespace(**{"epochs": 2, "beta": 0.1, "device": None, "bf16": False, **fields})
        with pytest.raises(SystemExit) as e:
            runs.check_args(args, "x.py", counts=("epochs",), non_negative=("beta",))
        return e.value.code, capsys.readouterr().err

    assert refused(epochs=0) == (2, "x.py: error: --epochs must be >= 1, got 0\n")
    assert refused(beta=-1.0) == (2, "x.py: error: --beta must be >= 0, got -1.0\n")
    assert refused(beta=math.nan) == (2, "x.py: error: --beta must be finite\n")
    assert refused(device="tpu") == (2, "x.py: error: unknown device 'tpu'; known: cpu, cuda, mps\n")
    args = SimpleNamespace(epochs=1, beta=0.0, device=None, bf16=False)
    runs.check_args(args, "x.py", counts=("epochs",), non_negative=("beta",))
    assert args.device == "cpu"


def test_clock_counts_training_seconds_without_evaluations(monkeypatch):
    now = iter([100.0, 103.0, 110.0, 112.0, 112.0])  # start, evaluation 103-110, then two readings at 112
    monkeypatch.setattr(runs.time, "time", lambda: next(now))
    clock = runs.Clock(seconds_before=50.0)
    with clock.excluding():
        pass
    assert clock.train_seconds() == 50.0 + 12.0 - 7.0 and clock.elapsed() == 12.0


def test_atomic_save_leaves_only_the_finished_file(tmp_path):
    path = tmp_path / "checkpoint.pt"
    runs.atomic_save({"epoch": 3}, str(path))
    runs.atomic_save({"epoch": 4}, str(path))
    assert os.listdir(tmp_path) == ["checkpoint.pt"] and torch.load(path, weights_only=True) == {"epoch": 4}


def test_replay_buffer_wraps_around_samples_what_is_filled_and_restores():
    buf = runs.ReplayBuffer(4, {"obs": 1, "r": 1})
    buf.add({"obs": torch.tensor([[1.0], [2.0], [3.0]]), "r": torch.tensor([[10.0], [20.0], [30.0]])})
    buf.add({"obs": torch.tensor([[4.0], [5.0]]), "r": torch.tensor([[40.0], [50.0]])})  # 5 overwrites 1
    assert (buf.n, buf.i) == (4, 1) and buf.data["obs"].view(-1).tolist() == [5, 2, 3, 4]
    again = runs.ReplayBuffer(4, {"obs": 1, "r": 1})
    again.load(buf.state())
    assert (again.n, again.i) == (4, 1) and torch.equal(again.data["r"], buf.data["r"])
    torch.manual_seed(0)
    b = buf.sample(64)
    assert set(b["obs"].view(-1).tolist()) == {2.0, 3.0, 4.0, 5.0}  # uniform over what is filled; 1 is gone
    assert torch.equal(b["r"], b["obs"] * 10)  # the fields of one transition stay together
    half = runs.ReplayBuffer(4, {"obs": 1})
    half.add({"obs": torch.tensor([[7.0], [8.0]])})
    torch.manual_seed(0)
    assert set(half.sample(32)["obs"].view(-1).tolist()) == {7.0, 8.0}  # never the empty rows


def test_a_killed_grid_runner_takes_its_cells_with_it_and_the_same_command_resumes(tmp_path):
    """SIGKILL to ablation.py (no handler runs): its cell dies within seconds rather than running on beside
    the next command's resumed one, keeps its last checkpoint, and the same command resumes it to a record
    that says what made it."""
    grid = ["compare", "--methods", "IBOL", "--seeds", "1", "--epochs", "40", "--workers", "1", "--out", "g",
            "--records", "records", "--extra", "--num-trajectories 4 --num-u-samples 8 --num-z-samples 2 "
                                              "--eval-trajectories 16 --checkpoint-every 5 --eval-every 40"]
    first = start("ablation.py", *grid, cwd=tmp_path)
    wait_for(tmp_path / "g" / "ibol_s1" / "checkpoint.pt", first, poll=0.002)
    (cell,) = subprocess.run(["pgrep", "-P", str(first.pid)], capture_output=True, text=True).stdout.split()
    first.kill()
    first.communicate(timeout=60)
    t0 = time.time()
    while os.path.exists(f"/proc/{cell}") and "zombie" not in open(f"/proc/{cell}/status").read().lower():
        assert time.time() - t0 < 10, "the cell outlived its launcher"
        time.sleep(0.05)
    stopped_at = torch.load(tmp_path / "g" / "ibol_s1" / "checkpoint.pt", weights_only=True)["epoch"]
    assert 0 < stopped_at < 40
    again = run("ablation.py", *grid, cwd=tmp_path)
    assert "1 to run (1 from their checkpoints)" in again.stdout and "ibol_s1: done" in again.stdout
    prov = json.loads((tmp_path / "records" / "ibol_s1" / "provenance.json").read_text())
    assert prov["script"] == "ibol.py" and prov["machine"]["cpu_capability"]
