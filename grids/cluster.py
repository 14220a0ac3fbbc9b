"""The Ray executor: every cell a Ray task on a cluster, with the local executor's resume rule.

Ray does what it already does: it places each cell on a node with --threads free CPUs, ships the repo's code
to every node (runtime_env working_dir) and starts a cell again when its worker or node was lost
(max_retries). Ray core tasks rather than Ray Tune: a cell is a run of a repo script that checkpoints itself
and the grid already has a resume rule on run directories (grids/local.py), so Tune's trials, checkpoint
syncing and Tuner.restore would stand beside that rule rather than replace it. The glue is below:

- a `Store` actor on the launcher's own node holds the grid's output directory. A cell's task asks it what
  to do (`claim`: done, resume from the checkpoint it sends, or start fresh), runs the script in a scratch
  directory on its node, and sends the run's changed files back whenever the script writes a checkpoint and
  when it ends. So checkpoints reach storage every node sees (the launcher, through Ray) and a cell whose
  node is lost continues on another node from its last checkpoint, not from epoch 0; no shared filesystem
  is needed. Each claim gets an attempt number and the store refuses files from an older attempt.
- the launcher's Ctrl-C or SIGTERM is passed to the store, and each task passes it to its script, which stops
  at its next epoch boundary with a checkpoint that is sent back; cells not yet started do not start.
- the launcher killed: Ray ends its tasks (the scripts die with their task: PR_SET_PDEATHSIG), the output
  directory keeps the last checkpoints, and the same command again finishes only what is missing. A finished
  cell's provenance.json comes with its last files, before its metrics.json, so a cell that finished just
  before the kill is recorded with what made it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time

try:
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
except ImportError:  # optional: requirements-cluster.txt
    ray = None

import metrics

from . import records
from .cells import REPO, Cell
from .local import STOP, checkpoint_epoch, claim, die_with_launcher, status

POLL = 0.5  # seconds between a task's looks at its script (checkpoint written? stop asked?)
# not shipped to the nodes: outputs, history, pages; the cells need the scripts and checkpoints/
EXCLUDES = [".git/", "runs/", "records/", "figures/", "docs/", "tests/", "**/__pycache__/", "*.log"]


def child_setup():
    """In the script's process, before exec: the signals a Ray worker blocks or ignores given back (the
    launcher's Ctrl-C reaches the script as SIGINT), and SIGKILL when the task's worker dies (a lost node or
    launcher), so that no orphaned cell goes on beside its retry."""
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)
    die_with_launcher()  # with the task's worker; off Linux the retry still refuses an older attempt's files


def pack(run_dir: str) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(run_dir, arcname=".")
    return buf.getvalue()


def write_atomic(path: str, data: bytes):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = os.path.join(os.path.dirname(path), f".tmp-upload.{os.path.basename(path)}")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


class _Store:
    """The launcher's output directory, seen from the cells' tasks (a Ray actor on the launcher's node)."""

    def __init__(self, out: str, code: dict):
        self.out, self.code, self.signum, self.attempts = out, code, None, {}

    def claim(self, cell: Cell):
        """(state, attempt, checkpoint epoch, tar of OUT/NAME to resume from or None): grids/local.py's rule."""
        state = claim(cell, self.out)
        self.attempts[cell.name] = self.attempts.get(cell.name, 0) + 1
        d = os.path.join(self.out, cell.name)
        if state != "resume":
            return state, self.attempts[cell.name], None, None
        return state, self.attempts[cell.name], checkpoint_epoch(d), pack(d)

    def put(self, name: str, attempt: int, files: dict, log: bytes = b"", made: dict | None = None) -> bool:
        """Write a task's changed files into OUT/NAME (each atomically, metrics.json last: it marks a finished
        run) and append to OUT/NAME.log; False, and nothing written, for an older attempt's files. `made`
        (script, machine, inputs) comes with a finished run's last files: its provenance.json is written before
        its metrics.json, so that a finished run always says what made it, even when the launcher is killed
        before it sees the task's result."""
        if self.attempts.get(name) != attempt:
            return False
        if made is not None:
            prov = records.provenance(made["script"], made["machine"], made["inputs"], self.code)
            files = {**files, "provenance.json": json.dumps(prov, indent=1).encode()}
        for rel in sorted(files, key=lambda r: r == "metrics.json"):
            write_atomic(os.path.join(self.out, name, rel), files[rel])
        if log:
            with open(os.path.join(self.out, f"{name}.log"), "ab") as f:
                f.write(log)
        return True

    def stop(self, signum: int):
        self.signum = signum

    def stopping(self):
        return self.signum


class Watcher:
    """A task's view of its script's run directory: the files changed since the last upload."""

    def __init__(self, run_dir: str, log: str, epochs: int):
        self.run_dir, self.log, self.epochs, self.seen, self.log_at = run_dir, log, epochs, {}, 0

    def changed(self, final: bool) -> dict:
        """The changed files; before the final upload without the last epoch's metrics.json, which marks the
        run finished in the launcher's folder: it goes with the final upload, after the run's provenance
        (the upload of the last checkpoint, made at the next look, would otherwise carry it ahead when it is
        written in between, and a launcher killed then would find a finished run that does not say what made
        it)."""
        files = self._changed(final)
        if not final and "metrics.json" in files:
            try:
                last = json.loads(files["metrics.json"]).get("epoch") == self.epochs
            except ValueError:
                last = True  # being written: the next look reads it whole
            if last:
                del files["metrics.json"]
                self.seen.pop("metrics.json", None)
        return files

    def _changed(self, final: bool) -> dict:
        files = {}
        for root, _, names in os.walk(self.run_dir):
            for n in names:
                path = os.path.join(root, n)
                rel = os.path.relpath(path, self.run_dir)
                if n.startswith(".tmp"):
                    continue  # a checkpoint being written (runs.atomic_save)
                try:
                    st = os.stat(path)
                    key = (st.st_mtime_ns, st.st_size)
                    if self.seen.get(rel) == key:
                        continue
                    with open(path, "rb") as f:
                        data = f.read()
                except OSError:
                    continue
                if not final and rel.endswith(".jsonl"):  # a line being appended: up to the last whole line
                    data = data[:data.rfind(b"\n") + 1]
                files[rel], self.seen[rel] = data, key
        return files

    def new_log(self) -> bytes:
        try:
            with open(self.log, "rb") as f:
                f.seek(self.log_at)
                data = f.read()
        except OSError:
            return b""
        self.log_at += len(data)
        return data


def _run_cell(cell: Cell, threads: int, extra: list, store, inputs: dict, out: str) -> dict:
    """One cell on whichever node Ray chose (the task's body; Ray runs it again on another node when this
    one is lost)."""
    started = time.time()
    if ray.get(store.stopping.remote()) is not None:
        return {"rc": None}
    state, attempt, epoch, blob = ray.get(store.claim.remote(cell))
    node = ray.get_runtime_context().get_node_id()
    if state == "done":  # an earlier attempt finished and sent everything, then its node was lost
        return {"rc": 0, "machine": records.machine(), "inputs": None, "seconds": 0.0, "node": node}
    cell.resume = state == "resume"
    root = os.path.join(tempfile.gettempdir(), "ibol-grid")
    # the inputs at the same path on every node (by content), so that a resumed checkpoint's args still hold
    local_inputs = {}
    for path, data in inputs.items():
        local = os.path.join(root, "inputs", hashlib.sha256(data).hexdigest()[:16], os.path.basename(path))
        if not os.path.isfile(local):
            write_atomic(local, data)
        local_inputs[path] = local
    back = {v: k for k, v in local_inputs.items()}  # this node's input paths -> the launcher's
    cell.args = [local_inputs.get(a, a) for a in cell.args]
    run_dir = os.path.join(root, "runs", node[:12], hashlib.sha256(out.encode()).hexdigest()[:12], cell.name)
    shutil.rmtree(run_dir, ignore_errors=True)  # an earlier attempt on this node
    os.makedirs(os.path.dirname(run_dir), exist_ok=True)
    if blob is not None:
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            tar.extractall(run_dir, filter="data")
    log = f"{run_dir}.log"
    how = f"resuming from epoch {epoch}" if cell.resume else "from epoch 0"
    with open(log, "w") as f:
        f.write(f"ablation.py: {cell.name}, attempt {attempt}, on node {node}, {how}\n")
    watcher = Watcher(run_dir, log, cell.epochs)
    cmd = cell.command(run_dir, threads, extra)
    with open(log, "a") as f:
        proc = subprocess.Popen([sys.executable, cmd[0], *cmd[1:]], stdout=f, stderr=f, cwd=os.getcwd(),
                                preexec_fn=child_setup, start_new_session=True)
    signalled, last_ckpt = None, None

    def send(final: bool, made: dict | None = None):
        files = watcher.changed(final)
        for name in ("args.json", "metrics.json"):  # the launcher's paths, not this node's scratch ones
            if name in files:
                obj = json.loads(files[name])
                obj = {k: back.get(v, v) if isinstance(v, str) else v for k, v in obj.items()}
                if name == "args.json":
                    obj["run_dir"] = os.path.join(out, cell.name)
                files[name] = json.dumps(obj, indent=1).encode()
        if not ray.get(store.put.remote(cell.name, attempt, files, watcher.new_log(), made)):
            proc.kill()  # a newer attempt of this cell exists: this one has been given up
            raise RuntimeError(f"{cell.name}: attempt {attempt} was superseded")

    while proc.poll() is None:
        time.sleep(POLL)
        signum = ray.get(store.stopping.remote())
        if signum is not None and signalled is None:
            proc.send_signal(signum)
            signalled = signum
            with open(log, "a") as f:
                f.write(f"ablation.py: the launcher got {signal.Signals(signum).name}: passed on to the script\n")
        try:
            ckpt = os.stat(os.path.join(run_dir, "checkpoint.pt")).st_mtime_ns
        except OSError:
            ckpt = None
        if ckpt != last_ckpt:  # a new checkpoint goes back at once
            last_ckpt = ckpt
            send(False)
    hashes = records.inputs_of(metrics.load_json(os.path.join(run_dir, "args.json")), os.getcwd())
    for v in hashes.values():  # as the launcher names them
        v["path"] = back.get(v["path"], v["path"])
    made = {"script": cell.script, "machine": records.machine(), "inputs": hashes} if proc.returncode == 0 else None
    send(True, made)
    shutil.rmtree(run_dir, ignore_errors=True)  # all of it is in the launcher's output folder now
    os.remove(log)
    return {"rc": proc.returncode, "machine": made and made["machine"], "inputs": hashes,
            "seconds": time.time() - started, "node": node, "resumed_from": epoch if cell.resume else None}


class RayExecutor:
    """The executor behind --ray ADDRESS (the local executor's interface: grids/local.py)."""

    def __init__(self, address: str, retries: int, fail):
        if ray is None:
            fail("--ray needs Ray, which is not installed: pip install -r requirements-cluster.txt")
        if address.startswith("ray://"):
            fail(f"--ray {address}: Ray Client runs the launcher's part on the head, so the records would not come "
                 "back here; run ablation.py on a node of the cluster (the head, say) with --ray auto")
        self.address, self.retries, self.fail = address, retries, fail

    def describe(self) -> str:
        return f"Ray at {self.address}, up to {self.retries} retries a cell"

    def connect(self, out: str):
        excludes = list(EXCLUDES)
        rel = os.path.relpath(out, REPO)
        if not rel.startswith(".."):
            excludes.append(rel.rstrip("/") + "/")
        runtime_env = {"working_dir": REPO, "excludes": excludes}
        kwargs = dict(runtime_env=runtime_env, log_to_driver=False, logging_level="WARNING")
        try:
            if self.address == "local":  # a new one-machine cluster, never one that runs already
                ray.init(address="local", include_dashboard=False, **kwargs)
            else:
                ray.init(address=self.address, **kwargs)
        except Exception as e:  # no cluster there, an auth token missing, ...
            self.fail(f"--ray {self.address}: cannot connect: {type(e).__name__}: {str(e).splitlines()[0][:300]}")

    def run(self, cells, out: str, threads: int, extra, finished):
        self.connect(out)
        if threading.current_thread() is threading.main_thread():
            STOP.install()  # again after ray.init, which sets handlers of its own
        try:
            cpus = ray.cluster_resources().get("CPU", 0)
            nodes = sum(n["Alive"] for n in ray.nodes())
            print(f"  Ray: {nodes} nodes, {cpus:g} CPUs, {threads} a cell", flush=True)
            here = ray.get_runtime_context().get_node_id()
            store = ray.remote(num_cpus=0)(_Store).options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=False)).remote(out, records.code_version())
            task = ray.remote(_run_cell).options(num_cpus=threads, max_retries=self.retries, retry_exceptions=False)
            cells = sorted(cells, key=lambda c: -c.cost * c.epochs)
            refs = {}
            for c in cells:
                inputs = {}
                if c.needs:
                    with open(c.needs, "rb") as f:
                        inputs[c.needs] = f.read()
                refs[task.remote(c, threads, list(extra), store, inputs, out)] = c
            told = None
            while refs:
                if STOP.signum is not None and told is None:
                    told = STOP.signum
                    store.stop.remote(told)
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=POLL)
                for ref in ready:
                    cell = refs.pop(ref)
                    try:
                        r = ray.get(ref)
                    except ray.exceptions.RayError as e:
                        print(f"  {cell.name}: FAILED on Ray after {self.retries} retries "
                              f"({type(e).__name__}: {str(e).splitlines()[0][:200]}); its checkpoint, if any, is in "
                              f"{out}/{cell.name}: the same command resumes it", flush=True)
                        continue
                    rc = r["rc"]
                    if rc == 0:
                        machine, inputs = r["machine"], r["inputs"]
                        if inputs is None:  # finished by an earlier attempt: what made it, as its files say
                            d = os.path.join(out, cell.name)
                            prov = metrics.load_json(os.path.join(d, "provenance.json")) or {}
                            machine = prov.get("machine") or machine
                            inputs = prov.get("inputs")
                            if inputs is None:
                                inputs = records.inputs_of(metrics.load_json(os.path.join(d, "args.json")), REPO)
                        finished(cell, machine, inputs)
                    resumed, secs = r.get("resumed_from"), r.get("seconds", 0.0)
                    print(f"  {cell.name}: {status(cell.name, rc, secs)}"
                          f"{f' (resumed from epoch {resumed})' if resumed is not None else ''}", flush=True)
        finally:
            ray.shutdown()
