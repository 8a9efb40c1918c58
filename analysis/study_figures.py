"""The figures of ``selfprop reproduce`` (fig1-fig7), drawn from the sweep tables and
transitions of workflows/studies/reproduce.py; the text about them is workflows/studies/report.py's."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd

from selfprop.analysis.dump import read_frame
from selfprop.analysis.figures import FORMATS, grid, save, save_study, snapshot, styled, subplots
from selfprop.analysis.phase import (
    P_MISFIT,
    STATE_EQUATION_C_MIN,
    STATE_EQUATION_ERR_FLOOR,
    gamma_c_error,
    state_equation_errors,
)


def _point(t: pd.DataFrame) -> str:
    """'L = 15, C = 0.45' of a table that holds one (L, C), else the ranges it spans."""
    parts = []
    for k, fmt in (("L", "g"), ("C", ".2f")):
        vals = sorted(t[k].unique())
        parts.append(f"${k}={vals[0]:{fmt}}$" if len(vals) == 1 else f"${k}={vals[0]:{fmt}}$–${vals[-1]:{fmt}}$")
    return ", ".join(parts)


#: marker fill by phase in Figs. 1 and 3: filled vortex, open disordered
PHASE_FILL = {"vortex": True, "disordered": False, "undetermined": False}


#: fig1's marker faces: the line's colour (None), open, or grey where the seeds disagree
_MFC = {"vortex": None, "disordered": "none", "mixed": "0.8"}


def _fill_of(phase: str) -> str:
    if phase == "mixed":
        return "mixed"
    return "vortex" if PHASE_FILL.get(phase, False) else "disordered"


def _phase_legend(ax: Any, color: str = "0.3", mixed: bool = False) -> list[Any]:
    from matplotlib.lines import Line2D

    out = [Line2D([], [], ls="none", marker="o", color=color, label="filled: vortex"),
           Line2D([], [], ls="none", marker="o", color=color, mfc="none", label="open: disordered")]
    if mixed:
        out.append(Line2D([], [], ls="none", marker="o", color=color, mfc=_MFC["mixed"], label="grey: seeds differ"))
    return out


@styled
def fig1_energy(h: pd.DataFrame, out: Path, *, formats: Sequence[str] = FORMATS) -> list[str]:
    fig, axes = subplots(1, 2, figsize=(9.5, 3.8), constrained_layout=True)
    colors = matplotlib.colormaps["viridis"](np.linspace(0.0, 0.85, h["a"].nunique()))
    for col, (a, g) in zip(colors, h.groupby("a"), strict=True):
        for direction, marker, ls in (("up", "o", "-"), ("down", "s", "--")):
            s = g[g["direction"] == direction].sort_values("gamma")
            for ax, scale in ((axes[0], 1.0), (axes[1], 1.0 / a)):
                ax.plot(s["gamma"], s["E"] * scale, ls=ls, color=col, lw=1,
                        label=f"a = {a:g}, {direction} ({marker_name(marker)})" if ax is axes[0] else None)
                for fill in ("vortex", "disordered", "mixed"):
                    p = s[[_fill_of(x) == fill for x in s["phase"]]]
                    if len(p):
                        ax.errorbar(p["gamma"], p["E"] * scale, yerr=2 * p["E_err"] * scale, ls="none",
                                    marker=marker, ms=4.5, color=col, mfc=_MFC[fill] or col, capsize=2)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"dissipation $\gamma$")
    gg = np.array([float(h["gamma"].min()), float(h["gamma"].max())])
    ref = h[(h["a"] == h["a"].max()) & (h["gamma"] == h["gamma"].min())]["E"].mean() / h["a"].max()
    axes[1].plot(gg, ref * (gg / gg[0]) ** -1.0, "k--", lw=1, label=r"$\propto\gamma^{-1}$")
    axes[0].set_ylabel(r"energy $E$")
    axes[1].set_ylabel(r"$E/a$")
    h0, _ = axes[0].get_legend_handles_labels()
    mixed = bool((h["phase"] == "mixed").any())
    # below the panels: inside, the legend of three values of a covers the a = 5 branch
    fig.legend(handles=h0 + _phase_legend(axes[0], mixed=mixed), ncol=5, loc="outside lower center", fontsize=7.5)
    axes[1].legend(loc="lower left")
    n = int(h["n_seeds"].max()) if "n_seeds" in h else 1
    bars = rf"mean of {n} seeds, bars 2$\sigma$ of the seed scatter" if n > 1 else r"bars 2$\sigma$"
    axes[0].set_title(rf"(a) $E(\gamma)$, {_point(h)}, up and down ({bars})", fontsize=10)
    axes[1].set_title(r"(b) $E/a$ against $\gamma$", fontsize=10)
    grid(axes)
    return save_study(fig, out, "fig1", formats)


def marker_name(marker: str) -> str:
    return {"o": "circles", "s": "squares"}.get(marker, marker)


@styled
def fig2_state(t: pd.DataFrame, fit: Any, resid: pd.DataFrame, out: Path, *,
               formats: Sequence[str] = FORMATS) -> list[str]:
    """En against 1/C with the fitted line; where the line does not fit within the errors
    (p < P_MISFIT), a second panel with the pulls of the fitted runs."""
    misfit = math.isfinite(fit.p_value) and fit.p_value < P_MISFIT
    if misfit:
        fig, (ax, axr) = subplots(2, 1, figsize=(5.8, 6.2), sharex=True, height_ratios=[2.2, 1],
                                      constrained_layout=True)
    else:
        fig, ax = subplots(figsize=(5.8, 4.2), constrained_layout=True)
    d = t[t["phase"] == "disordered"]
    markers = {15.0: "o", 20.0: "s", 25.0: "^"}
    fitted = d[d["C"] >= STATE_EQUATION_C_MIN]
    for (a, L), g in fitted.groupby(["a", "L"]):
        ax.errorbar(1 / g["C"], g["En"], yerr=2 * state_equation_errors(g), ls="none",
                    marker=markers.get(float(L), "D"), ms=4, capsize=2, label=f"a = {a:g}, L = {L:g}")
    low = d[d["C"] < STATE_EQUATION_C_MIN]
    if len(low):
        ax.errorbar(1 / low["C"], low["En"], yerr=2 * state_equation_errors(low), ls="none", marker="x",
                    color="0.55", ms=4, capsize=2, label=rf"$C < {STATE_EQUATION_C_MIN:g}$, not fitted")
    x = np.linspace(0, 1 / d["C"].min() * 1.05, 100)
    ax.plot(x, fit.slope * x + fit.intercept, "k-", lw=1.2,
            label=rf"fit $E_n = A(1/C - k)$, $C_0 = {fit.C0:.3f} \pm {fit.C0_err:.3f}$")
    ax.axvline(1 / fit.C0, color="gray", ls=":", lw=1)
    ax.set_xlim(0, x[-1])
    ax.set_ylim(bottom=min(0.0, float(np.min(fit.slope * x + fit.intercept))))
    ax.set_ylabel(r"$E_n = E\gamma/(N a)$")
    ys = ", ".join(f"{y:g}" for y in sorted(d["Y"].unique()))
    ax.set_title(rf"State equation of the disordered phase ($Y = {ys}$): $\chi^2$/dof = {fit.chi2_dof:.2f} "
                 rf"over {fit.n_runs - 2}, p = {fit.p_value:.2g}" "\n"
                 rf"(bars 2$\sigma$ as fitted, floored at {100 * STATE_EQUATION_ERR_FLOOR:g} % of $E_n$; "
                 r"$C_0 \pm 1\sigma$)", fontsize=10)
    ax.legend(fontsize=7.5, ncol=2)
    if misfit:
        axr.plot(1 / resid["C"], resid["pull"], "o", ms=3, color="C0", alpha=0.6)
        axr.axhspan(-2, 2, color="0.85", zorder=0, label=r"within 2$\sigma$")
        axr.axhline(0, color="k", lw=0.8)
        axr.set_ylabel(r"$(E_n - \mathrm{fit})/\sigma$")
        floor = 100 * STATE_EQUATION_ERR_FLOOR
        axr.set_title(rf"residuals of the fitted runs (errors as fitted, floored at {floor:g} % of $E_n$)",
                      fontsize=9)
        axr.legend(fontsize=7.5, loc="upper right")
        axr.set_xlabel(r"$1/C$")
        grid(axr)
    else:
        ax.set_xlabel(r"$1/C$")
    grid(ax)
    return save_study(fig, out, "fig2", formats)


@styled
def fig3_moment(h: pd.DataFrame, root: Path, out: Path, a: float = 5.0, *,
                formats: Sequence[str] = FORMATS) -> list[str]:
    fig, axes = subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    g = h[np.isclose(h["a"], a)]
    for direction, marker, fill in (("up", "o", "C0"), ("down", "s", "none")):
        s = g[g["direction"] == direction].sort_values("gamma")
        axes[0].errorbar(s["gamma"], s["M"], yerr=2 * s["M_err"], marker=marker, color="C0", mfc=fill, ms=4.5,
                         capsize=2, lw=1, label=rf"$\langle M\rangle$, {direction}")
        axes[0].errorbar(s["gamma"], s["abs_M"], yerr=2 * s["abs_M_err"], marker=marker, color="C3", mfc=fill,
                         ms=4.5, capsize=2, lw=1, ls="--", label=rf"$\langle |M|\rangle$, {direction}")
    axes[0].axhline(0, color="k", lw=0.6)
    axes[0].set_xlabel(r"dissipation $\gamma$")
    axes[0].set_ylabel(r"kinetic momentum $M$")
    axes[0].set_title(rf"(a) $M(\gamma)$, {_point(g)}, $a={a:g}$ (bars 2$\sigma$)", fontsize=10)
    axes[0].legend(fontsize=7.5)
    # M(t) along the up leg at the largest gamma and at the smallest
    up = g[g["direction"] == "up"].sort_values("gamma")
    for row, col in ((up.iloc[0], "C7"), (up.iloc[-1], "C0")):
        d = step_dir(root, row)
        if d is None:
            continue
        th = pd.read_parquet(d / "thermo.parquet")
        axes[1].plot(th["time"] - th["time"].iloc[0], th["M"], color=col, lw=0.8, label=rf"$\gamma = {row['gamma']:g}$")
        # where this step's measurement window starts (t_equil, or later by MSER)
        axes[1].axvline(float(row["t_start"]), color=col, ls=":", lw=1)
    axes[1].set_xlabel(r"time $t$ (from the start of the step)")
    axes[1].set_ylabel(r"$M(t)$")
    axes[1].set_title("(b) $M(t)$ at fixed $\\gamma$ (dotted: start of the measurement)", fontsize=10)
    axes[1].legend(fontsize=8)
    grid(axes)
    return save_study(fig, out, "fig3", formats)


def step_dir(root: Path, row: Any) -> Path | None:
    # a chain's folder is its label and its identity (selfprop.workflows.chain.chain_dirname)
    folders = sorted(root.glob(f"chains/*{row['chain']}"))
    base = folders[0] if folders else root / "chains" / str(row["chain"])
    if not base.exists():
        return None
    matches = sorted(base.glob(f"{int(row['index']):03d}-*"))
    return matches[0] if matches else None


@styled
def fig_snapshot(dump: Path, out: Path, name: str, title: str, *, formats: Sequence[str] = FORMATS) -> list[str]:
    """The dump's last frame drawn by selfprop.analysis (disks to scale, velocities, walls)."""

    f = read_frame(dump, -1)
    radius = f.radius if f.radius is not None else 0.5
    fig = snapshot(f.positions, f.velocities, (f.lx, f.ly), radius=radius, walls=f.walls, title=title)
    return [p.name for p in save(fig, out / name, formats=formats)]


def protocol_caption(params: dict[str, Any]) -> str:
    """Y and the protocol of the gamma sweeps from the plan's parameters, for a figure."""
    step = params.get("gamma_step")
    grid = params["gamma_grid"]
    steps = f"step {step:g}" if step else f"{len(grid)} steps"
    seeds = params.get("seeds", [])
    seed_txt = f"seed {seeds[0]}" if len(seeds) == 1 else f"{len(seeds)} seeds"
    return (rf"$Y = {params['Y']:g}$; each $\gamma$ step {params['t_equil']:g} transient + "
            rf"{params['t_measure']:g} measured; $\gamma$ = {grid[0]:g}–{grid[-1]:g}, {steps}; {seed_txt}")


@styled
def fig6_phase(trans: list[dict[str, Any]], params: dict[str, Any], out: Path, *,
               formats: Sequence[str] = FORMATS) -> list[str]:
    """The phase diagram as the study draws it: 1/C across, gamma up; one line per
    (L, a, direction) through gamma_c, the vortex above it. Bars are 2 sigma of the
    transition's error (the seed ensemble's where it has one)."""
    avals = sorted({t["a"] for t in trans})
    fig, axes = subplots(1, max(len(avals), 1), figsize=(4.8 * max(len(avals), 1), 4.3), squeeze=False,
                             sharey=True, constrained_layout=True)
    Ls = sorted({t["L"] for t in trans})
    colors = {L: f"C{i}" for i, L in enumerate(Ls)}
    g_lo, g_hi = params["gamma_grid"][0], params["gamma_grid"][-1]
    for ax, a in zip(axes[0], avals, strict=False):
        for L in Ls:
            for direction, marker, fill, ls in (("up", "o", True, "-"), ("down", "s", False, "--")):
                rows = sorted((t for t in trans if t["a"] == a and t["L"] == L and t["direction"] == direction),
                              key=lambda t: -t["C"])
                found = [t for t in rows if t["found"]]
                if found:
                    ax.errorbar([1 / t["C"] for t in found], [t["gamma_c"] for t in found],
                                yerr=[2 * gamma_c_error(t) for t in found], marker=marker, ls=ls,
                                color=colors[L], mfc=colors[L] if fill else "none", ms=5, capsize=2, lw=1,
                                label=f"L = {L:g}, {direction}")
                # bounds: gamma_c beyond the swept range, drawn at its end, pointing outwards
                for side, mk in (("above", "^"), ("below", "v")):
                    pts = [t for t in rows if not t["found"] and t.get("bound") == side]
                    if pts:
                        # a line of bounds alone still needs its entry in the legend
                        label = None if found else f"L = {L:g}, {direction}: {side} the range"
                        ax.plot([1 / t["C"] for t in pts], [t["gamma_c"] for t in pts], mk, color=colors[L],
                                ms=6, mfc=colors[L] if fill else "none", alpha=0.8, label=label)
        ax.axhspan(g_lo, g_hi, color="0.96", zorder=0)
        ax.text(0.03, 0.97, "vortex (above the lines)", transform=ax.transAxes, ha="left", va="top", fontsize=8.5)
        ax.text(0.03, 0.04, "disordered (below)", transform=ax.transAxes, ha="left", va="bottom", fontsize=8.5)
        ax.set_xlabel(r"$1/C$")
        ax.set_title(rf"$a = {a:g}$ ($\triangle$ / $\nabla$: $\gamma_c$ above / below the swept range)",
                     fontsize=9)
        ax.set_ylim(0.0, g_hi * 1.08)
    axes[0][0].set_ylabel(r"$\gamma_c$")
    for ax in axes[0]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7.5, loc="center right")
    fig.suptitle("Phase diagram (bars 2$\\sigma$; grey: the swept range)\n" + protocol_caption(params), fontsize=9.5)
    grid(axes)
    return save_study(fig, out, "fig6", formats)


@styled
def fig7_exponents(exps: dict[str, dict[str, list[dict[str, Any]]]], out: Path,
                   ranges: dict[str, dict[str, Any]] | None = None, *,
                   formats: Sequence[str] = FORMATS) -> list[str]:
    """Local exponents d ln gamma_c / d ln x against the geometric middle of each interval,
    one panel per x (C, L), one series per fixed parameters and direction; in black the
    exponents pooled over the other parameters, and shaded the range where they agree
    (``ranges``: direction -> var -> workflows.phase.ExponentRange dict)."""
    vars_ = list(exps)
    fig, axes = subplots(1, len(vars_), figsize=(5.6 * len(vars_), 4.6), squeeze=False, constrained_layout=True)
    for ax, var in zip(axes[0], vars_, strict=True):
        fixed = "L" if var == "C" else "C"
        for direction, marker, fill in (("up", "o", True), ("down", "s", False)):
            rows = exps[var].get(direction, [])
            keys = sorted({(e[fixed], e["a"]) for e in rows})
            for i, (f, a) in enumerate(keys):
                es = [e for e in rows if e[fixed] == f and e["a"] == a]
                mid = [math.sqrt(e["x1"] * e["x2"]) for e in es]
                col = f"C{i}"
                ax.errorbar(mid, [e["exponent"] for e in es], yerr=[2 * e["exponent_err"] for e in es],
                            marker=marker, ls="-" if fill else "--", color=col, mfc=col if fill else "none", ms=4.5,
                            capsize=2, lw=1, label=f"{fixed} = {f:.2g}, a = {a:g}, {direction}")
        for direction, marker, fill, shade in (("up", "D", True, "C0"), ("down", "D", False, "C3")):
            r = ((ranges or {}).get(direction) or {}).get(var)
            if not r:
                continue
            pooled = r["exponents"]
            ax.errorbar([math.sqrt(x1 * x2) for x1, x2, _, _ in pooled], [m for _, _, m, _ in pooled],
                        yerr=[2 * e for _, _, _, e in pooled], marker=marker, ms=7, color="k",
                        mfc="k" if fill else "white", lw=2, capsize=3, zorder=5, label=f"pooled, {direction}")
            ax.axvspan(r["lo"], r["hi"], color=shade, alpha=0.07, zorder=0)
        ax.set_xscale("log")
        ax.set_xlabel(rf"${var}$ (middle of the interval)")
        ax.set_ylabel(rf"$d\,\ln\gamma_c / d\,\ln {var}$")
        ax.set_title(rf"local exponent of $\gamma_c$ in ${var}$ (bars 2$\sigma$)" "\n"
                     "shaded: where the pooled exponents agree (blue up, red down)", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, ncol=2)
        else:
            ax.text(0.5, 0.5, "no two neighbouring transitions found", transform=ax.transAxes, ha="center")
    grid(axes)
    return save_study(fig, out, "fig7", formats)
