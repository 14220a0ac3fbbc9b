"""--device and --bf16 in every training script (CPU only here): the CPU run is the run without the
flag, bit for bit; a device this machine lacks is one line and exit 2 before any run directory exists; a
--bf16 checkpoint loads and resumes; --resume --device moves a run; bf16 rounds only the matrix products."""

import importlib
import json
import re
import sys

import numpy as np
import pytest
import torch
import tyro

import linearizer_sac as L
import pointenv
import runs
from conftest import REPO, TINY_LIN, run

sys.path.insert(0, str(REPO / "baselines"))  # the baselines as modules, as tests/test_baselines.py imports them

# each skill script on PointEnv at a budget that reaches every optimizer step (2 epochs)
SKILL_TINY = {"ibol.py": ["--num-trajectories", "4", "--num-u-samples", "8", "--num-z-samples", "2"],
              "baselines/diayn.py": ["--num-trajectories", "4", "--grad-steps", "3", "--batch-size", "32"],
              "baselines/valor.py": ["--num-trajectories", "4"],
              "baselines/dads.py": ["--num-trajectories", "4", "--grad-steps", "3", "--batch-size", "32",
                                    "--dynamics-steps", "2", "--num-prior-samples", "7"]}
LACKING = [d for d, ok in (("cuda", torch.cuda.is_available()), ("mps", torch.backends.mps.is_available())) if not ok]


def _same_weights(a, b):
    ma, mb = (torch.load(p, weights_only=True)["model"]["actor"] for p in (a, b))
    return ma.keys() == mb.keys() and all(torch.equal(ma[k], mb[k]) for k in ma)


def test_device_cpu_and_two_workers_are_the_default_run_bit_for_bit(tiny_linearizer, tmp_path):
    run("linearizer_sac.py", "--env", "Ant", *TINY_LIN, "--replay-buffer", "False", "--goal-dims", "all",
        "--device", "cpu", "--workers", "2", "--run-dir", "b", cwd=tmp_path)  # the fixture's flags, 1 worker
    assert (tiny_linearizer / "metrics.json").read_bytes() == (tmp_path / "b" / "metrics.json").read_bytes()
    assert _same_weights(tiny_linearizer / "checkpoint.pt", tmp_path / "b" / "checkpoint.pt")
    assert json.loads((tiny_linearizer / "args.json").read_text())["device"] == "cpu"


@pytest.mark.skipif(not LACKING, reason="this machine has every device")
@pytest.mark.parametrize("flags", [["--device", LACKING[0] if LACKING else "cuda"],
                                   ["--device", "mps", "--bf16"]])
def test_a_device_this_machine_lacks_is_one_line(tmp_path, flags):
    proc = run("linearizer_sac.py", "--env", "Ant", *TINY_LIN, *flags, "--run-dir", "r", cwd=tmp_path, check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and f"--device {flags[1]}" in proc.stderr, proc.stderr
    assert not (tmp_path / "r").exists()


def test_a_bf16_checkpoint_loads_and_resumes_also_on_another_device(tmp_path):
    run("linearizer_sac.py", "--env", "Ant", *TINY_LIN, "--bf16", "--run-dir", "r", cwd=tmp_path)
    path = tmp_path / "r" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["args"]["bf16"] and ckpt["epoch"] == 2
    assert all(v.dtype == torch.float32 for v in ckpt["model"]["actor"].values() if v.is_floating_point())
    pointenv.load_linearizer(str(tmp_path / "r" / "linearizer.pt2"), "Ant")  # the export is a float32 program
    moved = LACKING[0] if LACKING else None
    if moved:  # a run saved on a device this machine lacks: one line, then it resumes here with --device cpu
        ckpt["args"]["device"] = moved
        torch.save(ckpt, path)
        proc = run("linearizer_sac.py", "--resume", path, "--epochs", "3", cwd=tmp_path, check=False)
        assert proc.returncode == 2 and f"--device {moved}" in proc.stderr and "Traceback" not in proc.stderr
    run("linearizer_sac.py", "--resume", path, "--epochs", "3", "--device", "cpu", cwd=tmp_path)
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["epoch"] == 3 and ckpt["args"]["device"] == "cpu" and ckpt["args"]["bf16"]
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["epoch"] == 3


def _module(script: str):
    """The training script as a module (in-process: the tests below skip the interpreter's start-up)."""
    return importlib.import_module(script.removesuffix(".py").split("/")[-1])


def _main(script: str, *args):
    module = _module(script)
    return module.main(tyro.cli(module.Args, args=[str(a) for a in args]))


@pytest.mark.skipif(not LACKING, reason="this machine has every device")
@pytest.mark.parametrize("script", [*SKILL_TINY, "downstream.py"])
def test_every_training_script_refuses_a_lacking_device_in_one_line(tmp_path, capsys, script):
    with pytest.raises(SystemExit) as e:
        _main(script, "--device", LACKING[0], "--run-dir", tmp_path / "r")
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1 and f"--device {LACKING[0]}" in err, err
    assert not (tmp_path / "r").exists()


def _float32_state(state) -> bool:
    return all(v.dtype == torch.float32 and v.device.type == "cpu" for v in state.values() if v.is_floating_point())


@pytest.mark.parametrize("script", SKILL_TINY)
def test_every_skill_script_trains_and_resumes_with_bf16_on_the_cpu(tmp_path, script):
    """--device cpu --bf16 end to end on PointEnv, every optimizer step reached; the checkpoint holds float32
    CPU weights, and --resume continues it with its device and bf16 kept."""
    tiny = ["--env", "PointEnv", "--epochs", "2", "--eval-trajectories", "16", "--threads", "1", *SKILL_TINY[script]]
    _main(script, *tiny, "--device", "cpu", "--bf16", "--run-dir", tmp_path / "r")
    path = tmp_path / "r" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["epoch"] == 2 and ckpt["args"]["bf16"] and ckpt["args"]["device"] == "cpu"
    nets = [v for v in ckpt["model"].values() if isinstance(v, dict)]
    assert nets and all(_float32_state(v) for v in nets)
    opts = [ckpt["optimizer"]] if "state" in ckpt["optimizer"] else list(ckpt["optimizer"].values())
    assert all(o["state"] for o in opts)  # every optimizer stepped
    _main(script, "--resume", path, "--epochs", "3")
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["epoch"] == 3 and ckpt["args"]["bf16"] and ckpt["args"]["device"] == "cpu"
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["epoch"] == 3


def test_downstream_trains_and_resumes_with_bf16_on_the_cpu(tiny_linearizer, tiny_skills, tmp_path):
    tiny = ["--task", "AntGoal", "--skills", tiny_skills, "--linearizer", tiny_linearizer / "linearizer.pt2",
            "--trajectories", "2", "--hidden", "16", "--workers", "1", "--grad-steps", "2", "--minibatch", "4"]
    _main("downstream.py", *tiny, "--epochs", "2", "--device", "cpu", "--bf16", "--run-dir", tmp_path / "r")
    path = tmp_path / "r" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["args"]["bf16"] and all(_float32_state(v) for v in ckpt["model"].values())
    assert {int(st["step"]) for o in ckpt["optimizer"].values() for st in o["state"].values()} == {4}
    _main("downstream.py", "--resume", path, "--epochs", "3")
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["epoch"] == 3 and ckpt["args"]["bf16"]
    assert {int(st["step"]) for o in ckpt["optimizer"].values() for st in o["state"].values()} == {6}


def test_bf16_rounds_only_the_matrix_products():
    """On the same weights and inputs, the bf16 forward differs from float32 by bf16's rounding (a few parts
    in a thousand), and its outputs and log-probabilities are float32 (the tanh correction needs it)."""
    torch.manual_seed(0)
    inputs = L.Inputs(torch.zeros(29), torch.ones(29), (0, 1))
    actor = L.Actor(inputs, 29, 29, 8, 64, -torch.ones(8).numpy(), torch.ones(8).numpy())
    q = L.QNet(inputs, 29, 29, 8, 64)
    obs, goal = torch.randn(256, 29), torch.rand(256, 29) * 2 - 1
    out = {}
    for bf16 in (False, True):
        torch.manual_seed(1)
        with runs.autocast(torch.device("cpu"), bf16):
            a, logp = actor.sample(obs, goal)
            out[bf16] = (a, logp, q(obs, goal, a))
    for x32, x16 in zip(out[False], out[True]):
        assert x16.dtype == torch.float32
        assert 0 < (x16 - x32).abs().max() < 0.02 * x32.abs().max()  # measured: 0.14-0.51 %
    assert (out[True][1] - out[False][1]).abs().max() < 0.05  # log pi: no blow-up of log(1 - a^2) near |a| = 1


def test_the_bf16_benchmark_prints_both_rates(tmp_path):
    out = run("benchmarks/sac_bf16.py", "--hidden", "32", "--batch", "64", "--threads", "1", "--seconds", "0.05",
              "--rounds", "1", cwd=tmp_path).stdout
    rates = [float(r) for r in re.findall(r"^SAC gradient steps/s, .*(?:float32|autocast) *: +([0-9.]+)", out, re.M)]
    assert len(rates) == 2 and all(r > 0 for r in rates), out


def test_workers_sets_the_number_of_processes_that_step_mujoco(workers=3):
    """--workers N of ibol.py, the baselines and downstream.py is the LinearizedBatch's process count: each
    worker steps its share of the envs (1 worker: every other MuJoCo test)."""
    batch = pointenv.LinearizedBatch("Ant", None, seed=0, workers=workers, macro_step=2)
    try:
        assert len(batch._procs) == workers and all(p.is_alive() for p in batch._procs)
        obs = batch.reset(6)
        assert obs.shape == (6, 29) and [len(i) for i in batch._split] == [6 // workers] * workers
        batch.step(np.zeros((6, 29), np.float32))
        assert batch.trace.shape == (6, 2, 2)
    finally:
        batch.close()
    assert not batch._procs


def test_linearizer_rollouts_in_worker_processes_are_the_same_states():
    """linearizer_sac.py --workers N: N processes step the training rollouts' envs and the actions are still
    drawn in the main process, so the states, actions and alive masks equal the in-process rollouts (on
    Humanoid, where the episodes end at different steps)."""
    env = pointenv.make_mujoco("Humanoid")
    dim, act = env.observation_space.shape[0], env.action_space.shape[0]
    torch.manual_seed(0)
    actor = L.Actor(L.Inputs(torch.zeros(dim), torch.ones(dim), (0, 1)), dim, 2, act, 16, env.action_space.low,
                    env.action_space.high)
    env.close()
    goals, seeds, out = torch.rand(5, 2) * 2 - 1, np.arange(5) + 7, {}
    envs = [pointenv.make_mujoco("Humanoid") for _ in range(5)]
    batch = pointenv.LinearizedBatch("Humanoid", None, seed=0, workers=2, macro_step=1)
    try:
        assert len(batch._procs) == 2
        for key, e in (("here", envs), ("workers", batch)):
            torch.manual_seed(1)
            out[key] = L.collect(e, actor, goals, seeds, 80)
    finally:
        batch.close()
        for e in envs:
            e.close()
    alive = out["here"][2]
    assert 0 < alive.sum(1).min() < 80  # some episodes ended (the torso fell)
    assert all(torch.equal(x, y) for x, y in zip(out["here"], out["workers"]))
