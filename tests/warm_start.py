"""A warm interpreter for the test suite: it imports the scripts' third-party stack once (torch with the parts
it imports lazily, numpy, sympy, networkx, gymnasium, mujoco, matplotlib, tyro, tensorboard), then forks a
fresh child for every script run it is asked for. Each child is a process of its own, as `python SCRIPT ARGS`
would be: its own cwd, environment, sys.argv, sys.path[0] (the script's folder) and exit status, its stdout
and stderr in files, the script run as `__main__`. It skips only the imports that every `python SCRIPT` pays,
seconds each (tests/conftest.py's `run`; benchmarks/startup.py's tests:FILE items time it).

Nothing of the repo is imported here, so a script copied alone into a folder (tests of copy-alone) still finds
only what lies beside it. No torch op runs before the fork, so each child starts torch's thread pools anew
(the same reason pointenv's forkserver may preload torch).

Protocol, one JSON line each way on stdin/stdout: the request {script, args, cwd, env, stdout, stderr}; the
reply {"pid": P} at the fork, then {"status": S}, S the exit code (negative: killed by signal -S).
"""
import json
import os
import runpy
import sys

import gymnasium  # noqa: F401  (the stack every script imports)
import matplotlib.pyplot  # noqa: F401,E402  (its backend is still chosen at the first figure, as in a script)
import mujoco  # noqa: F401,E402
import networkx  # noqa: F401,E402  (with sympy: what the first torch.export.load imports)
import numpy  # noqa: F401,E402
import sympy  # noqa: F401,E402
import torch  # noqa: F401,E402
import torch._dynamo  # noqa: F401,E402  (torch.optim's optimizers import it at their first construction)
import torch.export  # noqa: F401,E402
import torch.optim  # noqa: F401,E402
import tyro  # noqa: F401,E402
from torch.utils.tensorboard import SummaryWriter  # noqa: F401,E402

requests, replies = sys.stdin, sys.stdout
request = None
while True:
    line = requests.readline()
    if not line:  # the test process is gone
        sys.exit(0)
    request = json.loads(line)
    replies.flush()
    pid = os.fork()
    if pid == 0:
        break
    replies.write(json.dumps({"pid": pid}) + "\n")
    replies.flush()
    _, status = os.waitpid(pid, 0)
    replies.write(json.dumps({"status": os.waitstatus_to_exitcode(status)}) + "\n")
    replies.flush()

# The child: become `python SCRIPT ARGS` run in cwd with env, then run the script at module level, so that its
# SystemExit or uncaught exception ends this process exactly as it would end the interpreter.
fd_in = os.open(os.devnull, os.O_RDONLY)
os.dup2(fd_in, 0)
for fd, path in ((1, request["stdout"]), (2, request["stderr"])):
    out = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(out, fd)
    os.close(out)
os.close(fd_in)
os.chdir(request["cwd"])
os.environ.clear()
os.environ.update(request["env"])
script = request["script"]
sys.argv = [script, *request["args"]]
sys.path[0] = os.path.dirname(os.path.realpath(script))  # as CPython: the folder of a symlinked script's target
del request, requests, replies, line, pid
runpy.run_path(script, run_name="__main__")
