"""The accuracy-cost study behind the default time step (``selfprop accuracy``).

For dt = t_c/k (t_c = pi/sqrt(2Y), the undamped pair contact time) and each integrator
(LAMMPS velocity-Verlet, ``fix gear3``) it measures

* binary collisions, disk-disk and disk-wall, at several gamma: restitution e,
  dissipation d = 1 - e and contact time t_c against :mod:`selfprop.mapping`'s analytic
  values. Each collision is repeated at ``n_phases`` start times spread uniformly over
  one step, because a contact switches its force on and off between steps: the error of
  one collision has a part of first order in dt whose sign depends on that phase, and
  which averages out over the random phases of a gas. The *bias* (mean over phases) is
  what shifts steady states; the *spread* (largest single error) is reported too.
  e is read from the velocities after separation, t_c from the free flights before and
  after the contact extrapolated to the touching distance, so neither needs
  interpolation between steps.
* steady states (a disordered gas and a vortex): the bias of E, <|M|> and the mean
  number of contacts from paired runs (:func:`run_paired`, :func:`paired_bias`): each
  seed's equilibrated state continued at every k, the difference to the finest k taken
  per seed, its mean and standard error over seeds, so that the error is the seed
  scatter of the difference and noise is not mistaken for bias. The long runs' absolute
  levels against the inverse-variance mean of the finest runs stay in states.csv
  (:func:`compare_to_reference`);
* the energy-balance residual (injected - dissipated - dE) / throughput of a short
  continuation (from the long run's restart file) sampled at every step, with its error;
* cost: the CPU time of LAMMPS's loop per simulated time unit (and per disk and time
  unit) of each long run's deck, continued from its final state for ``cost_steps``
  steps, ``cost_repeats`` times interleaved with every other deck of the study
  (:func:`measure_costs`): the median, with the range of the repeats. Timed apart from
  the long runs, which share the machine with each other (``--jobs``), so that cost
  doubles when the step count doubles and not when a neighbour starts.

:func:`dt_rule` picks, per integrator, the cheapest k whose deterministic errors
(collision biases, energy balance) are below the tolerance and whose steady-state
averages are not significantly above it (|err| - 2 sigma < tol), for that k and every
finer one.

The study's plan is workflows/studies/accuracy_config.py, its collisions
workflows/studies/collisions.py and its steady states workflows/studies/steady_states.py;
the stiffness at fixed restitution is a study of its own (workflows/studies/stiffness.py,
``selfprop accuracy --stiffness``).
"""


from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.verdict import exclusion_note
from selfprop.files import finite_or_null, write_json
from selfprop.ownership import Kind, owning
from selfprop.scene import tc_undamped
from selfprop.workflows.studies.accuracy_config import FULL, StatePoint, StudyConfig
from selfprop.workflows.studies.collisions import collision_summary, measure_collisions
from selfprop.workflows.studies.steady_states import (
    COST_COLUMNS,
    PAIRED_QUANTITIES,
    PAIRED_TARGET,
    bias_bound,
    compare_to_reference,
    measure_costs,
    paired_bias,
    paired_divergence,
    pct,
    run_paired,
    run_state_point,
    state_scene,
)


# ----------------------------------------------------------------- the table
def study_table(coll: pd.DataFrame, states: pd.DataFrame, paired: pd.DataFrame, Y: float) -> pd.DataFrame:
    """One row per (integrator, k): collision errors, steady-state biases from the paired
    runs (``{state}_{q}_err`` and ``_err_sig``, against the finest k of the same integrator),
    the energy balance and overlap of the long runs, cost."""
    table = collision_summary(coll)
    for name, grp in paired.rename(columns={"variant": "k"}).groupby("state"):
        cols = grp.set_index(["integrator", "k"])
        renamed = {"steady": "steady", "failed": "failed"}
        for q in PAIRED_QUANTITIES:
            renamed.update({f"{q}_bias": f"{q}_err", f"{q}_bias_sig": f"{q}_err_sig",
                            f"{q}_unpaired_sig": f"{q}_unpaired_sig"})
        cols = cols[list(renamed)].rename(columns=renamed).add_prefix(f"{name}_")
        table = table.join(cols, on=["integrator", "k"])
    for name, grp in states.groupby("state"):
        cols = grp.set_index(["integrator", "k"])[["balance", "balance_sig", "max_overlap"]].add_prefix(f"{name}_")
        table = table.join(cols, on=["integrator", "k"])
    cost = states.groupby(["integrator", "k"])[list(COST_COLUMNS)].mean()
    table = table.join(cost, on=["integrator", "k"])
    table.insert(2, "dt", [tc_undamped(Y) / k for k in table["k"]])
    return table.sort_values(["integrator", "k"]).reset_index(drop=True)


def _checks(row: pd.Series, states: Iterable[StatePoint], tol: float) -> dict[str, bool]:
    """Which of a row's errors meet the tolerance. Deterministic ones (collisions, the
    every-step energy balance) by their value; noisy steady-state averages by not being
    significantly above it (|err| - 2 sigma < tol), so that noise is not taken for bias."""
    ok = {
        "collision e": row["bias_err_e"] < tol,
        "collision t_c": row["bias_err_tc"] < tol,
    }
    for sp in states:
        s = sp.name
        for q in ("E", "abs_M") if sp.ordered else ("E",):
            ok[f"{s} {q}"] = abs(row[f"{s}_{q}_err"]) - 2 * row[f"{s}_{q}_err_sig"] < tol
        ok[f"{s} balance"] = abs(row[f"{s}_balance"]) < tol
    return ok


def dt_rule(table: pd.DataFrame, states: Iterable[StatePoint], tol: float) -> dict[str, dict[str, Any]]:
    """Per integrator: the cheapest k that meets every check, as every finer k does."""
    states = list(states)
    rule: dict[str, dict[str, Any]] = {}
    for integ, grp in table.groupby("integrator"):
        grp = grp.sort_values("k", ascending=False)
        best: dict[str, Any] | None = None
        for _, row in grp.iterrows():
            checks = _checks(row, states, tol)
            if not all(checks.values()):
                failed = [name for name, good in checks.items() if not good]
                if best is not None:
                    best["coarser_fails"] = failed
                break
            best = {"k": int(row["k"]), "dt": float(row["dt"]),
                    "cost_per_disk_time": float(row["cost_per_disk_time"]), "coarser_fails": []}
        rule[str(integ)] = best if best is not None else {"k": None}
    return rule


# ------------------------------------------------------------------- outputs
def markdown_table(table: pd.DataFrame, states: list[str]) -> str:
    head = ["integrator", "k", "dt", "\\|e bias\\| %", "\\|t_c bias\\| %", "\\|e\\| worst %"]
    for s in states:
        head += [f"E {s} %", f"<\\|M\\|> {s} %", f"contacts {s} %", f"balance {s} %"]
    head += ["s / time unit", "µs / (disk·time)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in table.iterrows():
        # collision columns are magnitudes (largest over gamma and disk-disk/disk-wall)
        cells = [str(r["integrator"]), f"{r['k']:g}", f"{r['dt']:.3g}", pct(r["bias_err_e"], False),
                 pct(r["bias_err_tc"], False), pct(r["max_err_e"], False)]
        for s in states:
            for q in PAIRED_QUANTITIES:
                cells.append(bias_bound(r[f"{s}_{q}_err"], r[f"{s}_{q}_err_sig"], PAIRED_TARGET))
            cells.append(f"{pct(r[f'{s}_balance'])} ± {100 * r[f'{s}_balance_sig']:.2g}")
        cells += [f"{r['cost_per_time']:.3g} ({r['cost_per_time_lo']:.3g}–{r['cost_per_time_hi']:.3g})",
                  f"{1e6 * r['cost_per_disk_time']:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(table: pd.DataFrame, states: list[StatePoint], path: Path, tol: float) -> None:
    """Error against cost, log-log: one panel for the collisions, one per state point
    (<|M|> only where it is an order parameter), one for the energy balance."""
    from matplotlib.figure import Figure  # a figure of its own: the caller's backend is left alone

    Series = list[tuple[str, str, str | None]]
    panels: list[tuple[str, Series, float]] = [
        ("binary collisions: bias over contact phases", [("bias_err_e", "e", None), ("bias_err_tc", "t_c", None)],
         1e-8),
    ]
    for sp in states:
        series: Series = [(f"{sp.name}_E_err", "E", f"{sp.name}_E_err_sig")]
        if sp.ordered:
            series.append((f"{sp.name}_abs_M_err", "<|M|>", f"{sp.name}_abs_M_err_sig"))
        panels.append((f"'{sp.name}' (gamma = {sp.gamma:g}): paired bias vs the finest k, ± 1 SE over seeds",
                       series, 1e-4))
    panels.append(("energy-balance residual (injected - dissipated - dE) / throughput",
                   [(f"{sp.name}_balance", sp.name, f"{sp.name}_balance_sig") for sp in states], 1e-5))
    ncol = 2
    nrow = math.ceil(len(panels) / ncol)
    fig = Figure(figsize=(11, 4.2 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    styles = {"verlet": ("C0", "o"), "gear3": ("C3", "s")}
    linestyles = ["-", "--", ":"]
    for ax, (title, series, floor) in zip(axes.flat, panels, strict=False):
        for integ, grp in table.groupby("integrator"):
            color, marker = styles.get(str(integ), ("k", "^"))
            grp = grp.sort_values("k")
            x = 1e6 * grp["cost_per_disk_time"].to_numpy()
            # the range of the interleaved repeats, per disk as x
            scale = x / grp["cost_per_time"].to_numpy()
            xerr = [x - scale * grp["cost_per_time_lo"].to_numpy(), scale * grp["cost_per_time_hi"].to_numpy() - x]
            for (col, label, sig), ls in zip(series, linestyles, strict=False):
                y = np.maximum(np.abs(grp[col].to_numpy()), floor)
                if sig is not None:
                    s_ = grp[sig].to_numpy()
                    # the reference against itself is no point of the curve
                    y = np.where((grp[col].to_numpy() == 0) & (s_ == 0), np.nan, y)
                    lower = y - np.maximum(y - s_, floor)
                    ax.errorbar(x, y, xerr=xerr, yerr=[lower, s_], color=color, marker=marker, ls=ls, ms=4,
                                capsize=2, label=f"{integ} {label}")
                else:
                    ax.errorbar(x, y, xerr=xerr, color=color, marker=marker, ls=ls, ms=4, capsize=2,
                                label=f"{integ} {label}")
                if ls == "-":
                    for xi, yi, k in zip(x, y, grp["k"], strict=True):
                        ax.annotate(f"{k:g}", (xi, yi), textcoords="offset points", xytext=(4, 3), fontsize=7,
                                    color=color)
        ax.axhline(tol, color="grey", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("cost: µs of loop CPU time per disk per time unit (bars: range of repeats)")
        ax.set_ylabel("|relative error|")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"dt = t_c/k (labels: k); dashed grey line: {100 * tol:g} %", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


# ------------------------------------------------------------------ the study
@dataclass
class StudyResult:
    directory: Path
    table: pd.DataFrame
    collisions: pd.DataFrame
    states: pd.DataFrame
    rule: dict[str, dict[str, Any]]
    config: StudyConfig
    wall_s: float = 0.0
    files: dict[str, Path] = field(default_factory=dict)


def rule_text(rule: dict[str, dict[str, Any]], tol: float) -> str:
    lines = []
    for integ, r in rule.items():
        if r.get("k") is None:
            lines.append(f"{integ}: no dt of the study meets {100 * tol:g} %")
        else:
            more = f" (the next coarser k fails on: {', '.join(r['coarser_fails'])})" if r["coarser_fails"] else ""
            lines.append(f"{integ}: dt = tc/{r['k']} = {r['dt']:.3g} is the cheapest with every error "
                         f"below {100 * tol:g} %{more}")
    return "\n".join(lines)


#: the accuracy study's folder, which the stiffness study shares (selfprop.ownership)
ACCURACY_FOLDERS = ("collisions", "states", "cost", "paired", "transition")
ACCURACY = Kind("accuracy study", lambda name: name in (
    *ACCURACY_FOLDERS, "accuracy.csv", "accuracy.md", "accuracy.png", "accuracy.pdf", "collisions.csv",
    "states.csv", "paired.csv", "paired_runs.csv", "paired_divergence.csv", "accuracy.json", "stiffness.csv",
    "stiffness_runs.csv", "transition.csv", "transition_bracket.csv", "hard_disk_fit.csv", "stiffness.md"),
    first=ACCURACY_FOLDERS)


def run_study(directory: str | Path, cfg: StudyConfig = FULL, *, jobs: int = 1,
              progress: Callable[[str], None] | None = None, force: bool = False) -> StudyResult:
    """Run (or reuse) every simulation of the study and write its outputs to directory:
    accuracy.csv, accuracy.md, accuracy.png, collisions.csv, states.csv, paired.csv,
    paired_runs.csv, paired_divergence.csv, accuracy.json. Files selfprop did not write
    there are refused unless ``force``, and kept with it."""
    out = Path(directory)
    with owning(out, ACCURACY, force=force):
        return _run_study(out, cfg, jobs=jobs, progress=progress)


def _run_study(out: Path, cfg: StudyConfig, *, jobs: int, progress: Callable[[str], None] | None) -> StudyResult:
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()

    coll_rows: list[dict[str, Any]] = []
    for integ in cfg.integrators:
        for k in cfg.k_values:
            for g in cfg.collision_gammas:
                coll_rows += measure_collisions(integ, k, g, out / "collisions" / f"{integ}-k{k:g}-g{g:g}", cfg)
        say(f"collisions done: {integ}")
    coll = pd.DataFrame(coll_rows)

    tasks = [(sp, integ, k) for sp in cfg.state_points for integ in cfg.integrators for k in cfg.k_values]

    def one(task: tuple[StatePoint, str, int]) -> dict[str, Any]:
        sp, integ, k = task
        row = run_state_point(sp, integ, k, out / "states" / f"{sp.name}-{integ}-k{k:g}", cfg)
        say(f"{sp.name} {integ} k={k:g}: E = {row['E']:.5g} ± {row['E_sig']:.2g}, "
            f"<|M|> = {row['abs_M']:.4g} ± {row['abs_M_sig']:.2g} ({row['loop_s']:.1f} s)")
        return row

    # longest runs first, so that parallel jobs finish together
    tasks.sort(key=lambda t: -t[2])
    if jobs > 1:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            state_rows = list(pool.map(one, tasks))
    else:
        state_rows = [one(t) for t in tasks]
    say(f"timing: {len(tasks)} decks, {cfg.cost_repeats} interleaved repeats of {cfg.cost_steps} steps")
    runs = {f"{sp.name}-{integ}-k{k:g}": (state_scene(sp, integ, k, cfg), out / "states" / f"{sp.name}-{integ}-k{k:g}")
            for sp, integ, k in tasks}
    costs = measure_costs(runs, out / "cost", cfg)
    for row in state_rows:
        row.update(costs[f"{row['state']}-{row['integrator']}-k{row['k']:g}"])
    states = compare_to_reference(pd.DataFrame(state_rows))

    variants: dict[Any, tuple[dict[str, Any], float]] = {k: ({}, k) for k in cfg.k_values}
    seeds = [(sp, integ, seed) for sp in cfg.state_points for integ in cfg.integrators for seed in cfg.paired_seeds]

    def pair(task: tuple[StatePoint, str, int]) -> list[dict[str, Any]]:
        sp, integ, seed = task
        rows = run_paired(sp, integ, seed, variants, out / "paired" / f"{sp.name}-{integ}-s{seed}", cfg)
        say(f"paired {sp.name} {integ} seed {seed}: " + ", ".join(f"k={r['variant']:g} E={r['E']:.5g}" for r in rows))
        return rows

    if jobs > 1:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            paired_rows = [r for rows in pool.map(pair, seeds) for r in rows]
    else:
        paired_rows = [r for task in seeds for r in pair(task)]
    paired_values = pd.DataFrame(paired_rows)
    paired = paired_bias(paired_values, ["state", "integrator"], "variant", PAIRED_QUANTITIES)

    names = [sp.name for sp in cfg.state_points]
    table = study_table(coll, states, paired, cfg.Y)
    rule = dt_rule(table, cfg.state_points, cfg.tolerance)
    files = {
        "table_csv": out / "accuracy.csv",
        "table_md": out / "accuracy.md",
        "plot": out / "accuracy.png",
        "collisions": out / "collisions.csv",
        "states": out / "states.csv",
        "paired": out / "paired.csv",
        "paired_runs": out / "paired_runs.csv",
        "divergence": out / "paired_divergence.csv",
        "json": out / "accuracy.json",
    }
    table.to_csv(files["table_csv"], index=False)
    coll.to_csv(files["collisions"], index=False)
    states.to_csv(files["states"], index=False)
    paired.to_csv(files["paired"], index=False)
    paired_values.to_csv(files["paired_runs"], index=False)
    paired_divergence(out).to_csv(files["divergence"], index=False)
    text = rule_text(rule, cfg.tolerance)
    n_bad = int((~paired_values["steady"].astype(bool)).sum())
    files["table_md"].write_text(
        "# Accuracy and cost of the time step\n\n"
        f"dt = t_c/k, t_c = pi/sqrt(2Y) = {tc_undamped(cfg.Y):.4g} (Y = {cfg.Y:g}). Errors relative, in %; "
        f"steady-state columns: bias against the finest k of the same integrator from {len(cfg.paired_seeds)} "
        f"paired seeds (window {cfg.paired_t_skip:g} to {cfg.paired_t_skip + cfg.paired_t_window:g} after a "
        f"common restart), ± one standard error over seeds, or a 2σ upper bound where that error is above "
        f"{100 * PAIRED_TARGET:g} %; {n_bad} of "
        f"{len(paired_values)} paired windows fail the verdict "
        f"({exclusion_note([tuple(f) for f in paired_values['failed']]) or 'none'}: the windows are short by "
        "design, the seed scatter of the paired differences is their error); cost is the CPU time of "
        "LAMMPS's loop on one "
        f"core, median of {cfg.cost_repeats} interleaved repeats of a {cfg.cost_steps}-step continuation of each "
        "run (their range in brackets).\n\n"
        + markdown_table(table, names)
        + "\n" + "\n".join(f"- {line}" for line in text.splitlines()) + "\n"
    )
    plot(table, list(cfg.state_points), files["plot"], cfg.tolerance)
    wall = time.perf_counter() - t0
    record = json.loads(json.dumps({"config": cfg.to_dict(), "rule": rule, "rule_text": text, "wall_s": wall},
                                   default=str))
    write_json(files["json"], finite_or_null(record, {"*": "not measured: no run of this rule gave a finite value"}))
    return StudyResult(out, table, coll, states, rule, cfg, wall, files)


