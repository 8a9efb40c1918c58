"""Two counter-rotating vortices in rectangles: how long they last, and what follows.

    selfprop explore two-vortices -o ROOT        (DIR = ROOT/two-vortices)

Every run starts from the prepared state ``disks.init_velocity = "two_vortices"`` (one rigid
rotation per half of the box, of opposite senses) in an ``aspect * Ly`` by ``Ly`` box with the
common scene of docs/explorations.md, is dumped every ``DUMP_EVERY`` steps and analysed by
``selfprop analyze`` (``n_vortices`` and ``order`` per frame). From each run it takes

* ``t_count``: the time from which the vortex count, as a running median over ``HOLD`` time
  units of frames centred on each, is 1 for the rest of the run (the two vortices have become one);
* ``t_order``: the time from which |order| stays above the phase rule's threshold
  (analysis/steady.py) for the rest of the run: the rotations no longer cancel;
* the normalised energy En = E gamma / (N m a) of the two-vortex state (the second half of
  the time before the first of the two, or of the run if it ends with two vortices) and of
  the one-vortex state (after the later one, from where the project's transient rule starts
  the window), each with its error and the verdict of analysis/verdict.py on its window.

A time the run does not reach is None (the run ended first: "> t_end"). Seeds are averaged
per aspect: mean and standard error of the mean over the seeds that reached the time (a
mean of the reached times only, so short where some were not), and for En over the steady
windows only, saying which were left out and why. Runs are kept in DIR/runs and reused on
a rerun by the same code (selfprop/rundir.py); DIR/results.json and DIR/results.md hold the
numbers, DIR/figures the figures (the vortex count and order against time per aspect, and
snapshots before and after the merge of the first seed).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis import observables as ob
from selfprop.analysis.dump import read_frame
from selfprop.analysis.figures import STYLE, save, snapshot
from selfprop.analysis.pipeline import analyze, grid_shape
from selfprop.analysis.stats import mean_with_error
from selfprop.analysis.steady import ORDER_THRESHOLD, measurement_start
from selfprop.analysis.verdict import exclusion_note, judge_table
from selfprop.analysis.vortices import find_vortices
from selfprop.errors import SceneError
from selfprop.files import finite_or_null, write_json
from selfprop.scene import Scene, scene_from_dict
from selfprop.workflows.batch import Job, run_scenes

#: the common scene of docs/explorations.md, with the prepared two-vortex state
LY = 15.0
BASE: dict[str, Any] = {
    "box": {"Ly": LY},
    "disks": {"C": 0.45, "init_velocity": "two_vortices"},
    "contact": {"gamma": 11.0},
    "drive": {"a": 5.0},
}
#: a frame every 500 steps is 0.18 time units at dt = tc/20: the merge of a 30 x 15 box takes
#: a few time units, so it spans tens of frames
DUMP_EVERY = 500
#: time units of frames over which the vortex count's median is taken: isolated frames in
#: which the finder misses the one vortex (0) or splits it into two foci (docs/explorations.md,
#: section 1) do not end or restart the count
HOLD = 2.0
#: the verdict's window of the two-vortex state is the second half of its life: the first
#: holds the drive's lift of the prepared state (init_speed = 1) to its driven speeds
BEFORE_FRACTION = 0.5


def scene_for(aspect: float, seed: int, t_end: float) -> Scene:
    """The scene of one run: Lx = aspect * Ly, measured from t = t_end / 3 (the run's own verdict)."""
    d = json.loads(json.dumps(BASE))
    d["name"] = f"two-vortices-a{aspect:g}-s{seed}"
    d["box"]["Lx"] = aspect * LY
    d["disks"]["seed"] = seed
    d["output"] = {"dump_every": DUMP_EVERY}
    d["run"] = {"t_equil": t_end / 3.0, "t_measure": t_end * 2.0 / 3.0}
    return scene_from_dict(d)


def since_last_failure(t: np.ndarray, ok: np.ndarray) -> float | None:
    """The first time from which ``ok`` holds to the end: t[0] if it always holds, None if
    it fails at the last sample."""
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(t) - 1:
        return None
    return float(t[bad[-1] + 1])


def running_median(t: np.ndarray, x: np.ndarray, hold: float = HOLD) -> np.ndarray:
    """The median of x over the samples in [t_i - hold/2, t_i + hold/2], for every i (centred,
    so that a step of x is not moved)."""
    eps = 1e-9 * hold
    lo = np.searchsorted(t, t - 0.5 * hold - eps, side="left")
    hi = np.searchsorted(t, t + 0.5 * hold + eps, side="right")
    return np.array([np.median(x[i:j]) for i, j in zip(lo, hi, strict=True)])


def merge_times(frames: pd.DataFrame, thermo: pd.DataFrame) -> tuple[float | None, float | None]:
    """(t_count, t_order) of one run (module docstring)."""

    tf = frames["time"].to_numpy(float)
    t_count = since_last_failure(tf, running_median(tf, frames["n_vortices"].to_numpy(float)) == 1)
    t_order = since_last_failure(thermo["time"].to_numpy(float),
                                 np.abs(thermo["order"].to_numpy(float)) > ORDER_THRESHOLD)
    return t_count, t_order


def window(thermo: pd.DataFrame, lo: float, hi: float, scene: Scene) -> dict[str, Any]:
    """En over the thermo rows in [lo, hi], its error and the window's verdict."""

    w = thermo[(thermo["time"] >= lo) & (thermo["time"] <= hi)]
    out: dict[str, Any] = {"t_from": lo, "t_to": hi, "n_samples": len(w)}
    if len(w) < 2:
        return {**out, "En": None, "En_err": None, "steady": False, "warnings": ["the window is empty"],
                "failed": ["sampling"]}
    scale = scene.contact.gn / (scene.N * scene.disks.m * scene.drive.a)
    est = mean_with_error(w["E"].to_numpy(float) * scale)
    verdict = judge_table(w)
    return {**out, "En": est.mean, "En_err": est.err, "steady": verdict.steady, "warnings": list(verdict.warnings),
            "failed": list(verdict.failed)}


def measure(scene: Scene, run_dir: Path, frames: pd.DataFrame) -> dict[str, Any]:
    """The numbers of one run (module docstring)."""

    thermo = pd.read_parquet(run_dir / "thermo.parquet")
    t_end = float(thermo["time"].iloc[-1])
    t_count, t_order = merge_times(frames, thermo)
    row: dict[str, Any] = {"name": scene.name, "aspect": scene.box.lx / scene.box.ly, "seed": scene.disks.seed,
                           "N": scene.N, "t_end": t_end, "t_count": t_count, "t_order": t_order}
    first = min((t for t in (t_count, t_order) if t is not None), default=None)
    last = None if t_count is None or t_order is None else max(t_count, t_order)
    # two vortices that last to the end of the run are measured to its end
    two_until = first if first is not None else t_end
    row["before"] = window(thermo, BEFORE_FRACTION * two_until, two_until, scene)
    if last is not None:
        after = thermo[thermo["time"] >= last]
        start = measurement_start(after["time"].to_numpy(float),
                                  {"E": after["E"].to_numpy(float), "order": after["order"].to_numpy(float)})
        t_from = float(after["time"].iloc[start]) if start < len(after) else t_end
        row["after"] = window(thermo, t_from, t_end, scene)
    else:
        row["after"] = None
    row["order_end"] = float(frames["order"].iloc[-1])
    return row


def seed_mean(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and standard error of the mean over the seeds whose value is known; how many are not."""
    known = [float(v) for v in values if v is not None]
    n = len(known)
    mean = float(np.mean(known)) if n else None
    sem = float(np.std(known, ddof=1) / math.sqrt(n)) if n > 1 else None
    return {"mean": mean, "sem": sem, "n": n, "censored": len(values) - n}


def survival(times: Sequence[float | None], t_end: float) -> dict[str, Any]:
    """The distribution of a lifetime from runs that end at ``t_end``; a run still holding
    two vortices there (None) is censored at ``t_end``, not left out.

    * Kaplan-Meier survival S(t), and its median and quartiles where S reaches them;
    * the exponential law's mean life tau = (sum of every run's time, censored ones at
      t_end) / (number of merges), the maximum-likelihood estimate with censoring, with
      its error tau / sqrt(merges);
    * a Weibull law S = exp(-(t/lam)^k) fitted the same way, and the likelihood-ratio test
      of k = 1 (chi2 with one degree of freedom): a shape k above 1 is a lifetime that
      ages (a merge that needs time to prepare), below 1 one of two populations. The
      exponential is refused where p < 0.05."""
    from scipy.optimize import minimize_scalar
    from scipy.stats import chi2

    events = np.sort(np.array([float(t) for t in times if t is not None]))
    n, d = len(times), len(events)
    # every censored run is censored at t_end, after every merge: those at risk before the
    # i-th merge are the n - i runs that have not merged yet
    curve = [(float(t), (n - i - 1) / n) for i, t in enumerate(events)]

    def quantile(q: float) -> float | None:
        return next((t for t, surv in curve if surv <= 1.0 - q + 1e-12), None)

    out: dict[str, Any] = {"n": n, "merges": d, "censored": n - d, "t_end": t_end,
                           "km": [{"t": t, "S": surv} for t, surv in curve],
                           "median": quantile(0.5), "q25": quantile(0.25), "q75": quantile(0.75)}
    everything = np.concatenate([events, np.full(n - d, float(t_end))])
    if d == 0 or np.any(everything <= 0):
        return {**out, "mean_life": None, "mean_life_err": None, "weibull_shape": None, "lr_p_exponential": None,
                "exponential": None}
    tau = float(everything.sum() / d)

    def profile(k: float) -> float:  # the Weibull log-likelihood at its best scale for shape k
        return float(d * math.log(k) - d * math.log(np.sum(everything ** k) / d) + (k - 1) * np.log(events).sum() - d)

    best = minimize_scalar(lambda k: -profile(k), bounds=(0.05, 20.0), method="bounded")
    lr = max(2.0 * (profile(float(best.x)) - profile(1.0)), 0.0)
    p = float(chi2.sf(lr, 1)) if d >= 2 else None
    return {**out, "mean_life": tau, "mean_life_err": tau / math.sqrt(d), "weibull_shape": float(best.x),
            "lr_p_exponential": p, "exponential": None if p is None else bool(p >= 0.05)}


def _survival_figure(lifetimes: dict[float, dict[str, Any]], out: Path) -> list[Path]:
    """Kaplan-Meier survival of the two vortices per aspect (log scale), with the exponential
    of the same mean life beside each."""
    import matplotlib
    from matplotlib.figure import Figure

    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(4.4, 3.2))
        ax = fig.subplots()
        for aspect, sv in sorted(lifetimes.items()):
            ts = [0.0] + [p["t"] for p in sv["km"]]
            ss = [1.0] + [p["S"] for p in sv["km"]]
            line, = ax.step([*ts, sv["t_end"]], [*ss, ss[-1]], where="post", lw=1.2,
                            label=f"aspect {aspect:g} ({sv['merges']}/{sv['n']} merged)")
            if sv["mean_life"]:
                grid_t = np.linspace(0.0, sv["t_end"], 200)
                ax.plot(grid_t, np.exp(-grid_t / sv["mean_life"]), ls="--", lw=0.8, color=line.get_color())
        ax.set_yscale("log")
        ax.set_ylim(0.5 / max(sv["n"] for sv in lifetimes.values()), 1.1)
        ax.set_xlabel("$t$")
        ax.set_ylabel("fraction still with two vortices")
        ax.legend(fontsize=7, frameon=False)
        fig.tight_layout()
        return save(fig, out)


def _frames_figure(per_aspect: dict[float, list[tuple[pd.DataFrame, pd.DataFrame, int]]], out: Path) -> list[Path]:
    """Vortex count (running median, and each frame) and order parameter against time, one
    column per aspect, one line per seed."""
    import matplotlib
    from matplotlib.figure import Figure  # a figure of its own: the caller's backend is left alone


    aspects = sorted(per_aspect)
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(2.6 * len(aspects), 3.6))
        axes = fig.subplots(2, len(aspects), sharex=True, squeeze=False)
        for col, aspect in enumerate(aspects):
            top, bottom = axes[0, col], axes[1, col]
            for frames, thermo, seed in per_aspect[aspect]:
                tf = frames["time"].to_numpy(float)
                line, = top.plot(tf, running_median(tf, frames["n_vortices"].to_numpy(float)), lw=1.0,
                                 label=f"seed {seed}")
                top.plot(tf, frames["n_vortices"], ".", ms=1.5, color=line.get_color(), alpha=0.4)
                bottom.plot(thermo["time"], thermo["order"], lw=0.6, color=line.get_color())
            top.set_title(f"aspect {aspect:g} ({aspect * LY:g} x {LY:g})")
            if col == 0:
                top.set_ylabel("vortices")
                bottom.set_ylabel("order")
            for s in (-1, 1):
                bottom.axhline(s * ORDER_THRESHOLD, color="0.6", lw=0.5, ls="--")
            bottom.set_xlabel("$t$")
            top.set_yticks([0, 1, 2, 3])
        axes[0, 0].legend(fontsize=6, frameon=False)
        fig.tight_layout()
        return save(fig, out)


def _snapshots(scene: Scene, run_dir: Path, frames: pd.DataFrame, times: dict[str, float], out: Path) -> list[Path]:
    """Snapshots of the frames nearest the given times, their vortices marked."""

    files = []
    tf = frames["time"].to_numpy(float)
    for label, t in times.items():
        i = int(np.argmin(np.abs(tf - t)))
        f = read_frame(run_dir / "dump.lammpstrj", i)
        field = ob.velocity_field(f.positions, f.velocities, (f.lx, f.ly), grid_shape(f.lx, f.ly, scene.disks.R))
        order = ob.order_parameter(f.positions, f.velocities, f.centre)
        files += snapshot(f.positions, f.velocities, (f.lx, f.ly), out.with_name(f"{out.name}-{label}"),
                          radius=scene.disks.R, title=f"{scene.name}, t = {tf[i]:.1f}, order = {order:.2f}",
                          vortices=find_vortices(field, periodic=f.periodic))
    return files


def window_mean(windows: Sequence[dict[str, Any] | None]) -> dict[str, Any]:
    """:func:`seed_mean` of the windows' En over the steady windows only, and which were left
    out and why (analysis/phase.py's convention); over every window, with ``steady_only``
    false, where none is steady."""

    known = [w for w in windows if w is not None and w["En"] is not None]
    steady = [w for w in known if w["steady"]]
    use = steady or known
    out = seed_mean([w["En"] for w in use] + [None] * (len(windows) - len(known)))
    out["steady_only"] = bool(steady)
    out["excluded"] = exclusion_note([tuple(w["failed"]) for w in known]) if steady else ""
    out["n_steady"] = len(steady)
    return out


def _fmt(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _fmt_mean(m: dict[str, Any], digits: int = 1) -> str:
    if m["mean"] is None:
        return f"none reached ({m['censored']} runs)"
    text = f"{m['mean']:.{digits}f}" + (f" ± {m['sem']:.{digits}f}" if m["sem"] is not None else "")
    text += f", {m['n']} runs"
    if "steady_only" in m:
        text += " (steady windows)" if m["steady_only"] else " (no window steady)*"
    return text + (f", {m['censored']} not reached" if m["censored"] else "")


def _fmt_window(w: dict[str, Any] | None) -> str:
    if w is None or w["En"] is None:
        return "—"
    mark = "" if w["steady"] else "*"
    return f"{w['En']:.1f} ± {w['En_err']:.1f}{mark} ({w['t_from']:.1f}-{w['t_to']:.1f})"


def report_table(rows: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    """The markdown tables of results.md: one row per run, one per aspect."""
    lines = ["| aspect | seed | N | t_count | t_order | En before (window) | En after (window) | order at the end |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['aspect']:g} | {r['seed']} | {r['N']} | {_fmt(r['t_count'])} | {_fmt(r['t_order'])} | "
            f"{_fmt_window(r['before'])} | {_fmt_window(r['after'])} | {r['order_end']:.2f} |")
    lines += ["", "| aspect | t_count (mean ± s.e.) | t_order | En before | En after |", "|---|---|---|---|---|"]
    notes = []
    for aspect, s in summary.items():
        lines.append(f"| {aspect} | {_fmt_mean(s['t_count'])} | {_fmt_mean(s['t_order'])} | "
                     f"{_fmt_mean(s['En_before'])} | {_fmt_mean(s['En_after'])} |")
        notes += [f"aspect {aspect}, En {k}: {s[f'En_{k}']['excluded']}" for k in ("before", "after")
                  if s[f"En_{k}"]["excluded"]]
    lines += ["", "| aspect | merged | mean life (exponential, censored at t_end) | median (Kaplan-Meier) | "
              "quartiles | Weibull shape k | p (k = 1) |", "|---|---|---|---|---|---|---|"]
    for aspect, s in summary.items():
        sv = s["survival"]
        life = "—" if sv["mean_life"] is None else f"{sv['mean_life']:.1f} ± {sv['mean_life_err']:.1f}"
        shape = "—" if sv["weibull_shape"] is None else f"{sv['weibull_shape']:.2f}"
        p = "—" if sv["lr_p_exponential"] is None else f"{sv['lr_p_exponential']:.2g}"
        lines.append(f"| {aspect} | {sv['merges']} of {sv['n']} | {life} | {_fmt(sv['median'])} | "
                     f"{_fmt(sv['q25'])}-{_fmt(sv['q75'])} | {shape} | {p} |")
    lines += ["", "(* the window is not a steady state: analysis/verdict.py; its warnings are in results.json)"]
    lines += [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


#: seeds per aspect: enough merges for the lifetime's distribution (:func:`survival`)
SEEDS = tuple(range(1, 13))


def run_exploration(out: str | Path, aspects: Sequence[float] = (1, 2, 3), seeds: Sequence[int] = SEEDS,
                    t_end: float = 150.0, progress: Callable[[str], None] | None = None,
                    force: bool = False, workers: int | None = 1) -> dict[str, Any]:
    """Run (or reuse) every run, ``workers`` at a time (None: one per core), analyse them
    and write DIR/results.json, results.md and figures; ``force`` replaces run directories
    that hold another run (selfprop/rundir.py)."""
    for a in aspects:
        if not (math.isfinite(a) and a > 0):
            raise SceneError("aspects", a, "must be a positive number", "give Lx / Ly, e.g. aspects = (1, 2, 3)")
    if not (math.isfinite(t_end) and t_end > 0):
        raise SceneError("t_end", t_end, "must be a positive time", "give e.g. t_end = 60")
    out = Path(out)
    scenes = [scene_for(a, s, t_end) for a in aspects for s in seeds]  # every scene validated first
    t0 = time.perf_counter()
    summaries = run_scenes([Job(sc, out / "runs" / sc.name) for sc in scenes], workers=workers, force=force,
                           progress=progress)
    analyze([out / "runs" / sc.name for sc in scenes], out / "analysis", make_figures=False)
    rows: list[dict[str, Any]] = []
    curves: dict[float, list[tuple[pd.DataFrame, pd.DataFrame, int]]] = {}
    figs: list[Path] = []
    for scene, summary in zip(scenes, summaries, strict=True):
        run_dir = out / "runs" / scene.name
        frames = pd.read_csv(out / "analysis" / scene.name / "frames.csv")
        row = measure(scene, run_dir, frames)
        row["run_steady"], row["run_warnings"] = summary.get("steady"), summary.get("warnings", [])
        rows.append(row)
        aspect = scene.box.lx / scene.box.ly
        curves.setdefault(aspect, []).append((frames, pd.read_parquet(run_dir / "thermo.parquet"), scene.disks.seed))
        if scene.disks.seed == seeds[0] and row["t_count"] is not None:
            half = 0.5 * (row["t_count"] if row["t_order"] is None else min(row["t_count"], row["t_order"]))
            figs += _snapshots(scene, run_dir, frames, {"before": half, "after": row["t_end"]},
                               out / "figures" / f"snapshot-a{aspect:g}")
        if progress is not None:
            progress(f"{scene.name}: t_count = {_fmt(row['t_count'])}, t_order = {_fmt(row['t_order'])}")
    summary_by_aspect: dict[str, Any] = {}
    lifetimes = {}
    for aspect in sorted(curves):
        rs = [r for r in rows if r["aspect"] == aspect]
        lifetimes[aspect] = survival([r["t_count"] for r in rs], t_end)
        summary_by_aspect[f"{aspect:g}"] = {
            "t_count": seed_mean([r["t_count"] for r in rs]), "t_order": seed_mean([r["t_order"] for r in rs]),
            "En_before": window_mean([r["before"] for r in rs]), "En_after": window_mean([r["after"] for r in rs]),
            "survival": lifetimes[aspect],
        }
    figs += _frames_figure(curves, out / "figures" / "vortex-count")
    figs += _survival_figure(lifetimes, out / "figures" / "survival")
    result = {"t_end": t_end, "hold": HOLD, "dump_every": DUMP_EVERY, "runs": rows, "by_aspect": summary_by_aspect,
              "wall_time_s": time.perf_counter() - t0, "figures": [str(p) for p in figs]}
    write_json(out / "results.json",
               finite_or_null(result, {"*": "not defined for this run (no vortex or too few frames)"}))
    (out / "results.md").write_text(report_table(rows, summary_by_aspect))
    return result
