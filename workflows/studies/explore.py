"""Every exploration of docs/explorations.md, in one command.

    selfprop explore -o DIR [SECTION ...] [--workers N] [--force]

SECTION (default: all, in this order):

* ``rectangles`` (section 1): boxes of aspect 1, 2, 3 (Ly = 15) from random states, seeds 1-3;
  the order, the energy and the vortex count of every dump frame in the measuring window;
* ``periodic`` (2): the square with periodic boundaries, seeds 1-3: the polarisation, the
  mean speed's growth and what the verdict says of a state that never settles;
* ``noise`` (3): the noisy drive at gamma = 11 (D_r = 0 ... 3, seeds 1-3) and 20, 40 (seeds 1, 2);
* ``density`` (4): the density drive (C* off, 1.2, 0.9, 0.7) at gamma = 11, and C* off / 0.7
  at gamma = 2, 4, 7;
* ``drives`` (3.1, 3.2, 4.1): gamma_c up and down against D_r, at other packing fractions,
  and with the density drive (continuation sweeps, workflows/studies/explore_drives.py);
* ``noise-stationary`` (3.3): gamma_c against D_r with every step starting from a fresh
  drive angle, equilibrated 3 / D_r (workflows/studies/explore_noise.py);
* ``density-every`` (5.1): the density drive's observables against its update period
  (workflows/studies/explore_density_every.py);
* ``two-vortices`` (6): two counter-rotating vortices in rectangles (workflows/studies/explore_rectangle.py).

The first looks (sections 1-4) measure each run over t = 10-70 (``FIRST_LOOK_RUN``), long
enough that the verdict (analysis/verdict.py) finds the vortex's windows steady; each row
carries its verdict. Runs are kept under DIR and reused on a rerun by the same code
(selfprop/rundir.py), ``workers`` at a time. Each section writes DIR/SECTION/results.json
and results.md; DIR/explore.json and DIR/explore.md gather them with each section's wall
time and the machine's load.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.dump import iter_frames
from selfprop.analysis.pipeline import analyze
from selfprop.errors import RunError, SceneError
from selfprop.files import finite_or_null, write_json, write_text
from selfprop.ownership import Kind, owning
from selfprop.provenance import run_code_hash as code_hash
from selfprop.rundir import locked
from selfprop.scene import Scene, resolve_dt, scene_from_dict, set_dotted
from selfprop.workflows.batch import Job, run_scenes
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.studies import explore_density_every as ede
from selfprop.workflows.studies import explore_noise
from selfprop.workflows.studies.explore_density_every import COMMON_SCENE
from selfprop.workflows.studies.explore_drives import write_drives
from selfprop.workflows.studies.explore_rectangle import run_exploration, seed_mean
from selfprop.workflows.sweep import run_sweep

Progress = Callable[[str], None] | None

#: the first looks' run: the common scene's 10 + 20 time units hold 25-29 autocorrelation
#: times of E, M and the order in the vortex, fewer than the verdict's 50 (docs/explorations.md)
FIRST_LOOK_RUN = {"t_equil": 10.0, "t_measure": 60.0}
#: a frame every 2000 steps (0.70 time units at dt = tc/20) for the vortex count
DUMP_EVERY = 2000
SEEDS = (1, 2, 3)
#: section 3's noise values at gamma = 11, and the larger gamma with their (fewer) seeds
NOISE_AT_11 = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
NOISE_LARGE_GAMMA = {20.0: (0.0, 0.1, 0.3), 40.0: (0.0, 0.1, 0.3)}
SEEDS_LARGE_GAMMA = (1, 2)
#: section 4's C* at gamma = 11 (None: the plain drive), and the onset scan below it
C_STAR_AT_11 = (None, 1.2, 0.9, 0.7)
ONSET_GAMMA = (2.0, 4.0, 7.0)
ONSET_C_STAR = (None, 0.7)
#: the gamma_c sweeps of section 3.1 / 4.1 (examples/noise-gamma-c.toml and
#: examples/density-gamma-c.toml, which a test keeps equal to these) and of 3.2
CONTINUATION = {"key": "contact.gamma", "start": 1.0, "stop": 11.0, "step": 2.0, "direction": "up_down",
                "refine": [1.0, 0.5], "settle": 2}
SWEEPS: dict[str, dict[str, Any]] = {
    "noise": {"name": "noise-gamma-c", "grid": {"drive.noise": [0.0, 0.01, 0.03], "disks.seed": list(SEEDS)},
              "continuation": CONTINUATION},
    "density": {"name": "density-gamma-c", "grid": {"drive.density_c_star": [0.7], "disks.seed": list(SEEDS)},
                "continuation": CONTINUATION},
    # the phase diagram's shift under noise along C: gamma_c grows as C falls (about C^-1.5),
    # so the range reaches 15
    "noise-shift": {"name": "noise-shift", "grid": {"disks.C": [0.3, 0.6], "drive.noise": [0.0, 0.01],
                                                    "disks.seed": list(SEEDS)},
                    "continuation": dict(CONTINUATION, stop=15.0)},
}
SECTIONS = ("rectangles", "periodic", "noise", "density", "drives", "noise-stationary", "density-every",
            "two-vortices")


def scene(name: str, updates: dict[str, Any], run: dict[str, float] | None = None) -> Scene:
    """The common scene (examples/drives-scene.toml) with dotted ``updates``, measured over
    ``run`` (default FIRST_LOOK_RUN)."""
    d = copy.deepcopy(COMMON_SCENE)
    d["name"] = name
    d["run"].update(run or FIRST_LOOK_RUN)
    for k, v in updates.items():
        if k == "box.Lx":  # a rectangle: Lx and Ly replace the square's L
            d["box"].pop("L", None)
        set_dotted(d, k, v)
    return scene_from_dict(d)


def drive_name(gamma: float, seed: int, noise: float = 0.0, c_star: float | None = None) -> str:
    """The run's name from the parameters sections 3 and 4 vary: section 4's plain drive
    at gamma = 11 is section 3's D_r = 0 scene, under the same name (each section runs it
    in its own directory)."""
    name = f"g{gamma:g}"
    if noise:
        name += f"-D{noise:g}"
    if c_star is not None:
        name += f"-Cs{c_star:g}"
    return f"{name}-s{seed}"


def drive_scene(gamma: float, seed: int, noise: float = 0.0, c_star: float | None = None) -> Scene:
    updates: dict[str, Any] = {"contact.gamma": gamma, "disks.seed": seed, "drive.noise": noise}
    if c_star is not None:
        updates["drive.density_c_star"] = c_star
    return scene(drive_name(gamma, seed, noise, c_star), updates)


def _verdict(s: Mapping[str, Any]) -> dict[str, Any]:
    """What a table row needs of a run's summary: its values with errors and its verdict."""
    keys = ("N", "phase", "steady", "order", "order_err", "abs_order", "En", "En_err", "E", "E_err", "t_start",
            "t_end")
    row = {k: s.get(k) for k in keys}
    row["failed"] = list(s.get("failed") or [])
    row["warnings"] = list(s.get("warnings") or [])
    return row


def _pm(x: Any, e: Any, digits: int = 3) -> str:
    if x is None or not math.isfinite(float(x)):
        return "—"
    if e is None or not math.isfinite(float(e)):
        return f"{x:.{digits}g}"
    return f"{x:.{digits}g} ± {e:.2g}"


def _checks(rows: Sequence[dict[str, Any]]) -> str:
    """The failed checks of the rows, by kind and quantity, once each, as a table cell (the
    "|" of |M| escaped)."""
    tags = sorted({t for r in rows for t in r["failed"]})
    return (", ".join(tags) or "none").replace("|", "\\|")


# ----------------------------------------------------------------- section 1
def vortex_fractions(frames: pd.DataFrame, t_start: float) -> dict[str, Any]:
    """Of the frames in the measuring window (t >= t_start): the fraction with 0, 1, 2 and
    more vortices, and the median count."""
    w = frames[frames["time"] >= t_start - 1e-9]
    n = w["n_vortices"].to_numpy(float)
    if n.size == 0:
        return {"n_frames": 0, "f0": math.nan, "f1": math.nan, "f2": math.nan, "f3": math.nan,
                "n_vortices": math.nan}
    return {"n_frames": int(n.size), "f0": float(np.mean(n == 0)), "f1": float(np.mean(n == 1)),
            "f2": float(np.mean(n == 2)), "f3": float(np.mean(n >= 3)), "n_vortices": float(np.median(n))}


def rectangles(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    keys = [(aspect, seed) for aspect in (1, 2, 3) for seed in SEEDS]
    scenes = [scene(f"rect{a}-s{s}", {"box.Lx": 15.0 * a, "box.Ly": 15.0, "disks.seed": s,
                                      "output.dump_every": DUMP_EVERY}) for a, s in keys]
    jobs = [Job(sc, out / "runs" / sc.name) for sc in scenes]
    summaries = run_scenes(jobs, workers=workers, force=force, progress=progress)
    analyze([j.directory for j in jobs], out / "analysis", make_figures=False)
    rows = []
    for (aspect, seed), sc, s in zip(keys, scenes, summaries, strict=True):
        frames = pd.read_csv(out / "analysis" / sc.name / "frames.csv")
        t_start = s.get("t_start")
        rows.append({"aspect": aspect, "seed": seed, **_verdict(s),
                     **vortex_fractions(frames, math.nan if t_start is None else t_start)})
    lines = ["| aspect | seed | N | phase | order | En | frames with 0 / 1 / 2 / ≥3 vortices | median count "
             "| failed checks |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['aspect']} | {r['seed']} | {r['N']} | {r['phase']} | {_pm(r['order'], r['order_err'])} | "
                     f"{_pm(r['En'], r['En_err'])} | {r['f0']:.2f} / {r['f1']:.2f} / {r['f2']:.2f} / {r['f3']:.2f} "
                     f"({r['n_frames']}) | {r['n_vortices']:g} | {_checks([r])} |")
    lines += ["", "| aspect | abs(order), mean ± s.e. | En, mean ± s.e. | steady windows |", "|---|---|---|---|"]
    for aspect in (1, 2, 3):
        rs = [r for r in rows if r["aspect"] == aspect]
        o, e = seed_mean([r["abs_order"] for r in rs]), seed_mean([r["En"] for r in rs])
        lines.append(f"| {aspect} | {_pm(o['mean'], o['sem'])} | {_pm(e['mean'], e['sem'])} | "
                     f"{sum(bool(r['steady']) for r in rs)} of {len(rs)} |")
    return {"rows": rows, "markdown": "\n".join(lines) + "\n"}


# ----------------------------------------------------------------- section 2
def stream_measures(frames: Sequence[Any], dt_step: float, t_fit: float = 10.0) -> dict[str, Any]:
    """The stream of a periodic box from its dump frames: the polarisation |sum v| / sum |v|
    of the first and last frames, the first time it passes 0.99, the spread of the speeds
    in the last frame over their mean, and the slope of the mean speed from t_fit on."""
    t = np.array([f.step * dt_step for f in frames])
    pol, mean_speed = [], []
    for f in frames:
        sp = np.hypot(f.velocities[:, 0], f.velocities[:, 1])
        pol.append(float(np.hypot(*f.velocities.sum(axis=0)) / sp.sum()))
        mean_speed.append(float(sp.mean()))
    pol_a, ms = np.array(pol), np.array(mean_speed)
    last = np.hypot(frames[-1].velocities[:, 0], frames[-1].velocities[:, 1])
    late = t >= t_fit
    above = np.flatnonzero(pol_a > 0.99)
    return {"polarisation_first": float(pol_a[0]), "polarisation_last": float(pol_a[-1]),
            "t_polarised": float(t[above[0]]) if above.size else None,
            "speed_spread_last": float(last.std() / last.mean()),
            "speed_slope": float(np.polyfit(t[late], ms[late], 1)[0]) if late.sum() >= 2 else math.nan,
            "t_fit": t_fit}


def periodic(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    scenes = [scene(f"periodic-s{s}", {"box.walls": "periodic", "disks.seed": s, "output.dump_every": DUMP_EVERY},
                    run={"t_equil": 10.0, "t_measure": 40.0}) for s in SEEDS]
    jobs = [Job(sc, out / "runs" / sc.name) for sc in scenes]
    summaries = run_scenes(jobs, workers=workers, force=force, progress=progress)
    rows = []
    for sc, job, s in zip(scenes, jobs, summaries, strict=True):
        thermo = pd.read_parquet(job.directory / "thermo.parquet")
        at = {f"E_t{t:g}": float(thermo["E"].iloc[int(np.argmin(np.abs(thermo["time"].to_numpy() - t)))])
              for t in (1.0, 10.0, 20.0, 40.0, 50.0)}
        frames = list(iter_frames(job.directory / "dump.lammpstrj"))
        rows.append({"seed": sc.disks.seed, **_verdict(s), "phase_note": s.get("phase_note", ""), **at,
                     **stream_measures(frames, resolve_dt(sc))})
    lines = ["| seed | polarisation t = 0 → end | polarised (> 0.99) at t | speed spread / mean (end) | "
             "slope of the mean speed from t = 10 | E at t = 1, 10, 20, 40, 50 | order | phase | steady "
             "| failed checks |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        es = ", ".join(f"{r[f'E_t{t:g}']:.3g}" for t in (1.0, 10.0, 20.0, 40.0, 50.0))
        tp = "—" if r["t_polarised"] is None else f"{r['t_polarised']:.1f}"
        lines.append(f"| {r['seed']} | {r['polarisation_first']:.3f} → {r['polarisation_last']:.4f} | {tp} | "
                     f"{r['speed_spread_last']:.2g} | {r['speed_slope']:.4f} | {es} | "
                     f"{_pm(r['order'], r['order_err'])} | {r['phase']} | {r['steady']} | "
                     f"{_checks([r])} |")
    lines += ["", f"phase note: {rows[0]['phase_note']}", "", "warnings of seed 1:"]
    lines += [f"- {w}" for w in rows[0]["warnings"]]
    return {"rows": rows, "markdown": "\n".join(lines) + "\n"}


# ------------------------------------------------------------- sections 3, 4
def _drive_table(rows: Sequence[dict[str, Any]], key: str, label: str) -> str:
    """One row per (gamma, drive value): each seed's phase, order and En, the seeds' mean En."""
    lines = [f"| γ | {label} | phase per seed | order per seed | En per seed | En, mean ± s.e. | steady "
             "| failed checks |", "|---|---|---|---|---|---|---|---|"]
    groups: dict[tuple[float, Any], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["gamma"], r[key]), []).append(r)
    for (gamma, value), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["seed"])
        e = seed_mean([r["En"] for r in rs])
        shown = "off" if value is None else f"{value:g}"
        lines.append(f"| {gamma:g} | {shown} | {', '.join(r['phase'] for r in rs)} | "
                     f"{', '.join(_pm(r['order'], r['order_err']) for r in rs)} | "
                     f"{', '.join(_pm(r['En'], r['En_err']) for r in rs)} | {_pm(e['mean'], e['sem'])} | "
                     f"{sum(bool(r['steady']) for r in rs)} of {len(rs)} | {_checks(rs)} |")
    return "\n".join(lines) + "\n"


def _drive_runs(out: Path, keys: Sequence[tuple[float, int, float, float | None]], workers: int | None,
                force: bool, progress: Progress) -> list[dict[str, Any]]:
    scenes = [drive_scene(g, s, d, c) for g, s, d, c in keys]
    jobs = [Job(sc, out / "runs" / sc.name) for sc in scenes]
    summaries = run_scenes(jobs, workers=workers, force=force, progress=progress)
    return [{"gamma": g, "seed": s, "noise": d, "c_star": c, "name": sc.name, **_verdict(summ)}
            for (g, s, d, c), sc, summ in zip(keys, scenes, summaries, strict=True)]


def noise(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    keys = [(11.0, s, d, None) for d in NOISE_AT_11 for s in SEEDS]
    keys += [(g, s, d, None) for g, ds in NOISE_LARGE_GAMMA.items() for d in ds for s in SEEDS_LARGE_GAMMA]
    rows = _drive_runs(out, keys, workers, force, progress)
    return {"rows": rows, "markdown": _drive_table(rows, "noise", "D_r")}


def density(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    keys = [(11.0, s, 0.0, c) for c in C_STAR_AT_11 for s in SEEDS]
    keys += [(g, s, 0.0, c) for g in ONSET_GAMMA for c in ONSET_C_STAR for s in SEEDS_LARGE_GAMMA]
    rows = _drive_runs(out, keys, workers, force, progress)
    return {"rows": rows, "markdown": _drive_table(rows, "c_star", "C*")}


# ----------------------------------------------------- sections 3.1, 3.2, 4.1
def sweep_spec(which: str) -> Any:
    return sweep_from_dict({**copy.deepcopy(SWEEPS[which]), "base": copy.deepcopy(COMMON_SCENE)})


def drives(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    tables = {}
    for which in SWEEPS:
        # a sweep's --force reruns every step; a chain's directory is named by its identity and
        # a step of other code is rerun in place, so a sweep has nothing that force would replace
        res = run_sweep(sweep_spec(which), out / which, force=False, workers=workers, progress=progress is not None)
        if res.failures:  # the chains that ran are kept; a rerun resumes them
            f = res.failures[0]
            raise RunError(f"sweep {which}: {len(res.failures)} chain(s) failed, the first with: {f.failure}",
                           f.failed_dir)
        tables[which] = res.table
    # the phase diagram's shift along C: the shift sweep's packing fractions and the noise
    # sweep's own (C = 0.45) at the shift sweep's D_r
    shift_noise = SWEEPS["noise-shift"]["grid"]["drive.noise"]
    by_c: dict[float, pd.DataFrame] = {
        float(c): sub for c, sub in tables["noise-shift"].groupby("grid_C")}
    noise_t = tables["noise"]
    by_c[float(COMMON_SCENE["disks"]["C"])] = noise_t[noise_t["grid_noise"].isin(shift_noise)]
    result = write_drives(out, tables["noise"], tables["density"], shift=by_c)
    return {"result": result, "steps": {k: len(t) for k, t in tables.items()},
            "markdown": (out / "drives.md").read_text()}


def noise_stationary(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    table = explore_noise.run_all(out, workers=workers, force=force, progress=progress)
    legs = explore_noise.legs(table)
    means = explore_noise.step_means(table)
    return {"legs": legs, "steps": means.to_dict("records"), "n_runs": len(table),
            "markdown": explore_noise.markdown(legs, means)}


# -------------------------------------------------------------- sections 5.1, 6
def density_every(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    rows = ede.run_all(out, [1, 50, 100, 200], range(1, 9), force=force, workers=workers, progress=progress)
    records = ede.table(rows)
    return {"rows": rows, "table": records, "markdown": ede.markdown(records)}


def two_vortices(out: Path, workers: int | None, force: bool, progress: Progress) -> dict[str, Any]:
    result = run_exploration(out, progress=progress, force=force, workers=workers)
    # run_exploration writes results.json and results.md itself
    return {"own_files": True, "markdown": (out / "results.md").read_text(), "figures": result["figures"]}


RUNNERS: dict[str, Callable[[Path, int | None, bool, Progress], dict[str, Any]]] = {
    "rectangles": rectangles, "periodic": periodic, "noise": noise, "density": density, "drives": drives,
    "noise-stationary": noise_stationary, "density-every": density_every, "two-vortices": two_vortices,
}


#: why a number of an exploration's JSON is null
NOT_MEASURED = "not measured: too few runs or seeds give it"
#: an exploration's folder: one folder per section, and the page's record (selfprop.ownership)
EXPLORATION = Kind("exploration", lambda name: name in ("explore.json", "explore.md", *SECTIONS), first=SECTIONS)


def explore(out: str | Path, sections: Sequence[str] = SECTIONS, *, workers: int | None = None, force: bool = False,
            progress: Progress = None) -> dict[str, Any]:
    """Run the given sections into OUT/SECTION (module docstring); write OUT/explore.json and
    OUT/explore.md as each section is done. Sections an earlier call ran there are kept in
    both, each entry with the code hash, workers and load it ran under, so that a page
    made of several calls says so."""
    # checked before the output directory is made (the lock creates it)
    unknown = [s for s in sections if s not in RUNNERS]
    if unknown:
        raise SceneError("section", unknown[0], "is not an exploration", f"use one of {', '.join(SECTIONS)}")
    if workers is not None and workers < 1:
        raise SceneError("--workers", workers, "must be >= 1", "give e.g. --workers 2, or leave it out (one per core)")
    out = Path(out)
    workers = workers or os.cpu_count() or 1
    with owning(out, EXPLORATION, force=force), locked(out, "-o", "explore"):
        try:
            earlier = json.loads((out / "explore.json").read_text())["sections"]
        except (OSError, ValueError, KeyError, TypeError):
            earlier = {}
        record: dict[str, Any] = {"sections": {k: v for k, v in earlier.items() if k in RUNNERS}}
        t_call = time.perf_counter()
        for name in sections:
            load0, t0 = os.getloadavg()[0], time.perf_counter()
            res = RUNNERS[name](out / name, workers, force, progress)
            wall = time.perf_counter() - t0
            if not res.get("own_files"):
                (out / name).mkdir(parents=True, exist_ok=True)
                write_json(out / name / "results.json",
                           finite_or_null({k: v for k, v in res.items() if k != "markdown"}, {"*": NOT_MEASURED}))
                write_text(out / name / "results.md", res["markdown"])
            record["sections"][name] = {"wall_time_s": wall, "code_hash": code_hash(), "workers": workers,
                                        "loadavg_start": load0, "loadavg_end": os.getloadavg()[0],
                                        "results": f"{name}/results.json"}
            record["call_wall_time_s"] = time.perf_counter() - t_call
            _write_record(out, record)
            if progress is not None:
                progress(f"{name}: done in {wall:.0f} s")
    return record


def _write_record(out: Path, record: dict[str, Any]) -> None:
    """explore.json, and explore.md: every section's results.md under its wall time."""
    done = {k: record["sections"][k] for k in SECTIONS if k in record["sections"]}
    record["sections"] = done
    record["total_wall_time_s"] = sum(v["wall_time_s"] for v in done.values())
    write_json(out / "explore.json", finite_or_null(record, {"*": NOT_MEASURED}))
    hashes = {v["code_hash"] for v in done.values()}
    head = (f"# selfprop explore: {len(done)} sections, {record['total_wall_time_s']:.0f} s in all"
            + ("" if len(hashes) == 1 else f" (from {len(hashes)} versions of the code: see explore.json)") + "\n")
    parts = [head]
    for name, v in done.items():
        path = out / name / "results.md"
        text = path.read_text() if path.is_file() else "(results.md is missing)\n"
        parts.append(f"## {name}: {v['wall_time_s']:.0f} s, {v['workers']} workers, load average "
                     f"{v['loadavg_start']:.1f} → {v['loadavg_end']:.1f}\n\n{text}")
    write_text(out / "explore.md", "\n".join(parts))
