"""The stiffness at fixed restitution (``selfprop accuracy --stiffness``): the stiffness Y
moved with gamma ~ sqrt(Y), so that the restitution stays the study's, measured with the
accuracy study's paired runs; the biases are fitted to the hard-disk limit and the
transition is bracketed against Y (docs/accuracy.md)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop import mapping
from selfprop.analysis.stats import Estimate
from selfprop.analysis.steady import classify_phase
from selfprop.errors import RunError
from selfprop.ownership import owning
from selfprop.workflows.runs import run_scene
from selfprop.workflows.studies.accuracy import ACCURACY
from selfprop.workflows.studies.accuracy_config import FULL, QUICK, StatePoint, StudyConfig
from selfprop.workflows.studies.steady_states import (
    PAIRED_QUANTITIES,
    PAIRED_TARGET,
    bias_bound,
    paired_bias,
    run_paired,
    state_scene,
)


# -------------------------------------------------------------- the stiffness
@dataclass(frozen=True)
class StiffnessConfig:
    """The stiffness as the second knob: Y at fixed restitution (gamma scaled with
    sqrt(Y), :func:`selfprop.mapping.gamma_at_fixed_restitution`) and dt = t_c(Y)/k."""

    Y_values: tuple[float, ...] = (1.0e4, 3.0e4, 1.0e5, 3.0e5, 1.0e6, 3.0e6)
    #: the stiffness at which the state points' gamma are given (StudyConfig.Y)
    k: int = 20
    integrator: str = "verlet"
    #: paired runs from each seed's equilibrated state at StudyConfig.Y
    seeds: tuple[int, ...] = tuple(range(1, 13))
    #: the paired window (StudyConfig.paired_t_window): the Y effects are percents
    t_window: float = 16.0
    #: the transition bracket: gamma at StudyConfig.Y (each run at its Y's equivalent, the same e),
    #: from a random start, at the first state point's L, C and a
    transition_gammas: tuple[float, ...] = (3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0)
    transition_seeds: tuple[int, ...] = (1, 2, 3)
    transition_t_equil: float = 10.0
    transition_t_measure: float = 20.0


STIFFNESS = StiffnessConfig()
QUICK_STIFFNESS = replace(STIFFNESS, Y_values=(1.0e4, 1.0e5), seeds=(1, 2), t_window=QUICK.paired_t_window,
                          transition_gammas=(3.0, 8.0),
                          transition_seeds=(1,), transition_t_equil=1.0, transition_t_measure=1.0)


def stiffness_updates(sp: StatePoint, Y: float, cfg: StudyConfig = FULL) -> dict[str, Any]:
    """The scene updates that move a state point to stiffness Y at its restitution."""
    return {"contact.Y": Y, "contact.gamma": mapping.gamma_at_fixed_restitution(sp.gamma, cfg.Y, Y)}


def transition_runs(directory: Path, cfg: StudyConfig = FULL, st: StiffnessConfig = STIFFNESS,
                    progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """One run per (Y, gamma, seed) from a random start at the first state point's L, C, a:
    its phase by the rule of analysis/steady.py on <Phi>, with the window's verdict
    ('stopped' where a guard stopped the run)."""
    say = progress or (lambda _msg: None)
    base = cfg.state_points[0]
    rows = []
    for Y in st.Y_values:
        for g in st.transition_gammas:
            for seed in st.transition_seeds:
                sp = replace(base, name="transition", gamma=g)
                c = replace(cfg, seed=seed, t_equil=st.transition_t_equil, t_measure=st.transition_t_measure)
                scene = state_scene(sp, st.integrator, st.k, c).with_updates(stiffness_updates(sp, Y, cfg))
                row = {"Y": Y, "gamma_ref": g, "gamma": scene.contact.gn, "seed": seed,
                       "e_pair": mapping.restitution_pair(Y, scene.contact.gn)}
                try:
                    s = run_scene(scene, directory / f"Y{Y:g}-g{g:g}-s{seed}")
                except RunError as exc:  # a guard stopped it: too soft for this state, no phase
                    rows.append({**row, "order": math.nan, "order_err": math.nan, "phase_rule": "stopped",
                                 "steady": False, "failed": ["run"], "error": str(exc).splitlines()[0]})
                    say(f"transition Y={Y:g} gamma={scene.contact.gn:.4g} seed {seed}: stopped ({rows[-1]['error']})")
                    continue
                def num(x: float | None) -> float:
                    return math.nan if x is None else float(x)

                order = Estimate(num(s.get("order")), num(s.get("order_err")), num(s.get("order_tau")),
                                 int(s["n_samples"]))
                rows.append({**row, "order": s["order"], "order_err": s["order_err"],
                             "phase_rule": classify_phase(order), "steady": bool(s["steady"]),
                             "failed": list(s["failed"]), "error": ""})
                say(f"transition Y={Y:g} gamma={scene.contact.gn:.4g} seed {seed}: "
                    f"<Phi> = {s['order']:.3f} ± {s['order_err']:.2g} ({rows[-1]['phase_rule']})")
    return pd.DataFrame(rows)


def transition_bracket(runs: pd.DataFrame) -> pd.DataFrame:
    """Per Y: gamma_c (as gamma at the reference Y, i.e. as a restitution) lies above the
    largest gamma, below the first one where a seed formed a vortex, where seeds were
    disordered and none formed one, and at or below the smallest gamma where every seed
    did; e_pair at both ends. ``n_stopped`` counts the runs a guard stopped."""
    rows = []
    for Y, grp in runs.groupby("Y"):
        by = grp.groupby("gamma_ref")["phase_rule"].agg(list).sort_index()
        any_v = [g for g, ph in by.items() if "vortex" in ph]
        all_v = [g for g, ph in by.items() if all(p == "vortex" for p in ph)]
        first = min(any_v) if any_v else math.inf
        lo = max([g for g, ph in by.items() if g < first and "disordered" in ph and "vortex" not in ph],
                 default=math.nan)
        hi = min(all_v) if all_v else math.nan
        e_of = dict(zip(grp["gamma_ref"], grp["e_pair"], strict=False))
        rows.append({"Y": Y, "gamma_ref_lo": lo, "gamma_ref_hi": hi,
                     "e_lo": e_of.get(lo, math.nan), "e_hi": e_of.get(hi, math.nan),
                     "n_steady": int(grp["steady"].sum()), "n_runs": len(grp),
                     "n_stopped": int((grp["phase_rule"] == "stopped").sum())})
    return pd.DataFrame(rows)


def hard_disk_fit(bias: pd.DataFrame, quantities: Iterable[str] = ("E", "abs_M"), at: float = FULL.Y,
                  ) -> pd.DataFrame:
    """Per state and quantity, the paired bias against x = t_c(Y)/t_c(ref) = sqrt(ref/Y)
    fitted as b0 + A x^q over the Y where it is known (weighted least squares, q on a grid
    from 0.5 to 3, b0 and A linear): b0 is the hard-disk limit (x = 0) relative to the
    reference, q the order of the soft-disk correction in the contact time (1 for a
    correction linear in t_c). ``b0_lo``/``b0_hi`` span b0 over the q whose chi^2 is
    within 1 of the best (the error of q carried into b0); ``at_vs_hard`` is the quantity at
    Y = ``at`` relative to the hard-disk limit, (1 + b(at)) / (1 + b0) - 1, at the best q."""
    rows = []
    grid = np.round(np.arange(0.5, 3.0 + 1e-9, 0.01), 2)
    for (state, ref), grp in bias.groupby(["state", "ref"]):
        for q in quantities:
            g = grp[np.isfinite(grp[f"{q}_bias"])]
            if len(g) < 4:  # three parameters and at least one degree of freedom
                continue
            x = np.sqrt(ref / g["variant"].to_numpy(float))
            y = g[f"{q}_bias"].to_numpy(float)
            sig = g[f"{q}_bias_sig"].to_numpy(float)
            # the reference is exact against itself: give it the smallest error of the others
            sig = np.where(sig > 0, sig, np.min(sig[sig > 0]) if np.any(sig > 0) else 1.0)
            fits = []
            for p in grid:
                A = np.vstack([np.ones_like(x), x**p]).T / sig[:, None]
                coef, *_ = np.linalg.lstsq(A, y / sig, rcond=None)
                fits.append((float(np.sum((A @ coef - y / sig) ** 2)), float(p), coef, np.linalg.inv(A.T @ A)))
            chi2, p, coef, cov = min(fits, key=lambda f: f[0])
            near = [f[2][0] for f in fits if f[0] <= chi2 + 1.0]
            xa = math.sqrt(ref / at)
            b0, b_at = float(coef[0]), float(coef[0] + coef[1] * xa**p)
            jac = np.array([-(1 + b_at) / (1 + b0) ** 2 + 1 / (1 + b0), xa**p / (1 + b0)])
            rows.append({"state": state, "quantity": q, "ref": ref, "q": p, "b0": b0,
                         "b0_sig": float(math.sqrt(cov[0, 0])), "b0_lo": float(min(near)), "b0_hi": float(max(near)),
                         "A": float(coef[1]), "chi2_dof": chi2 / (len(x) - 3), "n_Y": len(x), "at_Y": at,
                         "at_vs_hard": (1 + b_at) / (1 + b0) - 1,
                         "at_vs_hard_sig": float(math.sqrt(jac @ cov @ jac))})
    return pd.DataFrame(rows)


def run_stiffness(directory: str | Path, cfg: StudyConfig = FULL, st: StiffnessConfig = STIFFNESS,
                  progress: Callable[[str], None] | None = None, force: bool = False) -> dict[str, Path]:
    """E, <|M|> and the contact count of each state point against Y at fixed e (paired:
    every Y continues the same equilibrated states, the stiffest Y is the reference), their
    cost, and the transition bracket against Y. Writes stiffness.csv, stiffness_runs.csv,
    transition.csv, transition_bracket.csv and stiffness.md to directory (the accuracy
    study's folder kind: files selfprop did not write are refused unless ``force``)."""
    out = Path(directory)
    with owning(out, ACCURACY, force=force):
        return _run_stiffness(out, cfg, st, progress)


def _run_stiffness(out: Path, cfg: StudyConfig, st: StiffnessConfig,
                   progress: Callable[[str], None] | None) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    cfg = replace(cfg, paired_t_window=st.t_window)
    rows: list[dict[str, Any]] = []
    for sp in cfg.state_points:
        variants = {Y: (stiffness_updates(sp, Y, cfg), float(st.k)) for Y in st.Y_values}
        for seed in st.seeds:
            rows += run_paired(sp, st.integrator, seed, variants, out / "paired" / f"{sp.name}-s{seed}", cfg)
            say(f"stiffness {sp.name} seed {seed}: " + ", ".join(f"Y={r['variant']:g} E={r['E']:.5g}"
                                                                   for r in rows[-len(variants):]))
    values = pd.DataFrame(rows)
    values["cost_per_time"] = values["loop_s"] / (cfg.paired_t_skip + cfg.paired_t_window)
    values["steps_per_time"] = 1.0 / values["dt"]
    bias = paired_bias(values, ["state", "integrator"], "variant", PAIRED_QUANTITIES)
    # the absolute levels beside the relative differences
    levels = values.groupby(["state", "variant"])[[*PAIRED_QUANTITIES, "cost_per_time", "steps_per_time"]].median()
    bias = bias.join(levels.add_suffix("_median"), on=["state", "variant"])
    trans = transition_runs(out / "transition", cfg, st, say)
    bracket = transition_bracket(trans)
    bias.to_csv(out / "stiffness.csv", index=False)
    values.to_csv(out / "stiffness_runs.csv", index=False)
    trans.to_csv(out / "transition.csv", index=False)
    bracket.to_csv(out / "transition_bracket.csv", index=False)
    return {"stiffness": out / "stiffness.csv", "runs": out / "stiffness_runs.csv",
            "transition": out / "transition.csv", "bracket": out / "transition_bracket.csv",
            **stiffness_report(out, cfg, st)}


def stiffness_report(directory: Path, cfg: StudyConfig = FULL, st: StiffnessConfig = STIFFNESS) -> dict[str, Path]:
    """hard_disk_fit.csv and stiffness.md from the tables :func:`run_stiffness` wrote."""
    bias = pd.read_csv(directory / "stiffness.csv")
    bracket = pd.read_csv(directory / "transition_bracket.csv")
    # the contact count vanishes with t_c: a soft-disk quantity, fitted as a power of Y instead
    fit = hard_disk_fit(bias, at=cfg.Y)
    files = {"fit": directory / "hard_disk_fit.csv", "md": directory / "stiffness.md"}
    fit.to_csv(files["fit"], index=False)
    files["md"].write_text(stiffness_markdown(bias, bracket, cfg, st) + fit_markdown(fit) + contacts_markdown(bias))
    return files


def contacts_markdown(bias: pd.DataFrame) -> str:
    """The exponent s of <contacts> ~ Y^s per state (least squares in log-log over the Y
    where the contact count is known); a hard-disk gas has none, so s -> -1/2 as t_c."""
    lines = ["", "| state | contacts ~ Y^s: s | Y values |", "|---|---|---|"]
    for state, grp in bias.groupby("state"):
        g = grp[np.isfinite(grp["n_contacts_median"]) & (grp["n_contacts_median"] > 0)]
        if len(g) >= 2:
            slope = float(np.polyfit(np.log(g["variant"]), np.log(g["n_contacts_median"]), 1)[0])
            lines.append(f"| {state} | {slope:.3f} | {len(g)} |")
    return "\n".join(lines) + "\n"


def fit_markdown(fit: pd.DataFrame) -> str:
    lines = ["", "Hard-disk limit: bias = b0 + A·x^q, x = sqrt(ref/Y) = t_c(Y)/t_c(ref), weighted fit "
             "(b0 range: q within Δχ² = 1 of the best).", "",
             "| state | quantity | q | b0 (Y → ∞) % | b0 range % | chi²/dof | Y values | at Y | vs hard-disk limit % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for _, r in fit.iterrows():
        lines.append(f"| {r['state']} | {r['quantity']} | {r['q']:.2f} | "
                     f"{100 * r['b0']:+.3g} ± {100 * r['b0_sig']:.2g} | "
                     f"{100 * r['b0_lo']:+.3g} … {100 * r['b0_hi']:+.3g} | {r['chi2_dof']:.2g} | {int(r['n_Y'])} | "
                     f"{r['at_Y']:g} | {100 * r['at_vs_hard']:+.3g} ± {100 * r['at_vs_hard_sig']:.2g} |")
    return "\n".join(lines) + "\n"


def stiffness_markdown(bias: pd.DataFrame, bracket: pd.DataFrame, cfg: StudyConfig, st: StiffnessConfig) -> str:
    lines = [f"# The stiffness at fixed restitution ({st.integrator}, dt = t_c/{st.k})\n",
             f"Paired against Y = {bias['ref'].max():g} over {len(st.seeds)} seeds; ± one standard error, or a "
             f"2σ bound where it is above {100 * PAIRED_TARGET:g} %.\n",
             "| state | Y | gamma | E (median) | E % | <\\|M\\|> % | contacts (median) | contacts % | "
             "steps / time unit | loop s / time unit | windows steady |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    sps = {sp.name: sp for sp in cfg.state_points}
    for _, r in bias.iterrows():
        g = mapping.gamma_at_fixed_restitution(sps[r["state"]].gamma, cfg.Y, r["variant"])
        cells = [r["state"], f"{r['variant']:g}", f"{g:.4g}", f"{r['E_median']:.5g}",
                 bias_bound(r["E_bias"], r["E_bias_sig"], PAIRED_TARGET),
                 bias_bound(r["abs_M_bias"], r["abs_M_bias_sig"], PAIRED_TARGET),
                 f"{r['n_contacts_median']:.3g}",
                 bias_bound(r["n_contacts_bias"], r["n_contacts_bias_sig"], PAIRED_TARGET),
                 f"{r['steps_per_time_median']:.4g}", f"{r['cost_per_time_median']:.3g}",
                 "all" if r["steady"] else r["failed"].split(" (")[0]]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"| Y | gamma_c above (gamma at Y = {cfg.Y:g}) | at or below | e above | e at or below | "
              "runs stopped by a guard | windows steady |",
              "|---|---|---|---|---|---|---|"]
    def cell(x: float, fmt: str) -> str:
        return format(x, fmt) if math.isfinite(x) else "–"

    for _, r in bracket.iterrows():
        lines.append(f"| {r['Y']:g} | {cell(r['gamma_ref_lo'], 'g')} | {cell(r['gamma_ref_hi'], 'g')} | "
                     f"{cell(r['e_lo'], '.5g')} | {cell(r['e_hi'], '.5g')} | {int(r['n_stopped'])} | "
                     f"{int(r['n_steady'])} of {int(r['n_runs'])} |")
    return "\n".join(lines) + "\n"
