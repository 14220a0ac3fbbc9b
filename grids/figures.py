"""The figure composers: each reads the finished cells' metrics.json, curve.jsonl and eval_samples.npz (of a
run directory or of a record copied into it) and writes a figure with its table beside the runs. `compose`
picks a grid's composer by its `figure` (grids/cells.py GRIDS). matplotlib is imported only to compose."""

from __future__ import annotations

import functools
import os

import numpy as np

import metrics

from . import records


def subplots(*grid, figsize, **kwargs):
    """(figure, axes) as pyplot.subplots gives them, on a Figure outside pyplot: no display, nothing to close;
    matplotlib is imported only to compose a figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kwargs)


def save(fig, path: str, dpi: int = 100):
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)


def compose_traces(cells, out: str, title: str, path: str):
    """A grid of x-y traces laid out like the paper's figure: one panel per (row, column)."""
    rows, cols = list(dict.fromkeys(r.row for r in cells)), list(dict.fromkeys(r.col for r in cells))
    fig, axes = subplots(len(rows), len(cols), squeeze=False, figsize=(3 * len(cols), 3 * len(rows)))
    for ax in axes.flat:
        ax.set_axis_off()
    for r in cells:
        ax = axes[rows.index(r.row), cols.index(r.col)]
        ax.set_axis_on()
        loaded = metrics.load_run(os.path.join(out, r.name))
        if loaded is None or "traces" not in loaded[0]:
            ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes)
            ax.set(xticks=[], yticks=[])
            continue
        samples, m = loaded
        two_d = metrics.draw_traces(ax, samples["traces"], samples["z_fixed"], lw=0.9, ms=2)
        if m.get("low_bias_ranges") == "fixed":  # PointEnv: the reachable square, the same in every panel
            lim = samples["s_low_range"]
            ax.set(xlim=tuple(lim[0]), ylim=tuple(lim[1]), xticks=[], yticks=[], aspect="equal")
        elif two_d:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"low-bias I {m['low_bias']['mi']:.2f}", fontsize=8)
    for i, row in enumerate(rows):
        axes[i, 0].set_ylabel(row, fontsize=9)
    for j, col in enumerate(cols):
        axes[0, j].set_title(f"{col}\n{axes[0, j].get_title()}", fontsize=9)
    fig.suptitle(title, fontsize=10)
    save(fig, path, dpi=90)
    return path


def compose_table(cells, out: str, path: str):
    """The table beside a traces grid, one line per run: the low-bias I(Z;S_T), SEPIN@1 and WSEPIN (B = 8,
    N = 20000 on PointEnv, each with its chance level: z permuted), the std of the 2000 prior skills' S_T per
    location dim, the low-bias I at every evaluation of the run's curve, its training seconds and the CPU kind
    of its machine.json."""
    lines = ["| row | column | low-bias I (chance) | low-bias SEPIN@1 (chance) | low-bias WSEPIN (chance) | "
             "std of S_T | low-bias I at each evaluation (epoch: I) | training s | CPU |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in cells:
        d = os.path.join(out, r.name)
        loaded = metrics.load_run(d)
        if loaded is None:
            lines.append(f"| {r.row} | {r.col} | not run | | | | | | |")
            continue
        samples, m = loaded
        lb = m["low_bias"]
        std = ", ".join(f"{v:.2f}" for v in np.asarray(samples["s"]).std(0))
        points = metrics.load_curve(d)
        curve = ", ".join(f"{p['epoch']}: {p['low_bias_mi']:.3f}" for p in points)
        seconds = f"{points[-1]['train_seconds']:.0f}" if points and "train_seconds" in points[-1] else ""
        cpu = records.cpu_kind(d) or "not recorded"
        show = lambda k: (f"{lb[k]:.3f} ({lb['chance'][k]:.3f})" if np.isfinite(lb[k])
                          else "undefined (I = 0)")  # WSEPIN weighs by I(z_i; S), which a collapsed run lacks
        lines.append(f"| {r.row} | {r.col} | {show('mi')} | {show('sepin@1')} | {show('wsepin')} | ({std}) | {curve} | {seconds} | {cpu} |")
    with open(path, "w") as f:
        f.write("Per run: the low-bias figures (B = 8; PointEnv: N = 20000 over fixed ranges, MuJoCo: the 2000 "
                "prior skills over the min-max of S_T) with their chance levels (z permuted), the std of S_T "
                "over the 2000 prior skills, the learning curve, the training seconds (evaluations excluded, summed "
                "over restarts) and the CPU kind of the machine that finished the run.\n\n" + "\n".join(lines) + "\n")
    return path


def n_seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n != 1 else "")  # a legend's count: '1 seed', '2 seeds'


def compose_curves(cells, out: str, path: str):
    """Learning curves: the low-bias I(Z;S_T) of every method against env steps and against training
    wall-clock (evaluations excluded), mean over seeds with the seeds' range shaded, chance dotted; where the
    curves carry them (MuJoCo), the 1 m x 1 m cells the prior skills visit and their mean external
    return against env steps as well. The same numbers, mean ± std over seeds, go into a table beside it."""
    label = {r.group: r.col or r.group for r in cells}  # the column names: DIAYN-L on a linearizer
    data = {}  # method -> per-seed arrays of each quantity at the evaluations all its seeds have
    for method in dict.fromkeys(r.group for r in cells):
        curves = [c for c in (metrics.load_curve(os.path.join(out, r.name)) for r in cells if r.group == method) if c]
        n = min((len(c) for c in curves), default=0)
        if n == 0:
            continue

        def get(key, scale=1.0):  # (seeds, n); NaN where a point lacks the key (curves from before it)
            return np.array([[np.nan if p.get(key) is None else p[key] / scale for p in c[:n]] for c in curves])
        data[method] = dict(points=[(p["epoch"], p["env_steps"]) for p in curves[0][:n]], seeds=len(curves),
                            mi=get("low_bias_mi"), chance=get("low_bias_chance").mean(0),
                            steps=get("env_steps", 1e6).mean(0),
                            minutes=np.nan_to_num(get("train_seconds", 60.0)).mean(0),
                            cells=get("visited_cells_1m"), ret=get("external_return"))
    if not data:
        return None
    has = lambda key: any(np.isfinite(d[key]).any() and np.nanmax(np.abs(d[key])) > 0 for d in data.values())
    extra = [(k, name) for k, name in (("cells", "1 m x 1 m cells visited (2000 prior skills)"),
                                       ("ret", "external return of the prior skills (mean)")) if has(k)]
    rows = 2 if extra else 1  # the MuJoCo quantities on a second row
    fig, axes = subplots(rows, 2, squeeze=False, figsize=(11, 4 * rows))
    axes = axes.flatten()
    if len(extra) == 1:
        axes[3].set_axis_off()
    for i, (method, d) in enumerate(data.items()):
        color, legend = f"C{i % 10}", f"{label[method]} ({n_seeds(d['seeds'])})"
        for ax, x, key in ((axes[0], d["steps"], "mi"), (axes[1], d["minutes"], "mi"),
                           *((axes[2 + j], d["steps"], k) for j, (k, _) in enumerate(extra))):
            y = d[key]
            ok = np.isfinite(y).all(0)
            if not ok.any():
                continue
            ax.plot(x[ok], y[:, ok].mean(0), "o-", color=color, ms=3, label=legend)
            ax.fill_between(x[ok], y[:, ok].min(0), y[:, ok].max(0), color=color, alpha=0.2)
            if key == "mi":
                ax.plot(x, d["chance"], ":", color=color)
    axes[0].set(xlabel="env steps (millions)", ylabel="low-bias I(Z; S_T), nats")
    axes[1].set(xlabel="training wall-clock, minutes (evaluations excluded)")
    for j, (_, name) in enumerate(extra):
        axes[2 + j].set(xlabel="env steps (millions)", ylabel=name)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("learning curves: low-bias I (B = 8; PointEnv: fixed ranges, MuJoCo: min-max of S_T), mean over "
                 "seeds, shaded min-max; dotted: chance (z permuted)", fontsize=9)
    save(fig, path)

    def table(title, cell):
        points = sorted({p for d in data.values() for p in d["points"]})
        lines = [title, "", "| epoch | env steps | " + " | ".join(label[m] for m in data) + " |",
                 "|---|---|" + "---|" * len(data)]
        for p in points:
            row = [cell(d, d["points"].index(p)) if p in d["points"] else "" for d in data.values()]
            lines.append(f"| {p[0]} | {p[1]} | " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"

    def pm(y, j, digits):
        return "" if not np.isfinite(y[:, j]).all() else f"{y[:, j].mean():.{digits}f} ± {y[:, j].std():.{digits}f}"
    text = table("Learning curves: low-bias I(Z;S_T) (B = 8; PointEnv: fixed ranges, MuJoCo: min-max of S_T), "
                 "mean ± std over seeds, chance (z permuted) in brackets, then the mean training wall-clock in "
                 "minutes (evaluations excluded).",
                 lambda d, j: f"{pm(d['mi'], j, 3)} ({d['chance'][j]:.3f}), {d['minutes'][j]:.1f}")
    for key, name in extra:
        text += "\n" + table(f"{name[0].upper()}{name[1:]}, mean ± std over seeds.",
                             lambda d, j, key=key: pm(d[key], j, 0 if key == "cells" else 1))
    with open(path.replace(".png", ".md"), "w") as f:
        f.write(text)
    return path


def compose_compare(cells, out: str, path_prefix: str):
    """Appendix I.6: metrics with ranges pooled over all runs, the appendix F bin sweep, and a table of
    mean and standard deviation over seeds per method (chance levels included)."""
    own = {r.name: m for r in cells if (m := metrics.load_run(os.path.join(out, r.name)))}  # each run's own metrics.json
    done = [r for r in cells if r.name in own]
    if not done:
        return None
    results = metrics.main([*(os.path.join(out, r.name) for r in done), "--out", f"{path_prefix}_vs_bins.png",
                            "--json", f"{path_prefix}_pooled.json"])

    def pooled(*key):  # a figure of the pooled-range results of run `name`
        return lambda name: functools.reduce(lambda v, k: v[k], key, results[name])

    columns = [("I(Z;S_T)", pooled("paper", "mi")), ("chance", pooled("paper", "chance", "mi")),
               ("SEPIN@1", pooled("paper", "sepin@1")), ("chance", pooled("paper", "chance", "sepin@1")),
               ("WSEPIN", pooled("paper", "wsepin")), ("chance", pooled("paper", "chance", "wsepin")),
               ("low-bias I", pooled("low_bias", "mi")), ("chance", pooled("low_bias", "chance", "mi")),
               ("1 m cells", lambda name: own[name][1].get("visited_cells_1m")),
               ("external return", lambda name: own[name][1].get("external_return", {}).get("mean"))]
    digits = [3] * 8 + [0, 1]  # nats to 3 decimals, cells whole, returns to 1 decimal
    lines = ["| method | seeds | " + " | ".join(c[0] for c in columns) + " |", "|---|---|" + "---|" * len(columns)]
    for method in dict.fromkeys(r.col for r in done):  # the column name: DIAYN-L on a linearizer
        names = [r.name for r in done if r.col == method]
        values = [np.array([f(n) for n in names], dtype=float) for _, f in columns]
        cells = [("n/a" if np.isnan(v).any() else f"{v.mean():.{d}f} ± {v.std():.{d}f}" if len(v) > 1
                  else f"{v[0]:.{d}f}") for v, d in zip(values, digits)]
        lines.append(f"| {method} | {len(names)} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    with open(f"{path_prefix}_table.md", "w") as f:
        f.write(f"Ranges pooled over the {len(done)} runs (appendix I.6); paper protocol B = {metrics.PAPER_BINS}, "
                f"low-bias B = {metrics.LOW_BIAS_BINS}; nats; mean ± std over seeds; chance = z permuted.\n\n"
                f"{table}\n")
    print(table)
    return f"{path_prefix}_table.md"


def compose_returns(cells, out: str, path: str):
    """Appendix G, figure 5: for each method (its first seed's run), the external returns of its 2000 prior
    skills as a histogram stacked by the angle of z (8 sectors, coloured as in the traces)."""
    from matplotlib.colors import hsv_to_rgb

    first = {}
    for r in cells:
        loaded = metrics.load_run(os.path.join(out, r.name))
        if r.col not in first and loaded is not None and "external_return" in loaded[0]:
            first[r.col] = (r.name, loaded[0])
    if not first:
        return None
    pooled = np.concatenate([smp["external_return"] for _, smp in first.values()])
    edges = np.linspace(pooled.min(), pooled.max() + 1e-9, 41)
    fig, axes = subplots(1, len(first), sharey=True, squeeze=False, figsize=(2.6 * len(first) + 1, 4.2))
    sectors = 8
    for ax, (method, (name, smp)) in zip(axes[0], first.items()):
        angle = (np.arctan2(smp["z"][:, 1], smp["z"][:, 0]) / (2 * np.pi)) % 1.0
        sector = np.minimum((angle * sectors).astype(int), sectors - 1)
        ret = smp["external_return"]
        ax.hist([ret[sector == k] for k in range(sectors)], bins=edges, stacked=True, orientation="horizontal",
                color=[hsv_to_rgb([(k + 0.5) / sectors, 0.9, 0.85]) for k in range(sectors)])
        ax.set_title(f"{method}\n{name}: {ret.mean():.3g} ± {ret.std():.3g}", fontsize=8)
        ax.set_xlabel("skills")
        ax.grid(alpha=0.3)
    env = next((r.args[r.args.index("--env") + 1] for r in cells if "--env" in r.args), "")
    axes[0, 0].set_ylabel("external return: the torso's +y progress (m)" if env == "DKitty"
                          else "external return (the env's reward over the episode)")
    fig.suptitle(f"appendix G, figure 5: external returns of {len(pooled) // len(first)} skills z ~ N(0, I) per "
                 "method, stacked by the angle of z", fontsize=9)
    save(fig, path)
    return path


def compose_coverage(cells, out: str, path: str):
    """Appendix H, figure 6: a box plot of each setting's coverage (cells of the 32 x 32 grid over the x-y
    plane that its 2000 rollouts occupy) over seeds, each seed a dot, and in grey beside it the coverage of
    uniformly random actions over the same horizon in the same runs. Random actions are binned over each
    run's own ranges (the min-max of both sets of rollouts), so their count falls as the linearizer's reach
    grows: they are a chance level per run, not one number. The table (PATH with .md) lists every seed."""
    groups = list(dict.fromkeys(r.group for r in cells))
    found = {g: [] for g in groups}  # (seed, coverage, random, cpu) per finished cell
    total = 0  # the grid's cell count: 1024 on a 2-d location, 32 on a 1-d one
    for r in cells:
        d = os.path.join(out, r.name)
        m = metrics.load_metrics(d)
        if m is not None:
            seed = r.args[r.args.index("--seed") + 1]
            found[r.group].append((seed, m["coverage"], m["coverage_random"], records.cpu_kind(d) or "not recorded"))
            total = max(total, m.get("cells", 0))
    if not any(found.values()):
        return None
    fig, ax = subplots(figsize=(1.5 * len(groups) + 2, 4.2))
    x = np.arange(len(groups), dtype=float)
    for values, at, colour in (([[c for _, c, _, _ in found[g]] for g in groups], x - 0.17, "tab:blue"),
                               ([[q for _, _, q, _ in found[g]] for g in groups], x + 0.17, "0.6")):
        kept = [i for i, v in enumerate(values) if v]
        ax.boxplot([values[i] for i in kept], positions=at[kept], widths=0.28, patch_artist=True,
                   boxprops={"facecolor": colour, "alpha": 0.35}, medianprops={"color": "k"}, showfliers=False)
        for i in kept:
            ax.plot(np.full(len(values[i]), at[i]), values[i], "o", ms=3.5, color=colour, mec="k", mew=0.4)
    ax.set_xticks(x, [g + f"\n({n_seeds(len(found[g]))})" for g in groups], fontsize=8)
    ax.set_xlim(-0.6, len(groups) - 0.4)
    ax.set_ylim(0, (total or 1024) * 1.02)
    ax.set(ylabel=f"occupied cells of {total or 1024}",
           title="linearizer state coverage (appendix H, figure 6): blue the linearizer, grey random actions")
    ax.grid(alpha=0.3)
    save(fig, path)
    lines = ["| reward | l | seeds | coverage per seed | mean ± std | random actions per seed | ratio (mean) | CPU |",
             "|---|---|---|---|---|---|---|---|"]
    for g in groups:
        reward, l = g.split("\nl = ")
        rows = found[g]
        if not rows:
            lines.append(f"| {reward} | {l} | 0 | not run | | | | |")
            continue
        cov, rnd = np.array([c for _, c, _, _ in rows], float), np.array([q for _, _, q, _ in rows], float)
        lines.append(f"| {reward} | {l} | {len(rows)} | {', '.join(f's{s}: {c:.0f}' for s, c, _, _ in rows)} | "
                     f"{cov.mean():.1f} ± {cov.std():.1f} | {', '.join(f'{q:.0f}' for q in rnd)} | "
                     f"{np.mean(cov / np.maximum(rnd, 1)):.2f} | {', '.join(sorted({c for *_, c in rows}))} |")
    with open(path.replace(".png", ".md"), "w") as f:
        f.write("Coverage of each linearizer (2000 rollouts, the policy's mode, of goals whose x-y are drawn from "
                "the goal prior, the other goal dims 0) and of random actions, cells of 32 x 32 over each run's "
                "min-max ranges; mean ± std over seeds (population std).\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))
    return path


def compose_downstream(cells, out: str, path: str):
    """Appendix I.5: the return of each controller against env steps, one panel per task (mean over seeds,
    shaded min-max), and a table of the smoothed return and final distance (mean ± std over seeds)."""
    tasks = list(dict.fromkeys(r.row for r in cells))
    fig, axes = subplots(1, len(tasks), squeeze=False, figsize=(5 * len(tasks), 4))
    rows, drawn = [], False
    for ax, task in zip(axes[0], tasks):
        for i, col in enumerate(dict.fromkeys(r.col for r in cells if r.row == task)):
            mine = [r for r in cells if r.row == task and r.col == col]
            curves = [c for c in (metrics.load_curve(os.path.join(out, r.name)) for r in mine) if c]
            n = min((len(c) for c in curves), default=0)
            if n:
                drawn = True
                x = np.array([p["env_steps"] for p in curves[0][:n]]) / 1e6
                y = np.array([[p["return"] for p in c[:n]] for c in curves])
                ax.plot(x, y.mean(0), "-", color=f"C{i % 10}", label=f"{col} ({n_seeds(len(curves))})")
                ax.fill_between(x, y.min(0), y.max(0), color=f"C{i % 10}", alpha=0.2)
            done = [m for m in (metrics.load_metrics(os.path.join(out, r.name)) for r in mine) if m is not None]
            if done:
                ret = np.array([d["smoothed_return"] for d in done])
                dist = np.array([d["smoothed_final_distance"] for d in done])
                rows.append(f"| {task} | {col} | {ret.mean():.2f} ± {ret.std():.2f} | "
                            f"{dist.mean():.2f} ± {dist.std():.2f} | {len(done)} | {done[0]['smooth_epochs']} |")
        ax.set(title=task, xlabel="env steps (millions)", ylabel="mean return per epoch")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    if not drawn:
        return None
    fig.suptitle("appendix I.5: meta-controller returns (mean over seeds, shaded min-max)", fontsize=9)
    save(fig, path)
    with open(path.replace(".png", ".md"), "w") as f:
        f.write("| task | controller | smoothed return | final distance | seeds | epochs averaged |\n"
                "|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
    return path


def compose_traces_and_table(grid: str, cells, out: str, prefix: str):
    from .cells import GRIDS

    print(f"composed {compose_table(cells, out, f'{prefix}_table.md')}")
    return compose_traces(cells, out, GRIDS[grid].title, f"{prefix}_traces.png")


SETTINGS_COLUMNS = (("low-bias I", "low_bias_mi", "low_bias_chance", 3), ("1 m cells", "visited_cells_1m", None, 0),
                    ("SEPIN@1", "sepin1", "sepin1_chance", 3), ("WSEPIN", "wsepin", "wsepin_chance", 3))


def compose_settings(cells, settings: dict, path: str):
    """Each method under two settings (`settings`: {label: folder holding runs or records of the cells'
    names}), against env steps: one row of panels per method (low-bias I with its chance dotted, the 1 m x 1 m
    cells), and a table of every evaluation (mean ± std over seeds, chance in brackets) beside it (.md)."""
    data = {}  # method -> setting -> (env steps (n,), {key: (seeds, n)})
    for method in dict.fromkeys(r.group for r in cells):
        for label, folder in settings.items():
            curves = [c for c in (metrics.load_curve(os.path.join(folder, r.name)) for r in cells
                                  if r.group == method) if c]
            n = min((len(c) for c in curves), default=0)
            if n:
                keys = [k for _, k, ch, _ in SETTINGS_COLUMNS] + [ch for _, _, ch, _ in SETTINGS_COLUMNS if ch]
                data.setdefault(method, {})[label] = (np.array([p["env_steps"] for p in curves[0][:n]]), {
                    k: np.array([[np.nan if p.get(k) is None else p[k] for p in c[:n]] for c in curves]) for k in keys})
    if not data:
        return None
    col = {r.group: r.col or r.group for r in cells}
    fig, axes = subplots(len(data), 2, squeeze=False, figsize=(11, 3.6 * len(data)))
    for ax_row, (method, by) in zip(axes, data.items()):
        for i, (label, (steps, v)) in enumerate(by.items()):
            x, color = steps / 1e6, f"C{i}"
            for ax, key in zip(ax_row, ("low_bias_mi", "visited_cells_1m")):
                ax.plot(x, v[key].mean(0), "o-", color=color, ms=3, label=f"{label} ({n_seeds(len(v[key]))})")
                ax.fill_between(x, v[key].min(0), v[key].max(0), color=color, alpha=0.2)
            ax_row[0].plot(x, v["low_bias_chance"].mean(0), ":", color=color)
        ax_row[0].set(title=col[method], xlabel="env steps (millions)", ylabel="low-bias I(Z; S_T), nats")
        ax_row[1].set(title=col[method], xlabel="env steps (millions)", ylabel="1 m x 1 m cells visited")
        for ax in ax_row:
            ax.grid(alpha=0.3)
        ax_row[0].legend(fontsize=8)
    fig.suptitle("each method under both settings: mean over seeds, shaded min-max; dotted: chance (z permuted)",
                 fontsize=9)
    save(fig, path)

    def pm(v, key, j, digits):
        y = v[key][:, j]
        if not np.isfinite(y).all():
            return ""
        return f"{y.mean():.{digits}f}" + (f" ± {y.std():.{digits}f}" if len(y) > 1 else "")
    lines = ["Each method under both settings at every evaluation: mean ± std over seeds, chance (z permuted) in "
             "brackets.", "", "| method | setting | env steps | seeds | " + " | ".join(c[0] for c in SETTINGS_COLUMNS)
             + " |", "|---|---|---|---|" + "---|" * len(SETTINGS_COLUMNS)]
    for method, by in data.items():
        for label, (steps, v) in by.items():
            for j, s in enumerate(steps):
                row = [pm(v, k, j, d) + (f" ({np.nanmean(v[ch][:, j]):.{d}f})" if ch else "")
                       for _, k, ch, d in SETTINGS_COLUMNS]
                seeds = len(v["low_bias_mi"])
                lines.append(f"| {col[method]} | {label} | {s / 1e6:.2f} M | {seeds} | " + " | ".join(row) + " |")
    with open(path.replace(".png", ".md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


def compose_marginal_u(grid: str, cells, out: str, prefix: str):
    traces = compose_traces(cells, out, "IBOL: u per pair against u shared, the 49 fixed skills per seed",
                            f"{prefix}_traces.png")
    if traces:
        print(f"composed {traces}")
    return compose_curves(cells, out, f"{prefix}_curves.png")


def compose_comparison(grid: str, cells, out: str, prefix: str):
    title = "the same 49 fixed skills for every method (main paper, figure 1 layout)"
    for extra in (compose_curves(cells, out, f"{prefix}_curves.png"),
                  compose_returns(cells, out, f"{prefix}_returns.png"),
                  compose_traces(cells, out, title, f"{prefix}_traces.png")):
        if extra:
            print(f"composed {extra}")
    return compose_compare(cells, out, prefix)


# a grid's `figure` (grids/cells.py) -> its composer(grid, cells, out, prefix) -> the main figure's path or None
COMPOSERS = {"traces": compose_traces_and_table, "compare": compose_comparison, "marginal-u": compose_marginal_u,
             "curves": lambda grid, cells, out, prefix: compose_curves(cells, out, f"{prefix}_curves.png"),
             "downstream": lambda grid, cells, out, prefix: compose_downstream(cells, out, f"{prefix}_curves.png"),
             "coverage": lambda grid, cells, out, prefix: compose_coverage(cells, out, f"{prefix}_coverage.png")}


def compose(grid: str, cells, out: str):
    """Grid `grid`'s figures from the finished cells in `out`, beside them (OUT/GRID_*)."""
    from .cells import GRIDS

    return COMPOSERS[GRIDS[grid].figure](grid, cells, out, os.path.join(out, grid))
