"""Issue 14: Hopper (500-step episodes) and Humanoid (1000 steps, ends when the torso falls out of z in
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
# trajectory). DIAYN and DADS on Hopper take no path of their own beyond those: with them, this was the suite's
# slowest test (688 s on a loaded machine; each script's run spends a minute or more on startup, 500-step
# rollouts and the export), so they run on Humanoid only.
@pytest.mark.parametrize("env, scripts", [("Hopper", ["ibol.py", "baselines/valor.py"]), ("Humanoid", list(SCRIPTS))])
def test_every_script_runs_on_the_env(tmp_path, env, scripts):
    run("linearizer_sac.py", "--env", env, *TINY_LIN, "--run-dir", "lin", cwd=tmp_path)
    lin = tmp_path / "lin" / "linearizer.pt2"
    m = json.loads((tmp_path / "lin" / "metrics.json").read_text())
    assert m["coverage"] >= 1 and m["coverage_random"] >= 1
    for script, extra in ((s, SCRIPTS[s]) for s in scripts):
        name = script.split("/")[-1][:-3]
        run(script, "--env", env, "--linearizer", lin, *SKILLS_TINY, *extra, "--run-dir", name, cwd=tmp_path)
        metrics = json.loads((tmp_path / name / "metrics.json").read_text())
        assert metrics["env"] == env and metrics["paper"]["n"] == 4, script
        ckpt = torch.load(tmp_path / name / "checkpoint.pt", weights_only=True)
        assert ckpt["epoch"] == 1 and ckpt["args"]["linearizer"] == str(lin), script
        assert (tmp_path / name / "skill_policy.pt2").exists(), script
