"""Records: the small part of a finished cell's run that a repository can hold, and what made it.

A record (DIR/NAME, tens of KB) keeps args.json (the arguments the script resolved), metrics.json,
curve.jsonl, eval_samples.npz (the prior skills' z, S_T and external returns and the fixed skills' traces,
float32), command.json (the grid's flags) and provenance.json: the content hash of every input file (the
linearizer, a skill policy), the code version and the CPU kind of the machine that finished the run. Every
path in a record is relative to the record.

A cell matches a record when the arguments its script resolves today, and the hashes of the files it would
read, equal the record's, ignoring IGNORED (what does not change the numbers). The CPU kind and the code
version are kept, not matched: seeds reproduce bit for bit only within a kind, and a record made by older
code is still the result of the same arguments.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import io
import json
import os
import shutil
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout

import numpy as np

import metrics

from .cells import REPO, Cell

# arguments that do not change a run's numbers: where it is written and how it is named, how often it is
# checkpointed (--resume continues bit for bit), the env worker processes (tests/test_device.py: --workers N
# gives the same run) and the device (a record made on another device is the same experiment, as one made on
# another CPU kind; provenance.json keeps both). --threads is matched: another thread count gives other
# float32 round-off (ibol.py, PointEnv, 20 epochs: metrics.json differs between --threads 1 and 2).
IGNORED = ("run_dir", "resume", "exp_name", "checkpoint_every", "workers", "device")
INPUTS = ("linearizer", "skills")  # arguments naming a file the run reads: matched by content, not by path
RECORD_SAMPLES = ("z", "s", "z_fixed", "traces", "s_low_range", "external_return")  # what a record keeps


def sha256(path: str) -> str:
    """The file's sha256, read once per process while its size and mtime stay (a grid asks for the same
    linearizer's hash for every cell, of the run directory and of the record)."""
    st = os.stat(path)
    return _sha256(os.path.abspath(path), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=None)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def inputs_of(args, cwd: str) -> dict:
    """{argument: {"path", "sha256"}} of the input files a run's args name (paths relative to `cwd`, the
    script's working directory); a file that is not there has sha256 None."""
    out = {}
    for k in INPUTS:
        path = (args or {}).get(k)
        if path:
            full = os.path.join(cwd, path)
            out[k] = {"path": path, "sha256": sha256(full) if os.path.isfile(full) else None}
    return out


def machine() -> dict:
    """The machine that finished a run: its CPU kind (seeds reproduce bit for bit only within one: AVX2 and
    AVX512 give different float32 round-off) and torch build."""
    import torch

    return {"cpu_capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__}


@functools.lru_cache(maxsize=None)
def code_version() -> dict:
    """The repository's commit, and whether tracked files differ from it; None outside a git checkout."""
    def git(*args):
        return subprocess.run(["git", "-C", REPO, *args], capture_output=True, text=True, timeout=30)
    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return {"commit": None, "modified": None}
        return {"commit": head.stdout.strip(),
                "modified": bool(git("status", "--porcelain", "--untracked-files=no").stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "modified": None}


def provenance(script: str, machine_: dict, inputs: dict, code: dict | None = None) -> dict:
    """What made a finished run: its script, input files, code (this checkout's, unless given) and machine."""
    return {"script": script, "inputs": inputs, "code": code or code_version(), "machine": machine_,
            "finished": time.strftime("%Y-%m-%d")}


def write_provenance(run_dir: str, cell: Cell, machine_: dict, inputs: dict):
    """provenance.json in a finished run's directory: what made it (the record carries it on)."""
    write_json(os.path.join(run_dir, "provenance.json"), provenance(cell.script, machine_, inputs))


def cpu_kind(run_dir: str):
    """The CPU kind of the machine that finished a run (provenance.json), or None."""
    return ((metrics.load_json(os.path.join(run_dir, "provenance.json")) or {}).get("machine") or {}).get(
        "cpu_capability")


def relative(path, start: str):
    """`path` (absolute, or relative to the repo: the scripts run there) relative to `start`."""
    if not path:
        return path
    return os.path.relpath(os.path.join(REPO, path) if not os.path.isabs(path) else path, start)


def write_record(run_dir: str, record_dir: str, command: dict | None = None):
    """A finished run's record (see the module's docstring), written to a temporary folder, then renamed; the
    low-bias samples stay behind (metrics.json summarizes them). Paths become relative to the record: the run
    directory and the input files; the hashes in provenance.json identify the inputs."""
    tmp = f"{record_dir}.tmp{os.getpid()}"
    os.makedirs(tmp)
    if os.path.exists(os.path.join(run_dir, "curve.jsonl")):
        shutil.copyfile(os.path.join(run_dir, "curve.jsonl"), os.path.join(tmp, "curve.jsonl"))
    record_abs = os.path.abspath(record_dir)
    m = metrics.load_metrics(run_dir)
    if m is not None:  # downstream.py's names its input files too
        for k in INPUTS:
            if isinstance(m.get(k), str):
                m[k] = relative(m[k], record_abs)
        write_json(os.path.join(tmp, "metrics.json"), m)
    args = metrics.load_json(os.path.join(run_dir, "args.json"))
    if args is not None:  # the scripts' paths are absolute or relative to the repo (their working directory)
        args["run_dir"] = os.path.relpath(os.path.abspath(run_dir), record_abs)
        for k in INPUTS:
            if args.get(k):
                args[k] = relative(args[k], record_abs)
        write_json(os.path.join(tmp, "args.json"), args)
    prov = metrics.load_json(os.path.join(run_dir, "provenance.json"))
    if prov is not None:
        for v in prov.get("inputs", {}).values():
            v["path"] = relative(v.get("path"), record_abs)
        write_json(os.path.join(tmp, "provenance.json"), prov)
    if command is not None:
        write_json(os.path.join(tmp, "command.json"), command)
    loaded = metrics.load_run(run_dir)  # the skill methods' samples; a downstream or linearizer run has none
    if loaded is not None:
        np.savez_compressed(os.path.join(tmp, "eval_samples.npz"), **{
            k: (v.astype(np.float32) if v.dtype.kind == "f" else v) for k, v in loaded[0].items() if k in RECORD_SAMPLES})
    if os.path.exists(record_dir):
        shutil.rmtree(record_dir)
    os.replace(tmp, record_dir)


def write_json(path: str, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)


# ----------------------------------------------------------------------------------------------------
# matching
@functools.lru_cache(maxsize=None)
def _script(script: str):
    """A repo script imported as a module (its Args and resolve_args), once per process."""
    path = os.path.join(REPO, script)
    for d in (REPO, os.path.dirname(path)):
        if d not in sys.path:
            sys.path.insert(0, d)
    spec = importlib.util.spec_from_file_location(f"_grid_{script.replace('/', '_')[:-3]}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@functools.lru_cache(maxsize=None)
def _resolve(script: str, flags: tuple) -> str:
    import tyro

    module = _script(script)
    err = io.StringIO()
    try:
        with redirect_stdout(io.StringIO()), redirect_stderr(err):
            args = module.resolve_args(tyro.cli(module.Args, args=list(flags)))
    except SystemExit:
        lines = [line.strip(" │╭╰─") for line in err.getvalue().splitlines() if line.strip(" │╭╰─")]
        raise ValueError(f"{script} {' '.join(flags)}: {lines[-1] if lines else 'the flags do not resolve'}") from None
    return json.dumps(vars(args))  # as args.json holds them (tuples as lists)


def resolved(cell: Cell, threads: int, extra=()) -> dict:
    """The arguments the cell's script resolves from the cell's flags today (its args.json, but run_dir);
    ValueError (one line) when they do not resolve."""
    return json.loads(_resolve(cell.script, tuple(cell.flags(threads, extra))))


def differences(expected: dict, run_dir: str) -> list[str]:
    """How a run directory or record differs from the arguments a cell resolves today: one phrase per field
    ("lam is 1.5 in the record, 0.45 now"), [] when it matches. Input files are compared by content: the
    hash in provenance.json against today's file."""
    args = metrics.load_json(os.path.join(run_dir, "args.json"))
    if not isinstance(args, dict):
        return ["its args.json cannot be read"]
    out = []
    for k, now in expected.items():
        if k in IGNORED or k in INPUTS:
            continue
        if k not in args:
            out.append(f"{k} is not in the record, {now!r} now")
        elif args[k] != now:
            out.append(f"{k} is {args[k]!r} in the record, {now!r} now")
    prov = (metrics.load_json(os.path.join(run_dir, "provenance.json")) or {}).get("inputs")
    if prov is None:  # an unfinished run directory: the files its args.json names (relative to the repo)
        prov = inputs_of(args, REPO)
    today = inputs_of(expected, REPO)
    for k in INPUTS:
        then = (prov.get(k) or {}).get("sha256")
        if k in today and today[k]["sha256"] is None:
            out.append(f"{k} {today[k]['path']} is missing")
        elif (k in today) != (k in prov):
            out.append(f"{k} is {args.get(k)!r} in the record, {expected.get(k)!r} now")
        elif k in today and then != today[k]["sha256"]:
            out.append(f"{k} {today[k]['path']} has other content than the record's input "
                       f"(sha256 {'not recorded' if then is None else then[:12]}, {today[k]['sha256'][:12]} now)")
    return out


def sync(cells, out: str, records_dir: str | None, threads: int, extra=(), quiet: bool = False) -> dict:
    """Bring OUT and the records in line with the cells, before a grid runs and after each cell ends:

    - a run directory in OUT made with other arguments than the cell resolves today (one the grid runner
      finished, or an unfinished one it would resume) is moved aside (NAME.stale-TIME) with one line naming
      the field, never composed nor resumed;
    - with `records_dir`: a record that matches a cell counts as finished: it is copied into OUT/NAME (an
      unfinished directory moved aside), so the grid runs only what no record holds; a stale record is named
      with its field and never composed; one that cannot be read is named too; the cell then runs again;
    - a finished run without a matching record leaves its record (a stale one is moved aside first).

    Returns {"matched", "stale", "unreadable", "missing", "written"}: lists of cell names."""
    from .local import is_finished

    seen = {k: [] for k in ("matched", "stale", "unreadable", "missing", "written")}
    for c in cells:
        d = os.path.join(out, c.name)
        expected = resolved(c, threads, extra)
        # a run the grid runner finished (provenance.json), or one it would resume; a finished directory made
        # by hand, without provenance.json, is taken as it is
        grid_made = os.path.isfile(os.path.join(d, "provenance.json")) or not is_finished(d, c.epochs)
        if grid_made and os.path.isfile(os.path.join(d, "args.json")):
            diff = differences(expected, d)
            if diff:
                moved = f"{d}.stale-{int(time.time())}"
                os.replace(d, moved)
                print(f"{d}: made with other arguments ({'; '.join(diff)}); moved aside to "
                      f"{os.path.basename(moved)}, the cell runs again", flush=True)
        if records_dir is None:
            continue
        rec = os.path.join(records_dir, c.name)
        state, diff = "missing", []
        if os.path.exists(rec):
            if not readable(rec):
                state = "unreadable"
            else:
                diff = differences(expected, rec)
                if not is_finished(rec, c.epochs):
                    diff = [f"epochs is {metrics.metrics_epoch(rec)} in the record, {c.epochs} now", *diff]
                state = "stale" if diff else "matched"
        seen[state].append(c.name)
        if state == "stale" and not quiet:
            print(f"{rec}: stale record ({'; '.join(diff)}); not composed, the cell runs again", flush=True)
        if state == "unreadable" and not quiet:
            print(f"{rec}: the record cannot be read (its metrics.json, eval_samples.npz or args.json); the cell "
                  "runs again", flush=True)
        if state == "matched" and not is_finished(d, c.epochs):
            if os.path.exists(d):
                os.replace(d, f"{d}.interrupted-{int(time.time())}")
            shutil.copytree(rec, d)
        elif state != "matched" and is_finished(d, c.epochs):
            if os.path.exists(rec):
                os.replace(rec, f"{rec}.{state}-{int(time.time())}")
            write_record(d, rec, {"script": c.script, "args": c.args, "epochs": c.epochs, "extra": list(extra)})
            seen["written"].append(c.name)
    return seen


def readable(rec: str) -> bool:
    """Whether a record's files can be read: metrics.json, args.json, and eval_samples.npz where it has one."""
    if metrics.load_metrics(rec) is None or metrics.load_json(os.path.join(rec, "args.json")) is None:
        return False
    return not os.path.exists(os.path.join(rec, "eval_samples.npz")) or metrics.load_run(rec) is not None


def summary(records_dir: str, seen: dict, cells) -> str:
    """The one line a grid prints of its records: how many matched, and what it did with the rest."""
    parts = [f"{len(seen['matched'])} of {len(cells)} cells match a record (finished)"]
    if seen["stale"]:
        parts.append(f"{len(seen['stale'])} stale (not composed; they run again)")
    if seen["unreadable"]:
        parts.append(f"{len(seen['unreadable'])} unreadable (they run again)")
    if seen["missing"]:
        parts.append(f"{len(seen['missing'])} without a record")
    return f"records {records_dir}: " + ", ".join(parts)
