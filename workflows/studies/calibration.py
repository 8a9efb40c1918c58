"""The measurements behind analysis/verdict.py's tests and analysis/stats.py's error bars
(docs/measurement.md): ``selfprop calibrate -o OUT [--quick]``.

* :func:`fit_cal_r0`: the constant of the error bar's calibration
  (:data:`selfprop.analysis.stats.CAL_R0`), fitted on AR(1) series of known tau;
* :func:`synthetic_table`: on stationary series of known answer (AR(1) of three tau, and
  two series with two time scales), per window length n / tau: the rms pull of the raw and
  of the calibrated error bar, the coverage of 2-sigma intervals, how often the drift test
  fires, how often it is too short to judge, and what the verdict says;
* :func:`power_table`: how often the drift test sees a steady linear drift of D standard
  errors of the window's mean over an AR(1) window;
* :func:`real_table` / :func:`real_verdicts`: the same on windows cut from two long
  stationary runs (the gas of examples/gas.toml and its vortex twin, a = 5, gamma = 11), the
  long run's mean as the truth, window lengths in units of its slowest series' tau_slow;
* :func:`seed_ratios`: the within-run error against the scatter of independent seeds at
  one protocol, for E, <|M|> and the order parameter.

Writes one CSV per table into OUT and ``tables.md``, the tables of docs/measurement.md
(about 4 minutes on one core; ``--quick``: fewer replicas and shorter runs, for a look).
"""

from __future__ import annotations

import copy
import math
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import minimize_scalar
from scipy.signal import lfilter

from selfprop.analysis.stats import (
    CAL_MIN_TIMES,
    CAL_R0,
    autocorr_times,
    autocorrelation,
    integrated_autocorr_time,
    mean_with_error,
    raw_error,
)
from selfprop.analysis.summary import Summary
from selfprop.analysis.verdict import drift_warning, judge, table_series
from selfprop.ownership import Kind, owning
from selfprop.scene import scene_from_dict
from selfprop.workflows.runs import run_scene

#: window lengths, in autocorrelation times, of the synthetic tables
RATIOS = (3, 5, 10, 20, 30, 50, 100, 200)
#: drifts, in standard errors of the window's mean, of the power table
DRIFTS = (5, 10, 15, 20)
#: the states of the real table (examples/gas.toml and its vortex twin)
GAS: dict[str, Any] = {"name": "gas", "box": {"L": 15.0, "walls": "dissipative"}, "disks": {"C": 0.45, "seed": 7},
                       "contact": {"Y": 1.0e5, "gamma": 1.0}, "drive": {"a": 1.0},
                       "run": {"t_equil": 10.0, "t_measure": 20.0}}
VORTEX: dict[str, Any] = {**GAS, "name": "vortex", "contact": {"Y": 1.0e5, "gamma": 11.0}, "drive": {"a": 5.0}}


# ---------------------------------------------------------------- synthetic series
def ar1(tau: float, n: int, replicas: int, rng: np.random.Generator) -> np.ndarray:
    """(replicas, n) stationary AR(1) series of unit variance and integrated autocorrelation
    time tau (in samples): phi = (2 tau - 1) / (2 tau + 1)."""
    phi = (2 * tau - 1) / (2 * tau + 1)
    e = rng.standard_normal((replicas, n)) * math.sqrt(1 - phi * phi)
    e[:, 0] /= math.sqrt(1 - phi * phi)
    return lfilter([1.0], [1.0, -phi], e, axis=1)


def two_scale(tau: float, fast: float, slow_share: float, n: int, replicas: int,
              rng: np.random.Generator) -> np.ndarray:
    """Unit-variance series whose autocorrelation is (1 - w) rho_fast + w rho_slow: an AR(1)
    of tau ``fast`` (0.5: white noise) carrying 1 - w of the variance, and a slow AR(1)
    carrying w = ``slow_share``, of the tau that makes the whole series' tau ``tau``."""
    tau_slow = (tau - (1 - slow_share) * fast) / slow_share
    quick = ar1(fast, n, replicas, rng) if fast > 0.5 else rng.standard_normal((replicas, n))
    return math.sqrt(1 - slow_share) * quick + math.sqrt(slow_share) * ar1(tau_slow, n, replicas, rng)


#: the synthetic processes: name -> (generator of (tau, n, replicas, rng), taus); the two-scale
#: ones have a slow mode of about 3 tau carrying 30 % of the variance, the first on top of an
#: AR(1) of tau = 1 (a fast correlated part), the second on top of white noise (the gas's KE)
PROCESSES: dict[str, tuple[Callable[[float, int, int, np.random.Generator], np.ndarray], tuple[float, ...]]] = {
    "AR(1)": (ar1, (3.0, 10.0, 30.0)),
    "fast+slow": (lambda tau, n, r, g: two_scale(tau, 1.0, 0.3, n, r, g), (10.0,)),
    "noise+slow": (lambda tau, n, r, g: two_scale(tau, 0.5, 0.3, n, r, g), (10.0,)),
}


def _replicas(n: int, budget: float) -> int:
    return int(max(200, min(2000, budget / n)))


def fit_cal_r0(replicas_budget: float = 2e6, seed: int = 3) -> float:
    """CAL_R0 that makes the rms pull 1 on AR(1) series (tau = 3, 10, 30 samples) of 10 to
    400 autocorrelation times: the minimum of sum (log rms pull)^2 over those windows."""
    rng = np.random.default_rng(seed)
    cases = []
    for tau in (3.0, 10.0, 30.0):
        for r in (10, 15, 20, 30, 50, 100, 200, 400):
            n = round(r * tau)
            x = ar1(tau, n, _replicas(n, replicas_budget), rng)
            parts = np.array([(*autocorr_times(s), float(s.var(ddof=1)), float(s.mean())) for s in x])
            cases.append((n, parts))

    def loss(r0: float) -> float:
        total = 0.0
        for n, p in cases:
            tau, slow, var, mean = p.T
            times = np.maximum(n / np.maximum(np.maximum(slow, tau), 0.5), CAL_MIN_TIMES)
            v = var / n * (1 + (2 * tau - 1) * (1 + (r0 / times) ** 2))
            total += math.log(math.sqrt(float(np.mean(mean**2 / v)))) ** 2
        return total

    return float(minimize_scalar(loss, bounds=(1.0, 200.0), method="bounded").x)


def synthetic_table(ratios: Sequence[float] = RATIOS, replicas_budget: float = 2e6, seed: int = 1) -> pd.DataFrame:
    """One row per (process, tau, n / tau) of stationary series (true mean 0): the median
    n / tau_slow the window shows (``times``), the rms pull of the raw error
    sqrt(2 tau var / n) and of the calibrated one, the median calibrated err / true err,
    the coverage of +- 2 err, the mean ``err_factor``, the drift test's false alarms, how
    often it is too short to judge, and the verdict's answers (True, None: no failure)."""
    rng = np.random.default_rng(seed)
    rows = []
    for kind, (gen, taus) in PROCESSES.items():
        for tau in taus:
            for r in ratios:
                n = round(r * tau)
                reps = _replicas(n, replicas_budget)
                x = gen(tau, n, reps, rng)
                truth = float(np.sqrt(np.mean(x.mean(axis=1) ** 2)))  # the spread of the replicas' means
                est = [mean_with_error(s) for s in x]
                err = np.array([e.err for e in est])
                raw = np.array([raw_error(s) for s in x])
                m = x.mean(axis=1)
                verdicts = [judge(np.arange(n), {"x": s}) for s in x]
                rows.append({
                    "process": kind, "tau": tau, "n_over_tau": r, "n": n, "replicas": reps,
                    "times_median": float(np.median([e.times for e in est])),
                    "pull_rms_raw": float(np.sqrt(np.mean((m / raw) ** 2))),
                    "pull_rms": float(np.sqrt(np.mean((m / err) ** 2))),
                    "err_over_true_median": float(np.median(err) / truth),
                    "coverage_2sigma": float(np.mean(np.abs(m) < 2 * err)),
                    "err_factor_mean": float(np.mean([min(e.err_factor, 10.0) for e in est])),
                    "drift_alarms": float(np.mean(["drift:x" in v.failed for v in verdicts])),
                    "drift_too_short": float(np.mean(["drift" in v.too_short for v in verdicts])),
                    "steady_true": float(np.mean([v.steady is True for v in verdicts])),
                    "steady_null": float(np.mean([v.steady is None for v in verdicts])),
                })
    return pd.DataFrame(rows)


def power_table(taus: Sequence[float] = (10.0,), ratios: Sequence[float] = (5, 10, 20, 50, 100, 200),
                drifts: Sequence[float] = DRIFTS, replicas: int = 600, seed: int = 2) -> pd.DataFrame:
    """How often the drift test fires on AR(1) windows carrying a linear drift of D standard
    errors of the window's mean from start to end (D = 0: the false alarms)."""
    rng = np.random.default_rng(seed)
    rows = []
    for tau in taus:
        for r in ratios:
            n = round(r * tau)
            x = ar1(tau, n, replicas, rng)
            se = float(np.sqrt(np.mean(x.mean(axis=1) ** 2)))
            ramp = np.arange(n) / (n - 1) - 0.5
            row: dict[str, float] = {"tau": tau, "n_over_tau": r, "n": n, "replicas": replicas}
            for d in (0, *drifts):
                row[f"fires_D{d:g}"] = float(np.mean([drift_warning("x", s + d * se * ramp) is not None for s in x]))
            rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ real runs
def long_series(df: pd.DataFrame, t_from: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The time and the judged series (analysis/verdict.py's TABLE_SERIES) of a thermo
    table from ``t_from`` on."""
    w = df[df["time"] >= t_from]
    return w["time"].to_numpy(float), table_series(w)


def real_windows(time: np.ndarray, series: dict[str, np.ndarray], ratios: Sequence[float] = RATIOS
                 ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Windows of n = r tau_sys samples cut without overlap from long stationary series,
    tau_sys the longest tau_slow of the whole series (:func:`autocorr_times`). Per series and
    r: the rms pull of the windows' calibrated errors about the long mean (times
    m / (m - 1): the long mean is the windows' own average) and the drift test's alarms;
    per r: the verdicts (steady True, False, None) and the windows where any series drifts."""
    live = {k: x for k, x in series.items() if np.ptp(x) > 0}
    tau_sys = max(autocorr_times(x)[1] for x in live.values())
    rows, verdicts = [], []
    for r in ratios:
        n = round(r * tau_sys)
        m = time.size // n
        if m < 4:
            continue
        cuts = [slice(i * n, (i + 1) * n) for i in range(m)]
        vs = [judge(time[c], {k: x[c] for k, x in live.items()}) for c in cuts]
        for k, x in live.items():
            est = [mean_with_error(x[c]) for c in cuts]
            pulls = np.array([(e.mean - x[: m * n].mean()) / e.err for e in est])
            rows.append({"series": k, "tau_slow_of_series": autocorr_times(x)[1], "tau_sys": tau_sys,
                         "n_over_tau_sys": r, "n": n, "windows": m,
                         "pull_rms": float(np.sqrt(np.mean(pulls**2) * m / (m - 1))),
                         "drift_alarms": float(np.mean([f"drift:{k}" in v.failed for v in vs]))})
        verdicts.append({"n_over_tau_sys": r, "n": n, "windows": m,
                         "times_median": float(np.median([v.autocorr_times for v in vs])),
                         "any_drift": float(np.mean([any(f.startswith("drift:") for f in v.failed) for v in vs])),
                         "steady_true": float(np.mean([v.steady is True for v in vs])),
                         "steady_false": float(np.mean([v.steady is False for v in vs])),
                         "steady_null": float(np.mean([v.steady is None for v in vs]))})
    return pd.DataFrame(rows), pd.DataFrame(verdicts)


def sem_of_length(x: np.ndarray, n: int) -> float:
    """The standard error of an n-sample mean of the stationary process behind the long
    series x: var/n [1 + 2 sum_k (1 - k/n) rho(k)], rho cut at the Sokal window of x."""
    rho = autocorrelation(x)
    tau = integrated_autocorr_time(x)
    w = min(math.ceil(5 * tau), n - 1, rho.size - 1)
    k = np.arange(1, w + 1)
    return math.sqrt(float(x.var()) / n * (1 + 2 * np.sum((1 - k / n) * rho[1 : w + 1])))


def run_summaries(scene: dict[str, Any], seeds: Sequence[int], out: Path) -> list[Summary]:
    """``selfprop run`` of one scene at each seed (one LAMMPS process at a time)."""
    rows = []
    for s in seeds:
        d = copy.deepcopy(scene)
        d.setdefault("disks", {})["seed"] = s
        rows.append(run_scene(scene_from_dict(d), out / f"seed{s}"))
    return rows


def seed_ratios(summaries: Sequence[Mapping[str, Any]], quantities: Sequence[str] = ("E", "abs_M", "order"),
                fold_order: bool = False) -> pd.DataFrame:
    """For each quantity: the across-seed standard deviation of the run means, the rms of the
    within-run errors, and their ratio (1 when the within-run error is right). With
    ``fold_order`` (a vortex) the order parameter counts by its modulus: the sense of
    rotation is chance; a gas keeps the sign (folding a mean about 0 would shrink its scatter)."""
    rows = []
    for q in quantities:
        vals = np.array([s[q] for s in summaries], float)
        errs = np.array([s[f"{q}_err"] for s in summaries], float)
        if q == "order" and fold_order:
            vals = np.abs(vals)
        sd = float(vals.std(ddof=1))
        within = float(np.sqrt(np.mean(errs**2)))
        k = len(vals)
        rows.append({"quantity": q, "seeds": k, "mean": float(vals.mean()), "across_sd": sd,
                     # the sd of k samples scatters by about 1/sqrt(2 (k - 1)) of itself
                     "across_sd_rel_err": 1 / math.sqrt(2 * (k - 1)), "within_rms": within,
                     "ratio_within_over_across": within / sd if sd > 0 else math.nan,
                     "steady": int(sum(s.get("steady") is True for s in summaries)),
                     "steady_null": int(sum(s.get("steady") is None for s in summaries))})
    return pd.DataFrame(rows)


def _md(df: pd.DataFrame, cols: dict[str, str], fmt: dict[str, str]) -> list[str]:
    lines = ["| " + " | ".join(cols.values()) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(format(r[c], fmt.get(c, "")) if not isinstance(r[c], str) else r[c]
                                         for c in cols) + " |")
    return lines


def markdown(out: Path) -> str:
    """The tables of docs/measurement.md from the CSVs :func:`main` wrote into ``out``."""
    pct = ".1%"
    parts: list[str] = []
    r0 = pd.read_csv(out / "cal_r0.csv").iloc[0]
    parts.append(f"CAL_R0 fitted: {r0['fitted_cal_r0']:.1f} (in the code: {r0['cal_r0_in_code']:g})\n")
    syn = pd.read_csv(out / "synthetic.csv")
    parts += _md(syn, {"process": "series", "tau": "τ", "n_over_tau": "n/τ", "replicas": "windows",
                       "times_median": "n/τ_slow (median)", "pull_rms_raw": "pull rms, raw",
                       "pull_rms": "pull rms", "coverage_2sigma": "±2 err coverage", "err_factor_mean": "err_factor",
                       "drift_alarms": "drift alarms", "drift_too_short": "drift too short",
                       "steady_true": "steady true", "steady_null": "steady null"},
                 {"tau": "g", "n_over_tau": "g", "replicas": ".0f", "times_median": ".3g", "pull_rms_raw": ".2f",
                  "pull_rms": ".2f", "coverage_2sigma": ".2f", "err_factor_mean": ".2f", "drift_alarms": pct,
                  "drift_too_short": pct, "steady_true": ".0%", "steady_null": ".0%"})
    parts.append("")
    power = pd.read_csv(out / "power.csv")
    fires = [c for c in power.columns if c.startswith("fires_D")]
    parts += _md(power, {"tau": "τ", "n_over_tau": "n/τ", "replicas": "windows",
                         **{c: f"D = {c[7:]}" for c in fires}},
                 {"tau": "g", "n_over_tau": "g", "replicas": ".0f", **{c: ".0%" for c in fires}})
    parts.append("")
    real = pd.read_csv(out / "real_windows.csv")
    for what, fmt in (("pull_rms", ".2f"), ("drift_alarms", ".0%")):
        wide = real.pivot_table(index=["state", "series"], columns="n_over_tau_sys", values=what).reset_index()
        cols = {"state": "state", "series": "series", **{c: f"{c:g} τ" for c in wide.columns[2:]}}
        parts += _md(wide, cols, {c: fmt for c in wide.columns[2:]})
        parts.append("")
    ver = pd.read_csv(out / "real_verdicts.csv")
    parts += _md(ver, {"state": "state", "n_over_tau_sys": "n/τ_sys", "windows": "windows",
                       "times_median": "n/τ_slow (median)", "any_drift": "a drift alarm",
                       "steady_true": "true", "steady_false": "false", "steady_null": "null"},
                 {"n_over_tau_sys": "g", "windows": ".0f", "times_median": ".3g", "any_drift": pct,
                  "steady_true": ".0%", "steady_false": ".0%", "steady_null": ".0%"})
    parts.append("")
    seeds = pd.read_csv(out / "seed_ratios.csv")
    parts += _md(seeds, {"state": "state", "quantity": "quantity", "seeds": "seeds", "mean": "mean",
                         "across_sd": "across-seed sd", "within_rms": "rms within-run error",
                         "ratio_within_over_across": "within / across", "steady": "steady true",
                         "steady_null": "steady null"},
                 {"seeds": ".0f", "mean": ".4g", "across_sd": ".2g", "within_rms": ".2g",
                  "ratio_within_over_across": ".2f", "steady": ".0f", "steady_null": ".0f"})
    return "\n".join(parts) + "\n"


#: the calibration's folder: its tables (selfprop.ownership)
CALIBRATION = Kind("calibration", lambda name: name.endswith(".csv") or name == "tables.md")


def run_calibration(out: str | Path, *, quick: bool = False, force: bool = False) -> list[Path]:
    """Every table of docs/measurement.md into ``out`` (one CSV each, and tables.md);
    returns the files written. ``quick``: fewer replicas and shorter runs, for a look.
    Files selfprop did not write there are refused unless ``force``, and kept with it."""
    out = Path(out)
    with owning(out, CALIBRATION, force=force):
        return _run_calibration(out, quick)


def _run_calibration(out: Path, quick: bool) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    budget = 2e5 if quick else 2e6
    r0 = fit_cal_r0(budget)
    pd.DataFrame([{"fitted_cal_r0": r0, "cal_r0_in_code": CAL_R0}]).to_csv(out / "cal_r0.csv", index=False)
    synthetic_table(replicas_budget=budget).to_csv(out / "synthetic.csv", index=False)
    power_table(replicas=150 if quick else 600).to_csv(out / "power.csv", index=False)
    with tempfile.TemporaryDirectory() as tmp:
        tables, verdicts = [], []
        for base in (GAS, VORTEX):
            long = copy.deepcopy(base)
            long["run"]["t_measure"] = 500.0 if quick else 4000.0
            d = Path(tmp) / f"long-{base['name']}"
            run_scene(scene_from_dict(long), d)
            t, series = long_series(pd.read_parquet(d / "thermo.parquet"), 20.0)
            w, v = real_windows(t, series)
            tables.append(w.assign(state=base["name"]))
            verdicts.append(v.assign(state=base["name"]))
        pd.concat(tables).to_csv(out / "real_windows.csv", index=False)
        pd.concat(verdicts).to_csv(out / "real_verdicts.csv", index=False)
        ratios = []
        for base in (GAS, VORTEX):
            sums = run_summaries(base, range(1, 4 if quick else 11), Path(tmp) / base["name"])
            ratios.append(seed_ratios(sums, fold_order=base is VORTEX).assign(state=base["name"]))
        pd.concat(ratios).to_csv(out / "seed_ratios.csv", index=False)
    (out / "tables.md").write_text(markdown(out))
    return sorted(p for p in out.iterdir() if CALIBRATION.owns(p.name))
