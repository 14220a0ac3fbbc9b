"""Bring records written before provenance.json up to date, and say which still match their grid.

  python -m grids.migrate records            # every record under records/ (DIR/GRID/NAME or DIR/NAME)
  python -m grids.migrate records --check    # only report: change nothing

For each record (a folder with metrics.json and command.json) it recomputes what it can:
- args.json: the run directory and input paths made relative to the record (absolute paths of the machine
  that made it are dropped: a run directory under .../runs/... becomes the repo's runs/...); arguments the
  script added since, filled from its OLDER_ARGS (what a run from before the flag was trained with; also in
  a record that has a provenance.json);
- provenance.json: the sha256 of each input file, when the file has one version in the repository's history,
  committed before the record was added (the file the run read); the CPU kind and torch of machine.json
  (which it replaces); the date the run finished;
and marks what it cannot: an input whose content is not certain (sha256 null, named in "unverified"), the
code version (commit null; "record_added_in" is the commit that added the record), a CPU kind filled in
later than the run ("recorded": false). Then it resolves the record's command.json as the grid would today
and reports the record matched or stale, with the field that differs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import sys
from collections import Counter

import metrics

from . import records
from .cells import REPO, Cell


def git(*args) -> str:
    proc = subprocess.run(["git", "-C", REPO, *args], capture_output=True, text=True)
    return proc.stdout.strip() if proc.returncode == 0 else ""


def added(path: str):
    """(commit, unix time) of the commit that added `path` (relative to the repo), or (None, None)."""
    lines = git("log", "--diff-filter=A", "--format=%H %ct", "--", path).splitlines()
    if not lines:
        return None, None
    commit, t = lines[-1].split()
    return commit, int(t)


def versions(path: str) -> list[int]:
    """Commit times of every version of `path` in the repository's history."""
    return [int(t) for t in git("log", "--format=%ct", "--", path).split()]


def relocate(path: str):
    """An absolute path of the machine that made a record, as a path in this repo when it lay in the repo's
    runs/ or checkpoints/ (the part from there on), else None."""
    parts = path.split(os.sep)
    for top in ("checkpoints", "runs"):
        if top in parts:
            return os.path.join(REPO, *parts[parts.index(top):])
    return None


def find(dirs) -> list[str]:
    out = []
    for top in dirs:
        for root, subdirs, files in os.walk(top):
            if "metrics.json" in files and "command.json" in files:
                out.append(root)
                subdirs[:] = []
            subdirs.sort()
    return sorted(out)


def migrate(rec: str, change: bool, done: Counter, marked: Counter) -> list[str]:
    """Migrate one record; the fields that still differ from today's resolution of its command.json."""
    args = metrics.load_json(os.path.join(rec, "args.json"))
    command = metrics.load_json(os.path.join(rec, "command.json"))
    if not isinstance(args, dict) or not isinstance(command, dict):
        marked["unreadable args.json or command.json"] += 1
        return ["its args.json or command.json cannot be read"]
    prov = metrics.load_json(os.path.join(rec, "provenance.json"))
    rel = os.path.relpath(os.path.abspath(rec), REPO)
    commit, t_added = added(os.path.join(rel, "metrics.json"))
    script = command["script"]
    write_back = prov is None
    older = getattr(records._script(script), "OLDER_ARGS", {})
    filled = [k for k in older if k not in args]
    for k in filled:  # an argument added after the run: the value the code of the run had, in effect
        args[k] = older[k]
        done[f"{k} filled from {script}'s OLDER_ARGS"] += 1
    if write_back:
        run_dir = args.get("run_dir") or ""
        if os.path.isabs(run_dir):
            here = relocate(run_dir)
            args["run_dir"] = os.path.relpath(here, os.path.abspath(rec)) if here else None
            if here:
                done["run_dir made relative to the record"] += 1
            else:
                marked["run_dir outside the repository: dropped"] += 1
        inputs, unverified = {}, []
        for k in records.INPUTS:
            path = args.get(k)
            if not path:
                continue
            full = (relocate(path) or path) if os.path.isabs(path) else os.path.join(REPO, path)
            inside = not os.path.relpath(full, REPO).startswith("..")
            history = versions(os.path.relpath(full, REPO)) if inside else []
            certain = os.path.isfile(full) and len(history) == 1 and t_added is not None and history[0] <= t_added
            inputs[k] = {"path": os.path.relpath(full, os.path.abspath(rec)),
                         "sha256": records.sha256(full) if certain else None}
            args[k] = inputs[k]["path"]
            if certain:
                done[f"{k} sha256 from its one version, committed before the record"] += 1
            else:
                unverified.append(f"inputs.{k}")
                marked[f"{k} content not certain"] += 1
        old = metrics.load_json(os.path.join(rec, "machine.json")) or {}
        machine = {"cpu_capability": old.get("cpu_capability"), "torch": old.get("torch"),
                   "recorded": "note" not in old and "cpu_capability" in old}
        if not machine["recorded"]:
            marked["CPU kind filled in later or missing"] += 1
        else:
            done["CPU kind and torch from machine.json"] += 1
        marked["code version not recorded"] += 1
        prov = {"script": script, "inputs": inputs,
                "code": {"commit": None, "modified": None, "record_added_in": commit},
                "machine": machine, "finished": old.get("finished"),
                **({"unverified": unverified} if unverified else {})}
        if change:
            records.write_json(os.path.join(rec, "args.json"), args)
            records.write_json(os.path.join(rec, "provenance.json"), prov)
            if os.path.exists(os.path.join(rec, "machine.json")):
                os.remove(os.path.join(rec, "machine.json"))
    else:
        done["already migrated"] += 1
        if filled and change:
            records.write_json(os.path.join(rec, "args.json"), args)
    cell = Cell(os.path.basename(rec), script, command["args"], command["epochs"])
    try:
        expected = records.resolved(cell, args.get("threads", 1), command.get("extra", []))
    except ValueError as e:
        return [f"its command no longer resolves: {e}"]
    if change or not (write_back or filled):
        return records.differences(expected, rec)
    with tempfile.TemporaryDirectory() as tmp:  # --check: what the record would say once migrated
        copy = os.path.join(tmp, "record")
        shutil.copytree(rec, copy)
        records.write_json(os.path.join(copy, "args.json"), args)
        records.write_json(os.path.join(copy, "provenance.json"), prov)
        return records.differences(expected, copy)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="+", help="folders holding records")
    p.add_argument("--check", action="store_true", help="report only; change nothing")
    a = p.parse_args(argv)
    missing = [d for d in a.dirs if not os.path.isdir(d)]
    if missing:
        print(f"grids.migrate: error: no folder {', '.join(missing)}", file=sys.stderr)
        sys.exit(2)
    done, marked, stale = Counter(), Counter(), {}
    found = find(a.dirs)
    for rec in found:
        diff = migrate(rec, not a.check, done, marked)
        if diff:
            stale[rec] = diff
    for rec, diff in stale.items():
        print(f"stale: {rec}: {'; '.join(diff)}")
    print(f"{len(found)} records: {len(found) - len(stale)} match their grid's cell as resolved today, "
          f"{len(stale)} stale")
    for what, n in sorted(done.items()):
        print(f"  recomputed: {what}: {n}")
    for what, n in sorted(marked.items()):
        print(f"  marked: {what}: {n}")
    return found, stale


if __name__ == "__main__":
    main()
