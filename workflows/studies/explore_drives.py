"""gamma_c up and down against the drive's noise and with the density drive, over seeds.

    selfprop explore drives -o ROOT        (DIR = ROOT/drives)

DIR holds the two sweeps of examples/noise-gamma-c.toml (DIR/noise: ``drive.noise`` = D_r
on the grid) and examples/density-gamma-c.toml (DIR/density: ``drive.density_c_star`` = C*),
each a ``selfprop sweep`` output with a ``disks.seed`` grid axis. For every grid value and
leg (up, down) gamma_c is :func:`selfprop.analysis.phase.ensemble_transitions`' mean over
the seeds, with its seed and fit errors, ``n_seeds`` and, where some chain did not cross
inside the swept range, the bound instead. The density drive's reference (C* off) is the
noise sweep's D_r = 0 chains: the same scenes, run once.

Every record also counts the windows of its steps by the verdict of analysis/verdict.py
(``n_steps``, ``n_steady`` and the failed checks by kind), since a fit leaves the windows
that are not steady out only when at least two steady ones remain (``steady_only``).
Writes DIR/drives.json, DIR/drives.md (its tables) and DIR/drives.png / .pdf (gamma_c against D_r; gamma_c with and
without the density drive).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.figures import STUDY_DPI, STUDY_SCALE, save, style
from selfprop.analysis.phase import VORTEX_THRESHOLD, add_phases, bound_text, ensemble_transitions
from selfprop.analysis.verdict import steady_flags
from selfprop.files import finite_or_null, write_json, write_text

#: the sweep directories under DIR and the grid column of the drive each varies
SWEEPS = {"noise": "grid_noise", "density": "grid_density_c_star"}
#: the noise sweep's value whose chains are the density drive's reference (C* off)
OFF = 0.0


def window_counts(steps: pd.DataFrame) -> dict[str, Any]:
    """How many windows of ``steps`` the verdict calls steady, and the failed checks by kind
    (``drift``, ``sampling``, ...: the part of each ``failed`` tag before its colon)."""
    if "steady" not in steps:
        return {"n_steps": len(steps), "n_steady": len(steps), "failed_checks": {}}
    kinds: Counter[str] = Counter()
    for tags in steps.get("failed", pd.Series([[]] * len(steps))):
        if isinstance(tags, list | tuple | np.ndarray):
            kinds.update({str(t).split(":")[0] for t in tags})
    return {"n_steps": len(steps), "n_steady": int(steady_flags(steps["steady"]).sum()),
            "failed_checks": dict(sorted(kinds.items()))}


def drive_records(table: pd.DataFrame, column: str, threshold: float = VORTEX_THRESHOLD) -> list[dict[str, Any]]:
    """One record per (value of ``column``, direction): the ensemble gamma_c of the chains at
    that value (:func:`ensemble_transitions`), ``value`` and the window counts of its steps."""
    if column not in table:
        raise ValueError(f"the sweep table has no {column} column: not a sweep with that grid axis")
    out = []
    for value, sub in table.groupby(column, sort=True):
        sub = add_phases(sub)
        for e in ensemble_transitions(sub, threshold):
            if e.direction == "down":
                # the down leg's fit starts from the top of the up leg (phase.transition)
                legs = sub[(sub["direction"] == "down") | (sub["gamma"] == sub["gamma"].max())]
            else:
                legs = sub[sub["direction"] == "up"]
            out.append({"value": float(value), **e.to_dict(), **window_counts(legs)})
    return sorted(out, key=lambda r: (r["value"], r["direction"] != "up"))


def shifts(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """gamma_c of each value minus that of the smallest value (the reference: D_r = 0, C* off),
    per leg, with the two gamma_c_err in quadrature and the shift in units of it (``z``);
    none where either is a bound."""
    out = []
    for direction in ("up", "down"):
        legs = sorted((r for r in records if r["direction"] == direction), key=lambda r: r["value"])
        if not legs or not legs[0]["found"]:
            continue
        ref = legs[0]
        for r in legs[1:]:
            if r["found"]:
                d, e = r["gamma_c"] - ref["gamma_c"], math.hypot(r["gamma_c_err"], ref["gamma_c_err"])
                out.append({"value": r["value"], "direction": direction, "shift": d, "shift_err": e,
                            "z": d / e if e > 0 else math.nan})
    return out


def drives_result(noise: pd.DataFrame, density: pd.DataFrame) -> dict[str, Any]:
    """drives.json: gamma_c per D_r, and per C* with the noise sweep's D_r = 0 as C* off."""
    noise_recs = drive_records(noise, SWEEPS["noise"])
    off = [dict(r, value=0.0) for r in noise_recs if r["value"] == OFF]
    density_recs = off + [r for r in drive_records(density, SWEEPS["density"]) if r["value"] > 0]
    windows = window_counts(pd.concat([noise, density], ignore_index=True))
    return {"threshold": VORTEX_THRESHOLD, "noise": noise_recs, "density": density_recs,
            "shifts": {"noise": shifts(noise_recs), "density": shifts(density_recs)},
            "windows": windows, "note": "value: D_r (noise) or C* (density, 0 = off, the noise sweep's "
            "D_r = 0 chains); gamma_c is a bound (found = false, bound = above/below) where some "
            "seed did not cross inside the swept range"}


def _gamma_c_cell(r: dict[str, Any]) -> str:
    if r["found"]:
        return f"{r['gamma_c']:.2f} ± {r['gamma_c_err']:.2f} ({r['gamma_c_seed_err']:.2f}, {r['gamma_c_fit_err']:.2f})"
    found = f"; {r['n_found']} found: {r['gamma_c_found_mean']:.2f}" if r["n_found"] else ""
    return f"{bound_text(r)} (bound{found})"


def drives_table(result: dict[str, Any]) -> str:
    """drives.md: one row per drive value and leg; gamma_c ± gamma_c_err (seed error, fit
    error), or the bound; the seeds' own values; the windows steady out of the leg's."""
    lines = []
    for key, label in (("noise", "D_r"), ("density", "C*")):
        lines += [f"| {label} | leg | γc ± err (seed, fit) | per seed | n_seeds | steady windows | failed checks |",
                  "|---|---|---|---|---|---|---|"]
        for r in result[key]:
            value = "off" if key == "density" and r["value"] == 0 else f"{r['value']:g}"
            seeds = ", ".join(f"{g:.2f}" for g in r["gamma_c_seeds"])
            checks = ", ".join(f"{k} {n}" for k, n in r["failed_checks"].items()) or "none"
            lines.append(f"| {value} | {r['direction']} | {_gamma_c_cell(r)} | {seeds} | {r['n_seeds']} | "
                         f"{r['n_steady']} of {r['n_steps']} | {checks} |")
        for d in result["shifts"][key]:
            lines.append(f"- {label} = {d['value']:g}, {d['direction']}: γc shifted by {d['shift']:+.2f} ± "
                         f"{d['shift_err']:.2f} ({d['z']:+.1f} σ) from {label} = "
                         f"{'0' if key == 'noise' else 'off'}")
        lines.append("")
    w = result["windows"]
    lines.append(f"{w['n_steady']} of {w['n_steps']} windows steady; failed checks (windows): "
                 + (", ".join(f"{k} {n}" for k, n in w["failed_checks"].items()) or "none"))
    return "\n".join(lines) + "\n"


def drives_figure(result: dict[str, Any]) -> Any:
    """gamma_c against D_r (left) and with C* off / on (right), up and down legs; a bound
    is an open triangle at the range end pointing the way gamma_c lies."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    colours = {"up": "C0", "down": "C3"}
    for ax, key in zip(axes, ("noise", "density"), strict=True):
        recs = result[key]
        values = sorted({r["value"] for r in recs})
        xpos = {v: (v if key == "noise" else i) for i, v in enumerate(values)}
        for direction, shift in (("up", -0.15), ("down", 0.15)):
            rs = [r for r in recs if r["direction"] == direction]
            dx = shift * (0.004 if key == "noise" else 1.0)
            found = [r for r in rs if r["found"]]
            ax.errorbar([xpos[r["value"]] + dx for r in found], [r["gamma_c"] for r in found],
                        yerr=[r["gamma_c_err"] for r in found], fmt="o-", color=colours[direction],
                        capsize=3, label=f"{direction}")
            for r in rs:
                if not r["found"]:
                    ax.plot(xpos[r["value"]] + dx, r["gamma_c"], "^" if r["bound"] == "above" else "v",
                            mfc="none", color=colours[direction])
        if key == "noise":
            ax.set_xlabel("noise of the drive's direction $D_r$")
        else:
            ax.set_xticks(range(len(values)), ["off" if v == 0 else f"C* = {v:g}" for v in values])
            ax.set_xlabel("density drive")
            ax.set_xlim(-0.5, len(values) - 0.5)
        ax.grid(True, alpha=0.3)
    first = (result["noise"] or result["density"] or [{"L": math.nan, "C": math.nan, "a": math.nan}])[0]
    fig.suptitle(f"L = {first['L']:g}, C = {first['C']:.3g}, a = {first['a']:g}; open triangles: a bound at "
                 "the swept range's end (some seed did not cross)", fontsize=9)
    axes[0].set_ylabel(r"$\gamma_c$ (mean over seeds)")
    axes[0].legend(title="leg")
    return fig


def shift_result(by_c: dict[float, pd.DataFrame]) -> dict[str, Any]:
    """gamma_c per D_r at several packing fractions (the phase diagram's shift under noise):
    for each C, :func:`drive_records` of its chains and their :func:`shifts` from D_r = 0."""
    out = []
    for c in sorted(by_c):
        recs = drive_records(by_c[c], SWEEPS["noise"])
        out.append({"C": c, "records": recs, "shifts": shifts(recs)})
    return {"threshold": VORTEX_THRESHOLD, "by_C": out}


def shift_table(result: dict[str, Any]) -> str:
    lines = ["| C (nominal) | D_r | leg | γc ± err (seed, fit) | per seed | n_seeds | steady windows |",
             "|---|---|---|---|---|---|---|"]
    notes = []
    for block in result["by_C"]:
        for r in block["records"]:
            seeds = ", ".join(f"{g:.2f}" for g in r["gamma_c_seeds"])
            lines.append(f"| {block['C']:g} | {r['value']:g} | {r['direction']} | {_gamma_c_cell(r)} | {seeds} | "
                         f"{r['n_seeds']} | {r['n_steady']} of {r['n_steps']} |")
        notes += [f"- C = {block['C']:g}, D_r = {d['value']:g}, {d['direction']}: γc shifted by {d['shift']:+.2f} ± "
                  f"{d['shift_err']:.2f} ({d['z']:+.1f} σ) from D_r = 0" for d in block["shifts"]]
    return "\n".join(lines + notes) + "\n"


def shift_figure(result: dict[str, Any]) -> Any:
    """gamma_c against C at each D_r, up and down legs; bounds as open triangles."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0, 3.8), layout="constrained")
    ax = fig.subplots()
    values = sorted({r["value"] for b in result["by_C"] for r in b["records"]})
    for k, value in enumerate(values):
        for direction, ls, dx in (("up", "-", -0.004), ("down", "--", 0.004)):
            pts = [(b["C"], r) for b in result["by_C"] for r in b["records"]
                   if r["value"] == value and r["direction"] == direction]
            found = [(c, r) for c, r in pts if r["found"]]
            ax.errorbar([c + dx for c, _ in found], [r["gamma_c"] for _, r in found],
                        yerr=[r["gamma_c_err"] for _, r in found], fmt="o" + ls, color=f"C{k}", capsize=3,
                        mfc="white" if direction == "down" else None, label=f"$D_r$ = {value:g}, {direction}")
            for c, r in pts:
                if not r["found"]:
                    ax.plot(c + dx, r["gamma_c"], "^" if r["bound"] == "above" else "v", mfc="none", color=f"C{k}")
    ax.set_xlabel("packing fraction C (nominal)")
    ax.set_ylabel(r"$\gamma_c$ (mean over seeds)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    first = next((r for b in result["by_C"] for r in b["records"]), {"L": math.nan, "a": math.nan})
    ax.set_title(f"L = {first['L']:g}, a = {first['a']:g}; open triangles: bounds", fontsize=9)
    return fig


def write_drives(root: Path, noise: pd.DataFrame, density: pd.DataFrame,
                 shift: dict[float, pd.DataFrame] | None = None,
                 formats: Sequence[str] = (".png", ".pdf")) -> dict[str, Any]:
    """drives.json, drives.md and the figures drives.EXT (and, given the noise sweeps at other
    packing fractions, keyed by C, noise-shift.EXT and the table's shift section)."""

    result = drives_result(noise, density)
    text = drives_table(result)
    if shift is not None:
        result["noise_shift"] = shift_result(shift)
        text += "\n" + shift_table(result["noise_shift"])
    write_json(root / "drives.json", finite_or_null(result, {"*": "not measured: no seed's leg gave it"}))
    write_text(root / "drives.md", text)
    import matplotlib

    with matplotlib.rc_context(style(STUDY_SCALE)):
        files = save(drives_figure(result), root / "drives", dpi=STUDY_DPI, formats=formats)
        if shift is not None:
            files += save(shift_figure(result["noise_shift"]), root / "noise-shift", dpi=STUDY_DPI,
                          formats=formats)
    result["figures"] = [str(f) for f in files]
    return result
