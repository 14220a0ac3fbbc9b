"""The Ray executor (ablation.py --ray) on a real two-node Ray cluster on this machine: a head and a second
`ray start --address` node, each with one CPU, inside a network namespace of the test's own (loopback only:
Ray would otherwise swap 127.0.0.1 for the machine's interface address), with an auth token under the test's
own HOME. Skipped, with the reason, where Ray is not installed or no namespace can be made."""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -r requirements-cluster.txt)")

REPO = Path(__file__).resolve().parent.parent
# two IBOL cells on PointEnv (seeds 1 and 2), evaluated once, at the end, and checkpointed every 5 epochs
# (--checkpoint-every does not change a run's numbers, so records match without it). Long enough to be caught
# mid-cell: at 40 epochs (12 s a cell, the suite alone on an AVX512 machine) both cells had finished before the
# launcher's Ctrl-C reached them.
EPOCHS = 120
CELLS = ["compare", "--methods", "IBOL", "--seeds", "1", "2", "--epochs", str(EPOCHS), "--threads", "1", "--extra",
         f"--num-trajectories 4 --num-u-samples 8 --num-z-samples 2 --eval-trajectories 16 --eval-every {EPOCHS} "
         "--checkpoint-every 5"]
NAMES = ["ibol_s1", "ibol_s2"]
HEALTH = {"RAY_health_check_period_ms": "500", "RAY_health_check_failure_threshold": "2",
          "RAY_health_check_timeout_ms": "500", "RAY_health_check_initial_delay_ms": "0",
          "RAY_USAGE_STATS_ENABLED": "0"}


class Cluster:
    def __init__(self, ns: str, home: str):
        self.ns, self.env = ns, {**os.environ, "HOME": home, **HEALTH}
        self.env.pop("PYTHONPATH", None)
        self.address, self.worker_port = "127.0.0.1:6380", 23111

    def sh(self, *cmd, check=True, **kw):
        return subprocess.run(["ip", "netns", "exec", self.ns, *cmd], env=self.env, capture_output=True, text=True,
                              check=check, timeout=120, **kw)

    def popen(self, *cmd, **kw):
        return subprocess.Popen(["ip", "netns", "exec", self.ns, *cmd], env=self.env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, **kw)

    def start_worker(self):
        self.sh("ray", "start", "--address", self.address, "--node-ip-address", "127.0.0.1", "--num-cpus", "1",
                "--node-manager-port", str(self.worker_port), "--disable-usage-stats")

    def raylet(self, port: int):
        """(pid, node id) of the raylet serving --node-manager-port `port`."""
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if args and args[0].endswith(b"raylet") and f"--node_manager_port={port}".encode() in args:
                node = next(a for a in args if a.startswith(b"--node_id=")).split(b"=", 1)[1].decode()
                return int(pid), node
        return None, None

    def ablation(self, *args, cwd):
        return self.popen(sys.executable, str(REPO / "ablation.py"), *map(str, args), "--ray", self.address, cwd=cwd)


def kill_namespace(ns: str):
    """SIGKILL every process in network namespace `ns` (this test's Ray nodes and their workers): nothing of
    another Ray on the machine."""
    try:
        inode = os.stat(f"/run/netns/{ns}").st_ino
    except OSError:
        return
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if os.stat(f"/proc/{pid}/ns/net").st_ino == inode:
                os.kill(int(pid), signal.SIGKILL)
        except OSError:
            pass


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The two-node cluster, and beside its start-up the same grid on the local executor (the reference)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("a network namespace needs root and iproute2's ip")
    ns = f"ibolray{os.getpid()}"
    if subprocess.run(["ip", "netns", "add", ns], capture_output=True).returncode != 0:
        pytest.skip("cannot make a network namespace here (ip netns add failed)")
    home, ref = tempfile.mkdtemp(prefix="rayhome"), tmp_path_factory.mktemp("local")
    reference = subprocess.Popen([sys.executable, str(REPO / "ablation.py"), *CELLS, "--out", "out", "--records",
                                  "records"], cwd=ref, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    c = Cluster(ns, home)
    try:
        c.sh("ip", "link", "set", "lo", "up")
        c.sh("ray", "get-auth-token", "--generate")  # the token lives in HOME/.ray: this test's own
        c.sh("ray", "start", "--head", "--node-ip-address", "127.0.0.1", "--port", "6380", "--num-cpus", "1",
             "--include-dashboard", "false", "--disable-usage-stats")
        c.start_worker()
        text = reference.communicate(timeout=300)[0]
        assert reference.returncode == 0, text
        c.reference = record_files(ref / "records")
        yield c
    finally:
        reference.kill()
        kill_namespace(ns)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        shutil.rmtree(home, ignore_errors=True)


def record_files(records: Path) -> dict:
    """Every record's files, as compared across executors: exact bytes, but curve.jsonl's training seconds
    (wall-clock) and provenance.json's finishing date."""
    out = {}
    for d in sorted(records.iterdir()):
        for f in sorted(d.iterdir()):
            if f.name == "curve.jsonl":  # as composed: a resumed run's repeated epochs, the last evaluation
                from metrics import load_curve

                out[d.name, f.name] = [{k: v for k, v in p.items() if k != "train_seconds"} for p in load_curve(str(d))]
            elif f.name == "provenance.json":
                out[d.name, f.name] = {k: v for k, v in json.loads(f.read_text()).items() if k != "finished"}
            elif f.suffix == ".npz":
                with np.load(f) as z:
                    out[d.name, f.name] = {k: z[k].tobytes() for k in z.files}
            else:
                out[d.name, f.name] = f.read_bytes()
    return out


def wait_for(predicate, timeout, what):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def checkpoint_epoch(run_dir: Path):
    from grids.local import checkpoint_epoch as epoch

    return epoch(str(run_dir))


def test_the_ray_executor_on_a_two_node_cluster(cluster, tmp_path):
    """Two scenarios in turn on one cluster (pytest-xdist would otherwise start a cluster per test process on
    two cores), each ending with the local executor's records, bit for bit: Ctrl-C and then SIGKILL to the
    launcher, each followed by the same command; a node killed mid-cell."""
    t0 = time.time()
    killed_launcher(cluster, cluster.reference, tmp_path / "launcher")
    t1 = time.time()
    killed_node(cluster, cluster.reference, tmp_path / "node")
    print(f"Ray scenarios: launcher {t1 - t0:.1f} s, node {time.time() - t1:.1f} s")


def killed_launcher(cluster, local_records, tmp_path):
    """Ctrl-C on the launcher stops the cells at an epoch boundary with their checkpoints, as a local grid
    does; the same command resumes them; SIGKILL to that launcher once a newer checkpoint has reached it;
    the same command again finishes only what is missing, from the checkpoints, bit for bit."""
    tmp_path.mkdir()
    out = tmp_path / "out"
    grid = [*CELLS, "--out", "out", "--records", "records"]
    epochs = lambda: [checkpoint_epoch(out / n) or 0 for n in NAMES]
    proc = cluster.ablation(*grid, cwd=tmp_path)
    wait_for(lambda: max(epochs()) >= 5, 120, "a checkpoint to reach the launcher")
    proc.send_signal(signal.SIGINT)
    text = proc.communicate(timeout=240)[0]  # an epoch boundary, then the checkpoints: minutes on a loaded machine
    assert proc.returncode == 130, text
    assert "stopped with a checkpoint (exit 130)" in text and "run the same command again to resume" in text, (text, epochs(), [(out / f"{n}.log").read_text()[-600:] for n in NAMES])
    stopped = epochs()  # a cell that had not reached its first checkpoint yet has none
    assert all(e < EPOCHS for e in stopped) and max(stopped) > 0
    # the cells with a checkpoint were stopped by the signal; one that had not started yet (a loaded machine)
    # has no log
    logs = {n: (out / f"{n}.log").read_text() for n, e in zip(NAMES, stopped) if e}
    assert all("SIGINT" in log for log in logs.values()), (text, stopped, logs)
    proc = cluster.ablation(*grid, cwd=tmp_path)
    wait_for(lambda: max(epochs()) > max(stopped), 120, "a newer checkpoint to reach the launcher")
    proc.kill()  # SIGKILL: no handler runs; Ray ends the launcher's tasks, their scripts die with them
    text = proc.communicate()[0]
    assert f"2 to run ({sum(e > 0 for e in stopped)} from their checkpoints)" in text
    from grids.local import is_finished

    done = [n for n in NAMES if is_finished(str(out / n), EPOCHS)]  # finished before the kill, if any
    again = cluster.ablation(*grid, cwd=tmp_path)
    text = again.communicate(timeout=300)[0]
    assert again.returncode == 0, text
    # only what was missing runs again, and what has a checkpoint resumes from it (a checkpoint of the last
    # epoch whose evaluation was cut short is not resumable: that cell starts again, as on the local executor)
    (line,) = [line for line in text.splitlines() if " to run" in line]
    assert f"{len(done)} already finished, {2 - len(done)} to run" in line, text
    assert len(done) == 2 or "(resumed from epoch " in text, text
    assert record_files(tmp_path / "records") == local_records  # resumed twice, bit for bit, no record lost
    assert sorted(p.name for p in (tmp_path / "records").iterdir()) == NAMES
    print(f"Ctrl-C: exit 130, checkpoints at epochs {stopped}; killed launcher: {done or 'no cell'} finished "
          "before the kill; the rerun: " + "; ".join(line.strip() for line in text.splitlines() if "resumed" in line))


def killed_node(cluster, local_records, tmp_path):
    """The worker node's raylet killed (its pid, nothing broader) while its cell runs: Ray runs the cell again
    on the head, which continues from the last checkpoint the store holds, not from epoch 0."""
    tmp_path.mkdir()
    pid, node = cluster.raylet(cluster.worker_port)
    assert pid is not None
    proc = cluster.ablation(*CELLS, "--out", "out", "--records", "records", cwd=tmp_path)

    def on_worker():
        for n in NAMES:
            log = tmp_path / "out" / f"{n}.log"
            if log.exists() and f"on node {node}" in log.read_text() and (checkpoint_epoch(tmp_path / "out" / n) or 0) >= 5:
                return n
    wait_for(on_worker, 120, "a checkpoint of the worker node's cell")
    victim = on_worker()
    os.kill(pid, signal.SIGKILL)
    text = proc.communicate(timeout=300)[0]
    assert proc.returncode == 0, text
    log = (tmp_path / "out" / f"{victim}.log").read_text()
    (resumed,) = [line for line in log.splitlines() if "attempt 2" in line]
    epoch = int(resumed.split("resuming from epoch ")[1])
    assert epoch >= 5 and f"on node {node}" not in resumed  # on the head, from the checkpoint
    print(f"killed node: {victim} continued on the head from epoch {epoch}: {resumed}")
    assert f"{victim}: done" in text and f"(resumed from epoch {epoch})" in text
    (other,) = set(NAMES) - {victim}
    first = (tmp_path / "out" / f"{other}.log").read_text().splitlines()[0]
    assert "attempt 1" in first and f"on node {node}" not in first  # the other cell: once, on the head
    assert record_files(tmp_path / "records") == local_records  # no record lost, none duplicated, bit for bit
    assert sorted(p.name for p in (tmp_path / "records").iterdir()) == NAMES
