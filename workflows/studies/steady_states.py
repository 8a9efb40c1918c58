"""Steady states of the accuracy study: the long runs with their energy balance and cost,
and the paired runs whose per-seed differences to the finest step give each time step's
bias of E, <|M|> and the contact number (the second part of
workflows/studies/accuracy.py's study; also the stiffness study's runs)."""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop import mapping
from selfprop.analysis.balance import energy_balance
from selfprop.analysis.summary import Summary
from selfprop.analysis.verdict import exclusion_note, judge_table
from selfprop.deck import render_deck
from selfprop.errors import RunError
from selfprop.files import NULL_REASONS, finite_or_null, write_json
from selfprop.layout import LOG_NAME
from selfprop.provenance import identity, physics_of, scene_identity
from selfprop.rundir import RunDir, run_files
from selfprop.scene import Scene, scene_from_dict
from selfprop.timing import Case, interleave, loop_time, median
from selfprop.workflows.runs import run_in, run_scene
from selfprop.workflows.studies.accuracy_config import FULL, StatePoint, StudyConfig


# --------------------------------------------------------------- steady states
def state_scene(sp: StatePoint, integrator: str, k: float, cfg: StudyConfig = FULL) -> Scene:
    """The long run of a state point, with the scene defaults for thermo and power
    sampling (so its loop time is what a user's run costs), ending in a restart file."""
    scene = scene_from_dict({
        "name": f"{sp.name}-{integrator}-k{k:g}",
        "box": {"L": sp.L},
        "disks": {"C": sp.C, "R": cfg.R, "seed": cfg.seed},
        "contact": {"Y": cfg.Y, "gamma": sp.gamma},
        "drive": {"a": sp.a},
        "run": {"dt": f"tc/{k:g}", "t_equil": cfg.t_equil, "t_measure": cfg.t_measure,
                "integrator": integrator},
    })
    # the restart file must fall on the last step, and restart_every on a thermo step:
    # round the run to whole thermo intervals (a change of < thermo_every/2 steps)
    dt, every = _dt(scene), scene.run.thermo_every
    n_equil = round(cfg.t_equil / dt)
    n_total = every * max(1, round((n_equil + round(cfg.t_measure / dt)) / every))
    return scene.with_updates({"run.t_measure": (n_total - n_equil) * dt, "output.restart_every": n_total})


def _dt(scene: Scene) -> float:
    return mapping.to_lammps(scene).dt


def balance_scene(scene: Scene, k: float, cfg: StudyConfig = FULL) -> Scene:
    """The continuation that measures the energy balance: every step sampled, so that
    E(end) - E(start) = int (P_in - P_diss) dt holds up to the integrator's own error
    (sampling every 10th step would add a noise of ~0.5 % of the throughput)."""
    return scene.with_updates({
        "run.t_equil": 0.0, "run.t_measure": cfg.t_balance, "run.sample_every": 1,
        "run.thermo_every": max(1, round(k * cfg.balance_rows_per_tc)), "output.restart_every": 0,
    })


def balance_residual(df: pd.DataFrame, n_blocks: int = 5) -> tuple[float, float]:
    """Energy-balance residual of a run sampled every step, and its standard error from
    n_blocks consecutive blocks (the per-collision errors are independent between blocks)."""
    total = energy_balance(df)
    edges = np.linspace(df["time"].iloc[0], df["time"].iloc[-1], n_blocks + 1)
    parts = []
    for lo, hi in itertools.pairwise(edges):
        blk = df[(df["time"] >= lo - 1e-12) & (df["time"] <= hi + 1e-12)]
        if len(blk) >= 2:
            parts.append(energy_balance(blk).residual)
    sig = float(np.std(parts, ddof=1) / math.sqrt(len(parts))) if len(parts) > 1 else math.nan
    return total.residual, sig


def continuation(start_dir: Path, start_summary: Summary, scene: Scene, directory: Path) -> Path:
    """Run ``scene`` from start_dir's final restart file in a run directory of its own,
    whose identity names the run it continues; reused when finished. Returns its path."""
    rd = RunDir(directory, identity({"scene": physics_of(scene), "continues": start_summary["identity"]}),
                writes=run_files(scene, csv=False))
    if rd.check() is None:
        start = str((start_dir / "restart.a").resolve())
        run_in(rd, scene, restart_in=start, csv=False, scene_extra={"continues_from": start})
    return rd.path


def run_state_point(sp: StatePoint, integrator: str, k: float, directory: str | Path,
                    cfg: StudyConfig = FULL) -> dict[str, Any]:
    """The long run (E, <|M|>, cost) and its balance continuation; reused when directory
    already holds them (selfprop.rundir: the same identity, finished); one table row."""
    scene = state_scene(sp, integrator, k, cfg)
    d = Path(directory)
    summary = run_scene(scene, d)
    df = pd.read_parquet(d / "thermo.parquet")
    loop = loop_time(d / LOG_NAME)
    t_total = float(df["time"].iloc[-1] - df["time"].iloc[0])

    # a run directory of its own beside the long run's
    bal = continuation(d, summary, balance_scene(scene, k, cfg), d.with_name(d.name + "-balance"))
    balance, balance_sig = balance_residual(pd.read_parquet(bal / "thermo.parquet"))
    return {
        "state": sp.name, "integrator": integrator, "k": k, "dt": _dt(scene),
        "N": scene.N, "gamma": sp.gamma,
        "E": summary["E"], "E_sig": summary["E_err"],
        "abs_M": summary["abs_M"], "abs_M_sig": summary["abs_M_err"],
        "max_overlap": summary["max_overlap"],
        "balance": balance, "balance_sig": balance_sig,
        "loop_s": loop, "t_total": t_total,
    }


COST_COLUMNS = ("cost_per_time", "cost_per_time_lo", "cost_per_time_hi", "cost_per_disk_time")


def measure_costs(runs: dict[str, tuple[Scene, Path]], directory: Path, cfg: StudyConfig = FULL,
                  ) -> dict[str, dict[str, float]]:
    """CPU seconds of LAMMPS's loop per simulated time unit of each long run's deck (the
    production deck: thermo, sampling and guards as a user's run has them), continued
    from the run's final state (DIR/restart.a) for cfg.cost_steps steps, one process
    per run, cfg.cost_repeats rounds interleaved (:func:`selfprop.timing.interleave`):
    the median and the range of the repeats, per time unit and per disk and time unit.
    Reused from directory/cost.json while every run's identity and the settings match."""
    directory.mkdir(parents=True, exist_ok=True)
    key = {"runs": {name: scene_identity(scene) for name, (scene, _) in sorted(runs.items())},
           "steps": cfg.cost_steps, "repeats": cfg.cost_repeats}
    cache = directory / "cost.json"
    if cache.exists():
        stored = json.loads(cache.read_text())
        if stored.get("key") == key:
            # a cost no timing gave is null there (strict JSON), NaN here as when it was measured
            return {name: {k: math.nan if v is None else v for k, v in c.items() if k != NULL_REASONS}
                    for name, c in stored["costs"].items()}
    cases = []
    for name, (scene, run_dir) in runs.items():
        d = directory / name
        d.mkdir(exist_ok=True)
        timed = scene.with_updates({"output.restart_every": 0})
        restart = os.path.relpath(run_dir / "restart.a", d)
        (d / "in.lmp").write_text(render_deck(timed, restart_file=restart, n_steps=cfg.cost_steps))
        cases.append(Case(name, d))
    times = interleave(cases, cfg.cost_repeats)
    costs = {}
    for name, (scene, _) in runs.items():
        per_time = [t.cpu_s / (t.steps * _dt(scene)) for t in times[name]]
        finite = [c for c in per_time if math.isfinite(c)] or [math.nan]
        costs[name] = {"cost_per_time": median(per_time), "cost_per_time_lo": min(finite),
                       "cost_per_time_hi": max(finite), "cost_per_disk_time": median(per_time) / scene.N}
    write_json(cache, finite_or_null({"key": key, "costs": costs}, {"*": "no repeat of this timing was finite"}))
    return costs


def compare_to_reference(states: pd.DataFrame) -> pd.DataFrame:
    """Relative errors of E and <|M|> against the inverse-variance mean of the finest-dt
    runs (one per integrator) of each state point, with one-sigma errors."""
    out = states.copy()
    for name, grp in states.groupby("state"):
        finest = grp[grp["k"] == grp["k"].max()]
        for q in ("E", "abs_M"):
            w = 1.0 / finest[f"{q}_sig"].to_numpy() ** 2
            ref = float(np.sum(w * finest[q].to_numpy()) / np.sum(w))
            ref_sig = float(1.0 / math.sqrt(np.sum(w)))
            idx = out["state"] == name
            out.loc[idx, f"{q}_ref"] = ref
            out.loc[idx, f"{q}_err"] = out.loc[idx, q] / ref - 1.0
            out.loc[idx, f"{q}_err_sig"] = np.sqrt(out.loc[idx, f"{q}_sig"] ** 2 + ref_sig**2) / ref
    return out


# ------------------------------------------------------------------ paired runs
#: what the paired runs compare: name -> (thermo column, take its modulus)
PAIRED_QUANTITIES: dict[str, tuple[str, bool]] = {
    "E": ("E", False), "abs_M": ("M", True), "n_contacts": ("n_contacts", False),
}
#: the error a stated bias must reach; beyond it the tables give a 2-sigma upper bound
PAIRED_TARGET = 0.003


def paired_start_scene(sp: StatePoint, integrator: str, seed: int, cfg: StudyConfig = FULL) -> Scene:
    """One seed's equilibration, shared by every continuation of the seed: the state point
    at dt = t_c/paired_k_equil for t_equil + paired_t_start, ending in a restart file."""
    return state_scene(sp, integrator, cfg.paired_k_equil, replace(cfg, seed=seed, t_measure=cfg.paired_t_start))


def paired_scene(start: Scene, updates: dict[str, Any], k: float, cfg: StudyConfig = FULL) -> Scene:
    """A continuation of ``start`` with ``updates`` (its dt given as t_c/k), one thermo row
    and one power sample per undamped contact time, so that every variant's window holds
    the same number of rows."""
    every = max(1, round(k))
    return start.with_updates({
        **updates, "run.dt": f"tc/{k:g}", "run.t_equil": 0.0,
        "run.t_measure": cfg.paired_t_skip + cfg.paired_t_window,
        "run.thermo_every": every, "run.sample_every": every, "output.restart_every": 0,
    })


def paired_window(df: pd.DataFrame, cfg: StudyConfig = FULL) -> dict[str, Any]:
    """The averages of :data:`PAIRED_QUANTITIES` over a continuation's window, with that
    window's verdict (analysis/verdict.py)."""
    t = df["time"].to_numpy(float) - float(df["time"].iloc[0])
    eps = 1e-9 * max(1.0, cfg.paired_t_skip + cfg.paired_t_window)
    w = df[(t >= cfg.paired_t_skip - eps) & (t <= cfg.paired_t_skip + cfg.paired_t_window + eps)]
    out: dict[str, Any] = {}
    for name, (col, modulus) in PAIRED_QUANTITIES.items():
        x = w[col].to_numpy(float)
        out[name] = float(np.mean(np.abs(x) if modulus else x))
    out.update(judge_table(w).to_dict())
    out["n_rows"] = len(w)
    return out


def run_paired(sp: StatePoint, integrator: str, seed: int, variants: dict[Any, tuple[dict[str, Any], float]],
               directory: Path, cfg: StudyConfig = FULL) -> list[dict[str, Any]]:
    """One seed of a paired comparison: equilibrate (:func:`paired_start_scene`), then
    continue the same restart once per variant, ``variants[v] = (scene updates, k)``.
    One row per variant: the window averages, their verdict and the loop time."""
    start = paired_start_scene(sp, integrator, seed, cfg)
    start_dir = directory / "start"
    summary = run_scene(start, start_dir)
    rows = []
    for v, (updates, k) in variants.items():
        scene = paired_scene(start, updates, k, cfg)
        row = {"state": sp.name, "integrator": integrator, "seed": seed, "variant": v, "dt": _dt(scene),
               "start_steady": bool(summary.get("steady", False))}
        try:
            d = continuation(start_dir, summary, scene, directory / f"v{v:g}")
        except RunError as exc:  # a guard stopped it (too soft for this state): no window, say why
            row.update({name: math.nan for name in PAIRED_QUANTITIES})
            row.update({"steady": False, "warnings": [str(exc).splitlines()[0]], "failed": ["run"], "n_rows": 0,
                        "loop_s": math.nan})
            rows.append(row)
            continue
        row.update(paired_window(pd.read_parquet(d / "thermo.parquet"), cfg))
        row["loop_s"] = loop_time(d / LOG_NAME)
        rows.append(row)
    return rows


def paired_bias(values: pd.DataFrame, group: list[str], variant: str, quantities: Iterable[str],
                ref: Any = None) -> pd.DataFrame:
    """The bias of each variant against a reference variant, from paired runs.

    ``values`` holds one row per (seed, *group, variant) with each quantity's window
    average. Per seed, d = q(variant) / q(ref) - 1 compares two runs from the same initial
    state, so the part of the noise the two share cancels; the bias is the mean of d over
    seeds and its error the standard error of that mean (seeds are independent). The
    reference is ``ref``, or the largest variant of each group. ``{q}_unpaired_sig`` is
    the error the same runs give when their seed means are compared unpaired: the ratio of
    the two says what the pairing bought. ``steady`` holds when every window compared is
    steady; ``failed`` counts the tags of those that are not."""
    rows = []
    for key, grp in values.groupby(group):
        key = key if isinstance(key, tuple) else (key,)
        r = grp[variant].max() if ref is None else ref
        base = grp[grp[variant] == r].set_index("seed")
        for v, sub in grp.groupby(variant):
            sub = sub.set_index("seed")
            seeds = sub.index.intersection(base.index)
            n = len(seeds)
            row: dict[str, Any] = dict(zip(group, key, strict=True))
            row.update({variant: v, "ref": r, "n_seeds": n})
            for q in quantities:
                x, x0 = sub.loc[seeds, q].to_numpy(float), base.loc[seeds, q].to_numpy(float)
                ok = np.isfinite(x) & np.isfinite(x0)  # a run a guard stopped has no window
                x, x0 = x[ok], x0[ok]
                n = int(ok.sum())
                d = x / x0 - 1.0
                row[f"{q}_bias"] = float(np.mean(d)) if n else math.nan
                row[f"{q}_bias_sig"] = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
                row[f"{q}_unpaired_sig"] = (float(math.sqrt((np.var(x, ddof=1) + np.var(x0, ddof=1)) / n)
                                                  / np.mean(x0)) if n > 1 else math.nan)
            if "steady" in grp:
                flags = [*sub.loc[seeds, "steady"], *base.loc[seeds, "steady"]]
                row["steady"] = bool(all(flags))
                tags = [tuple(f) for f in [*sub.loc[seeds, "failed"], *base.loc[seeds, "failed"]]]
                row["failed"] = exclusion_note(tags)
            rows.append(row)
    return pd.DataFrame(rows)


def paired_divergence(directory: Path, quantity: str = "E", bin_width: float = 0.25) -> pd.DataFrame:
    """How fast paired continuations come apart: per (state, integrator, k) and time bin
    since the common restart, the rms over seeds of q_k(t)/q_ref(t) - 1 (q_k interpolated
    onto the reference's rows), beside sqrt(2) times the reference's relative standard
    deviation, the level two independent runs reach. Read from the run directories that
    :func:`run_study` leaves under directory/paired."""
    col, modulus = PAIRED_QUANTITIES[quantity]
    rows = []
    for seed_dir in sorted((directory / "paired").iterdir()):
        state, integrator, _ = seed_dir.name.rsplit("-", 2)
        runs = {float(d.name[1:]): d for d in seed_dir.iterdir() if d.name.startswith("v")
                and (d / "thermo.parquet").exists()}
        if not runs:
            continue
        ref = max(runs)
        tables = {k: pd.read_parquet(d / "thermo.parquet") for k, d in runs.items()}
        t_ref = tables[ref]["time"].to_numpy(float) - float(tables[ref]["time"].iloc[0])
        x_ref = tables[ref][col].to_numpy(float)
        x_ref = np.abs(x_ref) if modulus else x_ref
        for k, df in tables.items():
            if k == ref:
                continue
            t = df["time"].to_numpy(float) - float(df["time"].iloc[0])
            x = df[col].to_numpy(float)
            x = np.interp(t_ref, t, np.abs(x) if modulus else x)
            d = x / x_ref - 1.0
            b = np.floor(t_ref / bin_width).astype(int)
            for i in np.unique(b):
                rows.append({"state": state, "integrator": integrator, "k": k, "seed": seed_dir.name,
                             "t": (i + 0.5) * bin_width, "d2": float(np.mean(d[b == i] ** 2)),
                             "level2": 2.0 * float(np.var(x_ref) / np.mean(x_ref) ** 2)})
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    g = df.groupby(["state", "integrator", "k", "t"])
    out = pd.DataFrame({"rms": np.sqrt(g["d2"].mean()), "independent": np.sqrt(g["level2"].mean()),
                        "n_seeds": g["seed"].nunique()}).reset_index()
    return out


def pct(x: float, signed: bool = True) -> str:
    sign = "+" if signed else ""
    return f"{100 * x:{sign}.2g}" if abs(x) >= 1e-3 else f"{100 * x:{sign}.1e}"


def bias_bound(bias: float, sig: float, target: float) -> str:
    """'+0.12 ± 0.05' where the error meets target or the bias is resolved (above 3 sigma),
    else '< 0.4 (2σ)': an upper bound on |b|; 'ref' for the reference itself."""
    if bias == 0 and sig == 0:
        return "ref"
    if not math.isfinite(sig):
        return "n/a"
    if sig <= target or abs(bias) > 3 * sig:
        return f"{pct(bias)} ± {100 * sig:.2g}"
    return f"< {100 * (abs(bias) + 2 * sig):.2g} (2σ)"


