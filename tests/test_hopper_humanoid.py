"""Hopper (500-step episodes) and Humanoid (1000 steps, ends when the torso falls out of z in
[1, 2]) end to end on a tiny budget: the linearizer, then IBOL and the baselines on it."""

import json

import pytest
import torch

from conftest import TINY_LIN, run

SKILLS_TINY = ["--epochs", "1", "--num-trajectories", "2", "--eval-trajectories", "4", "--threads", "1",
               "--workers", "1"]
SAC_TINY = ["--grad-steps", "3", "--batch-size", "32"]


SCRIPTS = {"ibol.py": ["--num-u-samples", "4", "--num-z-samples", "2"], "baselines/diayn.py": SAC_TINY,
           "baselines/valor.py": [], "baselines/dads.py": SAC_TINY}


# Humanoid's episodes end (the masks of every script); Hopper's run 500 steps with a 1-d location, which the
# metrics (shared by every script) see through IBOL and VALOR (whose decoder reads the whole 50-macro-step
# trajectory). DIAYN and DADS on Hopper take no path of their own beyond those, so they run on Humanoid only.
# One test per (env, script), so that the two test processes share them; each process trains an env's tiny
# linearizer once (module scope).
CASES = [("Hopper", "ibol.py"), ("Hopper", "baselines/valor.py"), *(("Humanoid", s) for s in SCRIPTS)]


@pytest.fixture(scope="module")
def linearizer(tmp_path_factory):
    made = {}

    def get(env):
        if env not in made:
            d = tmp_path_factory.mktemp(f"lin_{env}")
            run("linearizer_sac.py", "--env", env, *TINY_LIN, "--run-dir", "lin", cwd=d)
            m = json.loads((d / "lin" / "metrics.json").read_text())
            assert m["coverage"] >= 1 and m["coverage_random"] >= 1
            made[env] = d / "lin" / "linearizer.pt2"
        return made[env]
    return get


@pytest.mark.parametrize("env, script", CASES, ids=[f"{e}-{s.split('/')[-1][:-3]}" for e, s in CASES])
def test_every_script_runs_on_the_env(tmp_path, linearizer, env, script):
    lin = linearizer(env)
    name = script.split("/")[-1][:-3]
    run(script, "--env", env, "--linearizer", lin, *SKILLS_TINY, *SCRIPTS[script], "--run-dir", name, cwd=tmp_path)
    metrics = json.loads((tmp_path / name / "metrics.json").read_text())
    assert metrics["env"] == env and metrics["paper"]["n"] == 4, script
    ckpt = torch.load(tmp_path / name / "checkpoint.pt", weights_only=True)
    assert ckpt["epoch"] == 1 and ckpt["args"]["linearizer"] == str(lin), script
    assert (tmp_path / name / "skill_policy.pt2").exists(), script
