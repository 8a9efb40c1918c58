"""Figures of a run in the study's symbols.

Each function draws one figure from arrays and returns it, a ``matplotlib.figure.Figure``;
:func:`save` writes it as ``STEM.png`` (300 dpi, or the ``dpi`` given) and ``STEM.pdf``.
One style (:data:`STYLE`) for every figure of the project: the single-run figures fit one
journal column; the study's wider figures (analysis/study_figures.py, the studies) take
it scaled (:func:`style`, :data:`STUDY_SCALE`) and are saved at :data:`STUDY_DPI`. The figures are
``Figure`` objects, not pyplot ones, so that drawing needs no backend and importing this
module leaves the caller's backend alone (a notebook keeps its inline one). Sizes fit one
journal column (3.4 in wide).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, overload

import matplotlib
import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from selfprop.analysis.observables import (
    RadialProfile,
    VelocityField,
)
from selfprop.analysis.stats import Estimate
from selfprop.analysis.vortices import Vortex

COLUMN = 3.4  # inches
STYLE: dict[Any, Any] = {
    "font.size": 8.5,
    "axes.labelsize": 9,
    "axes.titlesize": 8.5,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.top": True,
    "ytick.right": True,
    "axes.linewidth": 0.7,
    "lines.linewidth": 1.0,
    "mathtext.fontset": "dejavuserif",
    "font.family": "serif",
    "font.serif": ["DejaVu Serif"],
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.03,
    "pdf.fonttype": 42,
}
#: the fonts of the study's figures (two columns wide) against the single-run ones
STUDY_SCALE = 1.2
#: the study's figures at a screen resolution (300 dpi is for a single run's figure in a paper)
STUDY_DPI = 160
_FONT_KEYS = ("font.size", "axes.labelsize", "axes.titlesize", "legend.fontsize", "xtick.labelsize",
              "ytick.labelsize")
TRANSIENT_COLOR = "0.88"
DATA_COLOR = "#1f4e9c"
MODEL_COLOR = "#c0392b"
#: arrows are drawn for at most this many disks, chosen at random, so big snapshots stay legible
MAX_ARROWS = 2500


#: the files a figure is written as (a quick reproduction writes PNG only)
FORMATS = (".png", ".pdf")


def save(fig: Figure, stem: str | Path, *, dpi: int = 300, formats: Sequence[str] = FORMATS) -> list[Path]:
    """Write ``fig`` as STEM.png (``dpi``) and STEM.pdf (or ``formats``); return the paths.
    Under the figures' style: the tight bounding box, the fonts and the PDF font type are
    read when a figure is written, not when it is drawn."""
    s = Path(stem)
    s.parent.mkdir(parents=True, exist_ok=True)
    out = []
    with matplotlib.rc_context(STYLE):
        for ext in formats:
            path = s.with_suffix(ext)
            fig.savefig(path, dpi=dpi)
            out.append(path)
    return out


def style(scale: float = 1.0) -> dict[Any, Any]:
    """:data:`STYLE` with its fonts scaled by ``scale``."""
    return {k: (v * scale if k in _FONT_KEYS else v) for k, v in STYLE.items()}


def styled(fn: Callable[..., list[str]]) -> Callable[..., list[str]]:
    """Draw and save a study figure under :func:`style` (:data:`STUDY_SCALE`): rcParams are
    read as artists are made and saved, and the caller's own are left as they were."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> list[str]:
        with matplotlib.rc_context(style(STUDY_SCALE)):
            return fn(*args, **kwargs)

    return wrapper


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float] | None = None,
             constrained_layout: bool = False, **kw: Any) -> tuple[Figure, Any]:
    """pyplot's subplots as a plain Figure (no backend, no pyplot state: saved, never shown)."""
    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return fig, fig.subplots(nrows, ncols, **kw)


def grid(axes: Any) -> None:
    """A light grid on every axes of ``axes``."""
    for ax in np.ravel(axes):
        ax.grid(True, alpha=0.3)


def save_study(fig: Figure, out: Path, name: str, formats: Sequence[str] = FORMATS) -> list[str]:
    """:func:`save` a study figure as OUT/NAME.* at :data:`STUDY_DPI`; the file names."""
    return [p.name for p in save(fig, out / name, dpi=STUDY_DPI, formats=formats)]


def _figure(width: float, height: float) -> tuple[Figure, Any]:
    """A figure of one axes, drawn under STYLE by the caller."""
    fig = Figure(figsize=(width, height))
    return fig, fig.subplots()


def _fmt(est: Estimate) -> str:
    """mean +- err with the error to two significant digits."""
    if not math.isfinite(est.err) or est.err <= 0:
        return f"{est.mean:.4g}"
    digits = max(0, 1 - math.floor(math.log10(est.err)))
    return f"{est.mean:.{digits}f} \\pm {est.err:.{digits}f}"


def _frame_box(ax: Any, lx: float, ly: float, title: str | None) -> None:
    """The box drawn to scale with a small margin, axis labels, title."""
    pad = 0.02 * max(lx, ly)
    ax.set_xlim(-pad, lx + pad)
    ax.set_ylim(-pad, ly + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$")
    ax.set_ylabel("$y$")
    if title:
        ax.set_title(title, loc="left", pad=4)


def _edge_flags(walls: tuple[bool, bool]) -> tuple[str, str]:
    """LAMMPS's boundary flags for walls (True) or periodic edges, per direction."""
    return ("ff" if walls[0] else "pp", "ff" if walls[1] else "pp")


def _draw_edges(ax: Any, lx: float, ly: float, flags: tuple[str, str]) -> None:
    """The box's edges by LAMMPS's boundary flags: a fixed edge (f) as a wall, a periodic
    one (p) dashed, a shrink-wrapped one (s, m) not at all (the box only follows the
    outermost disk there)."""
    for d in range(2):
        for k, at in enumerate((0.0, (lx, ly)[d])):
            if flags[d][k] in "sm":
                continue
            style: dict[str, Any] = ({"color": "black", "lw": 1.6} if flags[d][k] == "f"
                                     else {"color": "0.5", "lw": 0.8, "ls": "--"})
            xs, ys = ([at, at], [0, ly]) if d == 0 else ([0, lx], [at, at])
            ax.plot(xs, ys, **style, solid_capstyle="butt")


#: the speed key's centre lies this far below the axes: under the tick labels (their pad
#: and 8 pt text end about 13 pt down), level with the x label
KEY_DROP_PT = 23.0


@overload
def snapshot(
    positions: ArrayLike, velocities: ArrayLike, box: tuple[float, float], stem: None = None, *,
    radius: float | ArrayLike = 0.5, walls: tuple[bool, bool] = (True, True), edges: tuple[str, str] | None = None,
    title: str | None = None, seed: int = 0, vortices: Sequence[Vortex] = (),
) -> Figure: ...


@overload
def snapshot(
    positions: ArrayLike, velocities: ArrayLike, box: tuple[float, float], stem: str | Path, *,
    radius: float | ArrayLike = 0.5, walls: tuple[bool, bool] = (True, True), edges: tuple[str, str] | None = None,
    title: str | None = None, seed: int = 0, vortices: Sequence[Vortex] = (),
) -> list[Path]: ...


def snapshot(
    positions: ArrayLike, velocities: ArrayLike, box: tuple[float, float], stem: str | Path | None = None, *,
    radius: float | ArrayLike = 0.5, walls: tuple[bool, bool] = (True, True), edges: tuple[str, str] | None = None,
    title: str | None = None, seed: int = 0, vortices: Sequence[Vortex] = (),
) -> Figure | list[Path]:
    """Disks to scale with their velocity vectors, the box walls drawn (the study's Figs. 4, 5).
    Given ``stem`` (the form the reproduction's figure code calls), the figure is saved and
    the paths are returned instead.

    ``edges``: LAMMPS's boundary flags of the x and y edges (low, high), e.g. ``("ff", "fm")``:
    a fixed edge ``f`` is drawn as a wall, a periodic one ``p`` dashed, a shrink-wrapped one
    (``s``, ``m``) not at all, as the box there only follows the outermost disk. Without
    it, ``walls`` says which directions have walls (the others are periodic)."""
    x = np.asarray(positions, dtype=float)
    v = np.asarray(velocities, dtype=float)
    n = len(x)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    lx, ly = float(box[0]), float(box[1])
    with matplotlib.rc_context(STYLE):
        w = COLUMN
        fig, ax = _figure(w, w * ly / lx + 0.35)
        disks = EllipseCollection(
            2 * r, 2 * r, np.zeros(n), units="xy", offsets=x, offset_transform=ax.transData,
            facecolors="#dfe6ee", edgecolors="#45525e", linewidths=min(0.5, 40.0 / max(lx, ly) * 0.3),
        )
        ax.add_collection(disks)
        speed = np.hypot(v[:, 0], v[:, 1])
        vref = float(np.sqrt(np.mean(speed**2))) if n else 0.0
        if vref > 0:
            show = np.arange(n)
            if n > MAX_ARROWS:
                show = np.sort(np.random.default_rng(seed).choice(n, MAX_ARROWS, replace=False))
            # an rms-speed arrow is one disk diameter long: long enough to read, short enough not to tangle
            scale = vref / (2 * float(np.mean(r)))
            q = ax.quiver(
                x[show, 0], x[show, 1], v[show, 0], v[show, 1], angles="xy", scale_units="xy", scale=scale,
                color="#b03a2e", width=0.0035, headwidth=3.5, headlength=4.0, headaxislength=3.5, zorder=3,
            )
        _draw_edges(ax, lx, ly, edges if edges is not None else _edge_flags(walls))
        _frame_box(ax, lx, ly, title)
        if vref > 0:
            key = float(f"{vref:.1g}")
            # below the axes, right, level with the x label: clear of the disks, the tick labels
            # and the title. The drop is fixed in points, so it is converted with the height the
            # equal aspect leaves the axes (a wide box has short axes)
            ax.apply_aspect()
            height_pt = ax.get_position().height * fig.get_figheight() * 72.0
            ax.quiverkey(q, 0.90, -KEY_DROP_PT / height_pt, key, rf"$|\mathbf{{v}}| = {key:g}$", labelpos="W",
                         coordinates="axes", fontproperties={"size": 7.5})
        _mark_vortices(ax, vortices)
    return fig if stem is None else save(fig, stem)


def time_series(
    t: ArrayLike, y: ArrayLike, *, symbol: str, start: int = 0, estimate: Estimate | None = None,
    xlabel: str = "$t$", zero_line: bool = False, title: str | None = None,
) -> Figure:
    """y(t) with the transient shaded and the steady-state mean +- error drawn (M(t), E(t))."""
    tt = np.asarray(t, dtype=float)
    yy = np.asarray(y, dtype=float)
    with matplotlib.rc_context(STYLE):
        fig, ax = _figure(COLUMN, 2.3)
        if 0 < start < len(tt):
            ax.axvspan(tt[0], tt[start], color=TRANSIENT_COLOR, lw=0, label="transient")
        ax.plot(tt, yy, color=DATA_COLOR, lw=0.7)
        if zero_line:
            ax.axhline(0.0, color="0.4", lw=0.5, ls=":")
        if estimate is not None and len(tt) and start < len(tt):
            t0, t1 = tt[min(start, len(tt) - 1)], tt[-1]
            ax.hlines(estimate.mean, t0, t1, color=MODEL_COLOR, lw=1.0,
                      label=rf"$\langle {symbol} \rangle = {_fmt(estimate)}$")
            if math.isfinite(estimate.err):
                ax.fill_between([t0, t1], estimate.mean - estimate.err, estimate.mean + estimate.err,
                                color=MODEL_COLOR, alpha=0.25, lw=0)
        ax.set_xlim(tt[0] if len(tt) else 0, tt[-1] if len(tt) else 1)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"${symbol}$")
        if ax.get_legend_handles_labels()[1]:
            ax.legend(loc="best", frameon=True, framealpha=0.85, edgecolor="none")
        if title:
            ax.set_title(title, loc="left", pad=4)
    return fig


def speed_histogram(
    counts: ArrayLike, edges: ArrayLike, *, ks_D: float | None = None,
    kurtosis: float | None = None, title: str | None = None,
) -> Figure:
    """Histogram of u = |v| / <|v|^2>^(1/2) (counts on ``edges``) against the 2D Maxwell law 2u exp(-u^2).

    Speeds in units of the rms speed of their own frame pool frames of a run whose energy
    drifts, and make runs of any a and gamma comparable; the Maxwell law has no free parameter.
    """
    h = np.asarray(counts, dtype=float)
    e = np.asarray(edges, dtype=float)
    total = float(h.sum())
    # merge bins so that the bars over 0 <= u <= 3 number about sqrt(n)/2 (15 to 60)
    target = 3.0 / float(np.clip(math.sqrt(max(total, 1.0)) / 2.0, 15, 60))
    k = max(1, round(target / float(np.mean(np.diff(e)))))
    m = (len(h) // k) * k
    h, e = h[:m].reshape(-1, k).sum(axis=1), e[: m + 1 : k]
    dens = h / (total * np.diff(e)) if total else h
    with matplotlib.rc_context(STYLE):
        fig, ax = _figure(COLUMN, 2.5)
        last = min(len(h), int(np.nonzero(h)[0].max()) + 2) if total else len(h)
        last = max(last, int(np.searchsorted(e, 3.0)))
        ee = e[: last + 1]
        ax.stairs(dens[:last], ee, fill=True, color="#c9d6ea", label=f"simulation ({int(total)} speeds)")
        ax.stairs(dens[:last], ee, color=DATA_COLOR, lw=0.8)
        u = np.linspace(0, ee[-1], 400)
        ax.plot(u, 2 * u * np.exp(-u * u), color=MODEL_COLOR, lw=1.2, label=r"2D Maxwell, $2u\,e^{-u^2}$")
        # the statistics join the legend as text-only entries, so nothing overlaps the curves
        if ks_D is not None and math.isfinite(ks_D):
            ax.plot([], [], ls="none", label=rf"KS distance $D = {ks_D:.3f}$")
        if kurtosis is not None and math.isfinite(kurtosis):
            ax.plot([], [], ls="none",
                    label=rf"$\langle v_x^4\rangle / \langle v_x^2\rangle^2 = {kurtosis:.2f}$ (Maxwell: 3)")
        ax.set_xlim(0, ee[-1])
        ax.set_ylim(0, float(max(np.max(dens[:last]) if last else 0.0, 2 / math.sqrt(2 * math.e))) * 1.45)
        ax.set_xlabel(r"$u = |\mathbf{v}| \,/\, \langle |\mathbf{v}|^2 \rangle^{1/2}$")
        ax.set_ylabel(r"$P(u)$")
        ax.legend(loc="upper right", frameon=False, handlelength=1.6)
        if title:
            ax.set_title(title, loc="left", pad=4)
    return fig


def density_profile(
    profile: RadialProfile, *, box: tuple[float, float], area_per_disk: float,
    mean_C: float | None = None, title: str | None = None,
) -> Figure:
    """Local packing fraction C(r) = n(r) pi R^2 of disk centres versus distance r from the box centre."""
    r = profile.r
    c = profile.density * area_per_disk
    e = profile.err * area_per_disk
    lx, ly = box
    with matplotlib.rc_context(STYLE):
        fig, ax = _figure(COLUMN, 2.4)
        ok = np.isfinite(c)
        ax.errorbar(r[ok], c[ok], yerr=e[ok], fmt="o", ms=2.8, color=DATA_COLOR, ecolor=DATA_COLOR,
                    elinewidth=0.7, capsize=1.5, label="simulation")
        if mean_C is not None:
            ax.axhline(mean_C, color=MODEL_COLOR, lw=0.9, ls="--", label=f"mean $C = {mean_C:.3f}$")
        ymax = float(np.nanmax(c + e)) if ok.any() else 1.0
        for x, lab in ((0.5 * min(lx, ly), "wall"), (0.5 * math.hypot(lx, ly), "corner")):
            ax.axvline(x, color="0.55", lw=0.6, ls=":")
            ax.text(x - 0.01 * profile.edges[-1], ymax * 1.2, lab, ha="right", va="top", fontsize=7, color="0.35")
        ax.set_ylim(0, ymax * 1.25)
        ax.set_xlim(0, profile.edges[-1] * 1.02)
        ax.set_xlabel(r"$r$ (distance from the box centre)")
        ax.set_ylabel(r"$C(r) = n(r)\,\pi R^2$")
        ax.legend(loc="lower left", frameon=False)
        if title:
            ax.set_title(title, loc="left", pad=4)
    return fig


def _mark_vortices(ax: Any, vortices: Sequence[Vortex]) -> None:
    """A vortex centre: a ring, with + (counter-clockwise) or - (clockwise) inside."""
    for vx in vortices:
        ax.plot([vx.x], [vx.y], marker="o", ms=9, mfc="none", mec="black", mew=1.2, zorder=5)
        ax.plot([vx.x], [vx.y], marker="+" if vx.sense > 0 else "_", ms=6, mec="black", mew=1.2, zorder=5)


def velocity_field_plot(
    field: VelocityField, box: tuple[float, float], *, walls: tuple[bool, bool] = (True, True),
    edges: tuple[str, str] | None = None, title: str | None = None, vortices: Sequence[Vortex] = (),
) -> Figure:
    """Coarse-grained velocity field: mean velocity per cell, coloured by its modulus; the
    box edges drawn as in :func:`snapshot`."""
    lx, ly = float(box[0]), float(box[1])
    X, Yg = np.meshgrid(field.x, field.y)
    speed = np.hypot(field.u, field.v)
    with matplotlib.rc_context(STYLE):
        fig, ax = _figure(COLUMN + 0.5, COLUMN * ly / lx + 0.35)
        ok = np.isfinite(speed)
        vmax = float(np.nanmax(speed)) if ok.any() else 1.0
        cell = min(lx / len(field.x), ly / len(field.y))
        q = ax.quiver(X[ok], Yg[ok], field.u[ok], field.v[ok], speed[ok], angles="xy", scale_units="xy",
                      scale=vmax / (0.9 * cell) if vmax > 0 else 1.0, cmap="viridis", width=0.006)
        cb = fig.colorbar(q, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label(r"$|\langle \mathbf{v} \rangle_\mathrm{cell}|$")
        _draw_edges(ax, lx, ly, edges if edges is not None else _edge_flags(walls))
        _mark_vortices(ax, vortices)
        _frame_box(ax, lx, ly, title)
    return fig


#: the observables of a sweep's figure: (column, axis label)
SWEEP_OBSERVABLES = (("E", r"$E$"), ("abs_M", r"$|M|$"), ("order", r"order $\Phi$"))


def sweep_plot(table: Any, *, xlabel: str = "continuation value", title: str | None = None) -> Figure:
    """E, |M| and the order parameter of every step of a sweep against its continuation
    value (the table of selfprop.workflows.sweep.summary_table: ``chain``, ``direction``,
    ``value``, the observables with ``_err``, ``phase``). One colour per chain (its grid
    point in the legend), solid up and dashed down, error bars of one standard error;
    vortex steps filled, the others open. Refined steps join their leg, in order of value."""
    with matplotlib.rc_context(style(STUDY_SCALE)):
        fig = Figure(figsize=(2 * COLUMN, 5.6), layout="constrained")
        axes = fig.subplots(3, 1, sharex=True)
        chains = list(dict.fromkeys(table["chain"])) if len(table) else []
        colors = matplotlib.colormaps["tab10"]
        grid_cols = [c for c in table.columns if str(c).startswith("grid_")]
        for k, cid in enumerate(chains):
            rows = table[table["chain"] == cid]
            color = colors(k % 10)
            point = ", ".join(f"{c.removeprefix('grid_')} = {rows.iloc[0][c]:g}" if isinstance(rows.iloc[0][c], float)
                              else f"{c.removeprefix('grid_')} = {rows.iloc[0][c]}" for c in grid_cols)
            for direction, ls in (("up", "-"), ("down", "--")):
                leg = rows[rows["direction"] == direction].sort_values("value", ascending=direction == "up")
                if not len(leg):
                    continue
                vortex = (leg["phase"] == "vortex").to_numpy() if "phase" in leg else np.zeros(len(leg), bool)
                for ax, (col, label) in zip(axes, SWEEP_OBSERVABLES, strict=True):
                    if col not in leg:
                        continue
                    x, y = leg["value"].to_numpy(float), leg[col].to_numpy(float)
                    err = leg[f"{col}_err"].to_numpy(float) if f"{col}_err" in leg else None
                    ax.errorbar(x, y, yerr=err, color=color, ls=ls, lw=0.9, capsize=1.5, elinewidth=0.6,
                                label=f"{point or cid[:8]} ({direction})" if ax is axes[0] else None)
                    ax.plot(x[~vortex], y[~vortex], "o", ms=3.5, mfc="white", mec=color, ls="none")
                    ax.plot(x[vortex], y[vortex], "o", ms=3.5, color=color, ls="none")
                    ax.set_ylabel(label)
        axes[-1].set_xlabel(xlabel)
        if chains:
            axes[0].legend(fontsize=6.5, ncol=2, frameon=False)
        axes[0].set_title(title or "filled: vortex steps; open: disordered or undetermined; dashed: down leg")
        grid(axes)
    return fig
