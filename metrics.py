"""The shared metrics module: the information-theoretic skill metrics of IBOL appendix E, F and I.6.

Given N skills z (N, d) drawn from the prior and the final locations s = S_T^loc (N, d_s) they reach:
- every scalar variable is quantized into B equal bins over a range (appendix I.6: B = 32, the range of
  the values pooled over all runs compared); values outside the range fall into the end bins;
- I(Z; S) is the plug-in (maximum-likelihood) mutual information in nats, Z quantized jointly;
- SEPIN_i = I(S; Z_i | Z_{!=i}) = I(S; Z) - I(S; Z_{!=i}) (chain rule), SEPIN@k = mean of the top k
  (appendix E eq. 5), WSEPIN = sum_i rho_i SEPIN_i with rho_i = I(S; Z_i) / sum_j I(S; Z_j) (eq. 6).
  When sum_j I(S; Z_j) = 0 (S constant, or every Z_i alone independent of S) WSEPIN is undefined: NaN.
- state coverage: occupied cells of a 32 x 32 grid (32 bins in 1-d).

Beyond the paper, because the plug-in estimate is strongly biased at the paper's settings (N = 2000,
B = 32, 2-d Z and S: independent data score about 4 nats, S = Z about 5.7):
- a permutation baseline (chance level): the same metric with z shuffled against s, averaged over a few
  seeded shuffles, reported beside every MI figure;
- a low-bias figure: B = 8 on N = 20000 samples over FIXED ranges (for PointEnv's location the reachable
  square, for z [-3, 3] per dim). Min-max ranges are blind to scale: an untrained policy whose endpoints
  span a centimetre would score like one spanning the plane.

`evaluate_skills` is the evaluation every skill-discovery script runs (ibol.py and baselines/*.py), so
their run directories are comparable: eval_samples.npz, metrics.json, traces.png.

CLI: `python metrics.py RUN_DIR [RUN_DIR ...]` pools the runs' `eval_samples.npz`, prints one row per run
and writes the metrics-against-bin-count figure of appendix F.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys

import numpy as np

PAPER_BINS = 32  # appendix I.6
LOW_BIAS_BINS = 8
Z_FIXED_RANGE = (-3.0, 3.0)  # fixed per-dim range of z ~ N(0, I) for the low-bias figure
SWEEP_BINS = (4, 8, 16, 24, 32, 48, 64)  # appendix F: the metrics against the bin count


# ----------------------------------------------------------------------------------------------------
# quantization and plug-in estimators
def minmax_range(*arrays: np.ndarray) -> list[tuple[float, float]]:
    """Per-dim (min, max) pooled over all arrays (each (N_k, d)): the appendix I.6 range."""
    x = np.concatenate([np.asarray(a, dtype=np.float64).reshape(len(a), -1) for a in arrays])
    return [(float(lo), float(hi)) for lo, hi in zip(x.min(0), x.max(0))]


def quantize(x: np.ndarray, ranges, bins: int) -> np.ndarray:
    """(N, d) values -> (N, d) bin indices in 0..bins-1, `bins` equal bins over each dim's (lo, hi).

    Values outside [lo, hi] go to the end bins (clipped); hi itself lands in the last bin; a
    zero-width range puts everything in bin 0.
    """
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    if len(ranges) != x.shape[1]:
        raise ValueError(f"{len(ranges)} ranges for {x.shape[1]} dims")
    q = np.zeros(x.shape, dtype=np.int64)
    for i, (lo, hi) in enumerate(ranges):
        if hi > lo:
            edges = np.linspace(lo, hi, bins + 1)
            q[:, i] = np.digitize(x[:, i], edges[1:-1])
    return q


def joint_symbol(q: np.ndarray, bins: int) -> np.ndarray:
    """(N, d) bin indices -> (N,) one symbol per row (d = 0 gives a constant)."""
    if q.shape[1] == 0:
        return np.zeros(len(q), dtype=np.int64)
    return np.ravel_multi_index(tuple(q.T), (bins,) * q.shape[1])


def entropy(symbols: np.ndarray) -> float:
    """Plug-in entropy in nats of a discrete sample (N,): H = -sum_k p_k log p_k over the counts' frequencies.

    Bit for bit scipy.stats.entropy of the counts (tests/test_metrics.py) without importing scipy.stats (2.8 s
    of metrics.py's 3.3 s import beside two runs, benchmarks/startup.py): the same division and pairwise sum,
    and the C library's log (math.log, as scipy.special.entr uses), not np.log (its SIMD loop can differ)."""
    p = np.unique(symbols, return_counts=True)[1] / len(symbols)
    return float(np.sum(-(p * np.array([math.log(x) for x in p.tolist()]))))


def mutual_info(a: np.ndarray, b: np.ndarray) -> float:
    """Plug-in I(A; B) = H(A) + H(B) - H(A, B) in nats, for two (N,) symbol arrays (clipped at 0)."""
    ab = np.asarray(a, np.int64) * (int(np.max(b)) + 1) + np.asarray(b, np.int64)  # joint symbol
    return max(entropy(a) + entropy(b) - entropy(ab), 0.0)


# ----------------------------------------------------------------------------------------------------
# the metrics of appendix E
def skill_metrics(z: np.ndarray, s: np.ndarray, z_range, s_range, bins: int = PAPER_BINS) -> dict:
    """I(Z; S), I(S; Z_i), SEPIN_i, SEPIN@k (k = 1..d) and WSEPIN on one binning. All in nats."""
    qz, qs = quantize(z, z_range, bins), quantize(s, s_range, bins)
    d = qz.shape[1]
    s_sym = joint_symbol(qs, bins)
    mi = mutual_info(s_sym, joint_symbol(qz, bins))
    mi_dim = [mutual_info(s_sym, qz[:, i]) for i in range(d)]
    # SEPIN_i = I(S; Z) - I(S; Z_{!=i}) (chain rule), >= 0 up to round-off
    sepin = [max(mi - mutual_info(s_sym, joint_symbol(np.delete(qz, i, axis=1), bins)), 0.0)
             for i in range(d)]
    top = sorted(sepin, reverse=True)
    out = {"mi": mi, "mi_per_dim": mi_dim, "sepin": sepin}
    for k in range(1, d + 1):
        out[f"sepin@{k}"] = float(np.mean(top[:k]))  # appendix E eq. (5)
    total = sum(mi_dim)
    out["wsepin"] = sum(m / total * v for m, v in zip(mi_dim, sepin)) if total > 0 else math.nan  # eq. (6)
    return out


def permutation_baseline(z, s, z_range, s_range, bins: int = PAPER_BINS, n_shuffles: int = 5,
                         seed: int = 0) -> dict:
    """Chance level: `skill_metrics` with z shuffled against s, averaged over seeded shuffles."""
    rng = np.random.default_rng(seed)
    runs = [skill_metrics(z[rng.permutation(len(z))], s, z_range, s_range, bins) for _ in range(n_shuffles)]
    return {k: float(np.mean([r[k] for r in runs])) for k, v in runs[0].items() if not isinstance(v, list)}


def evaluate(z, s, z_range, s_range, bins: int, seed: int = 0) -> dict:
    """The metrics with their chance level, plus the estimator's settings, ready for metrics.json."""
    out = skill_metrics(z, s, z_range, s_range, bins)
    out["chance"] = permutation_baseline(z, s, z_range, s_range, bins, seed=seed)
    out.update(n=len(z), bins=bins, z_range=[[float(v) for v in r] for r in z_range],  # JSON even from float32 records
               s_range=[[float(v) for v in r] for r in s_range])
    return out


def coverage(xy: np.ndarray, ranges, bins: int = 32) -> int:
    """Occupied cells of a bins^d grid (d = 1 or 2) over `ranges`; points outside are not counted."""
    xy = np.asarray(xy, dtype=np.float64).reshape(len(xy), -1)
    hist, _ = np.histogramdd(xy, bins=bins, range=[tuple(r) for r in ranges])
    return int(np.count_nonzero(hist))


def visited_cells(paths: np.ndarray, size: float = 1.0) -> int:
    """Distinct size x size cells (1-d: intervals) that paths (M, steps, d) visit at any step: the state
    coverage count of later skill-discovery papers (LSD, CSD, METRA: 1 m x 1 m cells)."""
    cells = np.floor(np.asarray(paths, dtype=np.float64).reshape(-1, paths.shape[-1]) / size).astype(np.int64)
    return len(np.unique(cells, axis=0))


def evaluate_run(samples: dict, paper_ranges=None, seed: int = 0) -> dict:
    """Paper-protocol (B = 32, min-max or given ranges) and low-bias (B = 8, fixed ranges) metrics.

    `samples` holds z, s (the paper's N = 2000) and z_low, s_low, s_low_range (the low-bias sample).
    """
    z, s = samples["z"], samples["s"]
    if paper_ranges is None:
        paper_ranges = (minmax_range(z), minmax_range(s))
    low_z_range = [Z_FIXED_RANGE] * z.shape[1]
    return {
        "paper": evaluate(z, s, paper_ranges[0], paper_ranges[1], PAPER_BINS, seed),
        "low_bias": evaluate(samples["z_low"], samples["s_low"], low_z_range,
                             [tuple(r) for r in samples["s_low_range"]], LOW_BIAS_BINS, seed),
    }


# ----------------------------------------------------------------------------------------------------
# the evaluation protocol every skill-discovery script shares (ibol.py, baselines/*.py)
EVAL_N_LOW_BIAS = 20000  # the low-bias figure's sample


def fixed_eval_skills() -> np.ndarray:
    """The 49 skills drawn in every traces figure: the origin and 8 directions x radii 0.5..3 ([code])."""
    angles = np.arange(8) * np.pi / 4
    z = [(r * np.cos(a), r * np.sin(a)) for r in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0) for a in angles]
    return np.array([(0.0, 0.0)] + z, dtype=np.float32)


def skill_colors(z: np.ndarray) -> np.ndarray:
    """Colour of a 2-d skill: hue from its angle, saturation from its radius (as in the paper's figures)."""
    from matplotlib.colors import hsv_to_rgb

    hue = (np.arctan2(z[:, 1], z[:, 0]) / (2 * np.pi)) % 1.0
    sat = 0.15 + 0.85 * np.clip(np.linalg.norm(z[:, :2], axis=1) / 3.0, 0, 1)
    return hsv_to_rgb(np.stack([hue, sat, np.full_like(hue, 0.85)], 1))


def load_json(path: str):
    """A JSON file's content, or None (no file, or an unreadable one)."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def load_metrics(run_dir: str):
    """A finished run's metrics.json, or None."""
    return load_json(os.path.join(run_dir, "metrics.json"))


def load_run(run_dir: str):
    """(eval samples, metrics) of a finished run (or of its record), or None."""
    try:
        with np.load(os.path.join(run_dir, "eval_samples.npz")) as f:
            samples = {k: f[k] for k in f.files}
    except (OSError, ValueError):
        return None
    m = load_metrics(run_dir)
    return None if m is None else (samples, m)


def load_curve(run_dir: str) -> list[dict]:
    """The evaluations of a run (curve.jsonl, one line per evaluation), in epoch order."""
    try:
        with open(os.path.join(run_dir, "curve.jsonl")) as f:
            points = [json.loads(line) for line in f if line.strip()]
    except (OSError, ValueError):
        return []
    last = {p["epoch"]: p for p in points}  # a resumed run may repeat an epoch: keep its last evaluation
    return [last[e] for e in sorted(last)]


def metrics_epoch(run_dir: str):
    """The epoch of the run's last metrics.json, or None (no file yet, or an unreadable one)."""
    m = load_metrics(run_dir)
    return m.get("epoch") if isinstance(m, dict) else None


def evaluate_skills(rollout, draw_z, loc_range, n: int, seed: int, run_dir: str, title: str, **info) -> dict:
    """Evaluate a skill policy the same way for every method: appendix I.6's metrics on n skills z from
    the prior, the low-bias figure on EVAL_N_LOW_BIAS more, and the traces figure of the fixed skills.

    rollout(z (M, d), rng, chunk) -> location paths (M, 1 + T * l, loc) of every inner step, or (paths,
    external returns (M,)): the returns of the n prior skills go into eval_samples.npz (external_return)
    and their mean, std and 5-95 % range into metrics.json (appendix G), with visited_cells_1m, the 1 x 1
    cells (metres on MuJoCo) the n rollouts visit at any inner step; draw_z(n) ->
    (n, d) prior samples (the caller seeds it); loc_range: the env's fixed location range, or None (MuJoCo:
    no range is known, the low-bias figure then uses the same n samples over their min-max range). Writes
    eval_samples.npz, metrics.json and traces.png to run_dir; `info` goes into metrics.json. Each call also
    appends one line to curve.jsonl (the learning curve: epoch, env_steps and train_seconds from `info`,
    with the headline figures and their chance levels), so every evaluation of a run is kept; train_seconds
    goes there only, so that metrics.json is the same for the same seed.
    """
    train_seconds = info.pop("train_seconds", None)  # wall-clock: the curve only, metrics.json stays reproducible
    fixed = loc_range is not None
    # PointEnv resets from this generator; the linearized envs are seeded by their batch (rng None)
    rng, chunk = (np.random.default_rng(seed + 10_000), 100_000) if fixed else (None, 256)
    out, cells = {}, None
    for key, m in (("", n), ("_low", EVAL_N_LOW_BIAS if fixed else 0)):
        z = draw_z(m)
        if m:
            out["z" + key] = z
            paths, returns = _paths_and_returns(rollout(z, rng, chunk))
            out["s" + key] = paths[:, -1]
            if key == "":
                cells = visited_cells(paths)
            if key == "" and returns is not None:  # appendix G: the external return of each prior skill
                out["external_return"] = returns
    if not fixed:
        out["z_low"], out["s_low"] = out["z"], out["s"]
    out["s_low_range"] = np.array(loc_range if fixed else minmax_range(out["s"]), dtype=np.float64)
    z_fixed = fixed_eval_skills()
    traces = _paths_and_returns(rollout(z_fixed, rng, chunk))[0]
    np.savez(os.path.join(run_dir, "eval_samples.npz"), **out, z_fixed=z_fixed, traces=traces)

    result = evaluate_run(out, seed=seed)
    result.update(info, low_bias_ranges="fixed" if fixed else "min-max of S_T",
                  coverage=coverage(out["s"], [tuple(r) for r in out["s_low_range"]]), coverage_bins=32,
                  visited_cells_1m=cells)
    if "external_return" in out:
        r = out["external_return"]
        result["external_return"] = {"mean": float(r.mean()), "std": float(r.std()), "p5": float(np.percentile(r, 5)),
                                     "p95": float(np.percentile(r, 95)), "n": len(r), "reward": EXTERNAL_REWARD}
    with open(os.path.join(run_dir, "metrics.json"), "w") as f:
        json.dump(result, f, indent=1)
    p, lb = result["paper"], result["low_bias"]
    point = {"epoch": info.get("epoch"), "env_steps": info.get("env_steps"), "train_seconds": train_seconds}
    point.update(low_bias_mi=lb["mi"], low_bias_chance=lb["chance"]["mi"], mi=p["mi"], chance=p["chance"]["mi"],
                 sepin1=p["sepin@1"], sepin1_chance=p["chance"]["sepin@1"], wsepin=p["wsepin"],
                 wsepin_chance=p["chance"]["wsepin"], coverage=result["coverage"], visited_cells_1m=cells,
                 external_return=result["external_return"]["mean"] if "external_return" in result else None)
    with open(os.path.join(run_dir, "curve.jsonl"), "a") as f:
        f.write(json.dumps(point) + "\n")
    plot_traces(traces, z_fixed, out["s"], out["z"], loc_range, result, os.path.join(run_dir, "traces.png"), title)
    return result


def log_result(writer, result: dict, epoch: int):
    """The headline figures of an `evaluate_skills` result as TensorBoard scalars under metrics/."""
    p = result["paper"]
    for k, v in (("I_Z_S", p["mi"]), ("I_Z_S_chance", p["chance"]["mi"]), ("SEPIN@1", p["sepin@1"]),
                 ("WSEPIN", p["wsepin"]), ("I_Z_S_low_bias", result["low_bias"]["mi"])):
        writer.add_scalar(f"metrics/{k}", v, epoch)


def summary(result: dict) -> str:
    """The one line a script prints at its end: every figure with its chance level, bin count and N."""
    p, lb = result["paper"], result["low_bias"]
    return (f"epoch {result['epoch']}  I(Z;S_T) {p['mi']:.3f} (chance {p['chance']['mi']:.3f}, B={PAPER_BINS}, "
            f"N={p['n']})  SEPIN@1 {p['sepin@1']:.3f}  WSEPIN {p['wsepin']:.3f}  low-bias I {lb['mi']:.3f} "
            f"(chance {lb['chance']['mi']:.3f}, B={LOW_BIAS_BINS}, N={lb['n']})")


EXTERNAL_REWARD = ("the env's own reward summed over every inner step of the episode: gymnasium's v5 reward "
                   "with pointenv.MUJOCO's settings (PointEnv: always 0)")


def _paths_and_returns(rolled):
    """A rollout gives the paths, or (paths, external returns)."""
    return rolled if isinstance(rolled, tuple) else (rolled, None)


def draw_traces(ax, traces, z_fixed, lw: float = 1.2, ms: float = 3) -> bool:
    """The location paths (M, steps, loc) of the fixed skills on ax, coloured by z, each ending in a dot:
    x-y paths, or x against the step for 1-d locations (HalfCheetah, Hopper). Returns whether they are 2-d."""
    two_d = traces.shape[-1] == 2
    for tr, c in zip(traces, skill_colors(z_fixed)):
        xs, ys = (tr[:, 0], tr[:, 1]) if two_d else (np.arange(len(tr)), tr[:, 0])
        ax.plot(xs, ys, color=c, lw=lw)
        ax.plot(xs[-1], ys[-1], "o", color=c, ms=ms)
    return two_d


def plot_traces(traces, z_fixed, finals, z_finals, loc_range, result, path, title):
    """Left: the traces of the fixed skills; right: S_T of the prior samples, coloured by z."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 5.4), layout="constrained")  # room for both titles
    two_d = draw_traces(axes[0], traces, z_fixed)
    axes[0].set_title(f"{'x-y' if two_d else 'x'} traces of 49 fixed skills z (colour: angle and radius of z)",
                      fontsize=9)
    if two_d:
        axes[1].scatter(finals[:, 0], finals[:, 1], c=skill_colors(z_finals), s=3)
    else:
        axes[1].scatter(z_finals[:, 0], finals[:, 0], c=skill_colors(z_finals), s=3)
        axes[1].set(xlabel="z_1", ylabel="x_T")
    p, lb = result["paper"], result["low_bias"]
    axes[1].set_title(f"S_T of {len(finals)} z ~ N(0, I): I(Z;S) {p['mi']:.2f} (chance {p['chance']['mi']:.2f}, "
                      f"B=32)\nlow-bias I {lb['mi']:.2f} (chance {lb['chance']['mi']:.2f}, B=8, N={lb['n']})",
                      fontsize=9)
    for ax in axes:
        if loc_range is not None:  # PointEnv: the reachable square, the same for every run
            ax.set_xlim(*loc_range[0])
            ax.set_ylim(*loc_range[1])
        if two_d:
            ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------------
# CLI: compare runs
def _load_samples(run_dir: str) -> dict:
    """The samples the CLI pools. A record (grids/records.py) keeps no low-bias samples: without fixed ranges
    (MuJoCo) they are the prior samples themselves, and a PointEnv record cannot give them."""
    path = os.path.join(run_dir, "eval_samples.npz")
    try:
        with np.load(path) as f:
            out = {k: f[k] for k in ("z", "s", "s_low_range")}
            if "z_low" in f.files:
                return {**out, "z_low": f["z_low"], "s_low": f["s_low"]}
    except (OSError, KeyError, ValueError) as e:
        raise SystemExit(f"metrics.py: error: cannot read {path}: {e}") from None
    if (load_metrics(run_dir) or {}).get("low_bias_ranges") == "fixed":
        raise SystemExit(f"metrics.py: error: {run_dir} is a record of a run with fixed ranges (PointEnv): its "
                         "low-bias samples are only in the run directory")
    return {**out, "z_low": out["z"], "s_low": out["s"]}


def method_and_seed(name: str) -> tuple[str, int | None]:
    """A run directory's name split into its method and seed, as ablation.py names runs: 'ant_ibol_s2' ->
    ('ant_ibol', 2). A name without the _sN suffix is a method of its own, with no seed."""
    m = re.fullmatch(r"(.+)_s(\d+)", name)
    return (m.group(1), int(m.group(2))) if m else (name, None)


SEED_STYLES = ("-", "--", "-.", (0, (5, 1, 1, 1, 1, 1)))  # seed 1, 2, 3, 4 of every method
SEED_MARKERS = "os^D"


def run_styles(names) -> list[tuple[str, object, str]]:
    """(colour, line style, marker) of each run in a figure that mixes methods and seeds: the colour is the
    method's, as in the paper's figures, the line style and marker the seed's (the k-th seed of the figure)."""
    methods = list(dict.fromkeys(method_and_seed(n)[0] for n in names))
    seeds = sorted({s for s in (method_and_seed(n)[1] for n in names) if s is not None})
    styles = []
    for n in names:
        method, seed = method_and_seed(n)
        k = seeds.index(seed) if seed is not None else 0
        styles.append((f"C{methods.index(method) % 10}", SEED_STYLES[k % len(SEED_STYLES)], SEED_MARKERS[k % 4]))
    return styles


def _plot_bin_sweep(names, samples, ranges, path):
    """The figure of appendix F; returns (label, colour, line style, marker) of each line of its first panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("mi", "I(Z; S_T)"), ("wsepin", "WSEPIN"), ("sepin@1", "SEPIN@1")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for name, smp, (color, style, marker) in zip(names, samples, run_styles(names)):
        rows = [skill_metrics(smp["z"], smp["s"], ranges[0], ranges[1], b) for b in SWEEP_BINS]
        chance = [permutation_baseline(smp["z"], smp["s"], ranges[0], ranges[1], b) for b in SWEEP_BINS]
        for ax, (k, _) in zip(axes, keys):
            ax.plot(SWEEP_BINS, [r[k] for r in rows], linestyle=style, marker=marker, ms=4, color=color, label=name)
            ax.plot(SWEEP_BINS, [c[k] for c in chance], ":", lw=0.8, color=color)
    for ax, (_, title) in zip(axes, keys):
        ax.set(title=title, xlabel="bins per variable", ylabel="nats")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("metrics against the bin count (appendix F); colour: method, line and marker: seed; dotted: "
                 "permutation chance level", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [(ln.get_label(), ln.get_color(), ln.get_linestyle(), ln.get_marker()) for ln in axes[0].lines]


def main(argv=None):
    p = argparse.ArgumentParser(description="Compare skill-discovery runs with the metrics of appendix E.")
    p.add_argument("run_dirs", nargs="+", help="run directories holding eval_samples.npz")
    p.add_argument("--out", default="metrics_vs_bins.png", help="the bin-count figure (appendix F)")
    p.add_argument("--json", default=None, help="also write the table as JSON here")
    a = p.parse_args(argv)

    samples = [_load_samples(d) for d in a.run_dirs]
    # appendix I.6: one range per variable, pooled over every run compared
    ranges = (minmax_range(*[x["z"] for x in samples]), minmax_range(*[x["s"] for x in samples]))
    names = [os.path.basename(os.path.normpath(d)) for d in a.run_dirs]
    results = {n: evaluate_run(x, ranges) for n, x in zip(names, samples)}

    width = max(len(n) for n in names)
    n_paper, n_low = len(samples[0]["z"]), len(samples[0]["z_low"])
    print(f"paper protocol: B = {PAPER_BINS}, N = {n_paper}, ranges pooled over the {len(names)} runs; "
          f"low-bias: B = {LOW_BIAS_BINS}, N = {n_low}, fixed ranges; nats; chance = z permuted")
    print(f"{'run':<{width}}  I(Z;S)  chance  SEPIN@1  chance  WSEPIN  chance  low-bias I  chance")
    for n, r in results.items():
        pp, lb = r["paper"], r["low_bias"]
        print(f"{n:<{width}}  {pp['mi']:6.3f}  {pp['chance']['mi']:6.3f}  {pp['sepin@1']:7.3f}  "
              f"{pp['chance']['sepin@1']:6.3f}  {pp['wsepin']:6.3f}  {pp['chance']['wsepin']:6.3f}  "
              f"{lb['mi']:10.3f}  {lb['chance']['mi']:6.3f}")
    _plot_bin_sweep(names, samples, ranges, a.out)
    print(f"wrote {a.out}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)
    return results


if __name__ == "__main__":
    sys.exit(main() and 0)
