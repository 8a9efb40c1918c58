"""The measurements behind analysis/verdict.py's thresholds and the seed calibration of
the error bars (docs/measurement.md): ``selfprop calibrate -o OUT``.

* :func:`ar1_bias`: the Sokal error bar of :func:`~selfprop.analysis.stats.mean_with_error`
  against the exact standard error of the mean, on AR(1) series of known tau, as a function
  of n / tau; with the drift test's false-alarm rate on the same stationary series;
* :func:`thermo_bias`: the same on the thermo series of one long run, whose whole length
  gives the reference (the standard error of an n-sample mean from the long series'
  autocorrelation function);
* :func:`seed_ratios`: the within-run error against the scatter of independent seeds at
  one protocol, for E, <|M|> and the order parameter.
"""

from __future__ import annotations

import copy
import math
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from selfprop.analysis.stats import autocorrelation, integrated_autocorr_time, mean_with_error
from selfprop.analysis.verdict import drift_warning, sampling_warning
from selfprop.ownership import Kind, owning
from selfprop.scene import scene_from_dict
from selfprop.workflows.runs import run_scene


def ar1_bias(taus: Sequence[float] = (2.0, 5.0, 20.0), ratios: Sequence[float] = (5, 10, 20, 30, 50, 100, 200, 400),
             replicas: int = 1000, seed: int = 1) -> pd.DataFrame:
    """One row per (tau, n / tau): the mean and median of err / true err, the coverage of
    2-sigma intervals, the mean n / tau_hat the verdict sees, and how often the drift and the
    sampling tests fire on these stationary series."""
    rng = np.random.default_rng(seed)
    rows = []
    for tau in taus:
        phi = (2 * tau - 1) / (2 * tau + 1)
        for r in ratios:
            n = round(r * tau)
            e = rng.standard_normal((replicas, n))
            e[:, 0] /= math.sqrt(1 - phi * phi)
            x = lfilter([1.0], [1.0, -phi], e, axis=1)
            k = np.arange(1, n)
            truth = math.sqrt(1 / (1 - phi * phi) / n * (1 + 2 * np.sum((1 - k / n) * phi**k)))
            est = [mean_with_error(s) for s in x]
            err = np.array([q.err for q in est])
            rows.append({
                "tau": tau, "n_over_tau": r, "n": n,
                "n_over_tau_hat": float(np.mean([q.n / q.tau for q in est])),
                "err_ratio_mean": float(np.mean(err / truth)), "err_ratio_median": float(np.median(err / truth)),
                "coverage_2sigma": float(np.mean(np.abs([q.mean for q in est]) < 2 * err)),
                "drift_alarms": float(np.mean([drift_warning("x", s) is not None for s in x])),
                "sampling_alarms": float(np.mean([sampling_warning("x", s) is not None for s in x])),
            })
    return pd.DataFrame(rows)


def sem_of_length(x: np.ndarray, n: int) -> float:
    """The standard error of an n-sample mean of the stationary process behind the long
    series x: var/n [1 + 2 sum_k (1 - k/n) rho(k)], rho cut at the Sokal window of x."""
    rho = autocorrelation(x)
    tau = integrated_autocorr_time(x)
    w = min(math.ceil(5 * tau), n - 1, rho.size - 1)
    k = np.arange(1, w + 1)
    return math.sqrt(float(x.var()) / n * (1 + 2 * np.sum((1 - k / n) * rho[1 : w + 1])))


def thermo_bias(series: dict[str, np.ndarray], ratios: Sequence[float] = (5, 10, 20, 30, 50, 100)) -> pd.DataFrame:
    """Windows of n = ratio * tau samples cut (without overlap) from each long series: the
    mean of their error bars against :func:`sem_of_length`, and their means' scatter."""
    rows = []
    for name, x in series.items():
        tau = integrated_autocorr_time(x)
        for r in ratios:
            n = round(r * tau)
            m = x.size // n
            if m < 8:
                continue
            est = [mean_with_error(x[i * n:(i + 1) * n]) for i in range(m)]
            truth = sem_of_length(x, n)
            rows.append({"series": name, "tau": tau, "n_over_tau": r, "n": n, "windows": m,
                         "n_over_tau_hat": float(np.mean([q.n / q.tau for q in est])),
                         "err_ratio_mean": float(np.mean([q.err for q in est])) / truth,
                         "drift_alarms": float(np.mean([drift_warning(name, x[i * n:(i + 1) * n]) is not None
                                                        for i in range(m)]))})
    return pd.DataFrame(rows)


def run_summaries(scene: dict[str, Any], seeds: Sequence[int], out: Path) -> list[dict[str, Any]]:
    """``selfprop run`` of one scene at each seed (one LAMMPS process at a time)."""

    rows = []
    for s in seeds:
        d = copy.deepcopy(scene)
        d.setdefault("disks", {})["seed"] = s
        rows.append(run_scene(scene_from_dict(d), out / f"seed{s}"))
    return rows


def seed_ratios(summaries: list[dict[str, Any]], quantities: Sequence[str] = ("E", "abs_M", "order"),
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
                     "steady": int(sum(bool(s.get("steady")) for s in summaries))})
    return pd.DataFrame(rows)


GAS: dict[str, Any] = {"name": "gas", "box": {"L": 15.0, "walls": "dissipative"}, "disks": {"C": 0.45},
       "contact": {"Y": 1.0e5, "gamma": 1.0}, "drive": {"a": 1.0}, "run": {"t_equil": 10.0, "t_measure": 20.0}}
VORTEX: dict[str, Any] = {**GAS, "name": "vortex", "contact": {"Y": 1.0e5, "gamma": 11.0}, "drive": {"a": 5.0}}


#: the calibration's folder: its tables (selfprop.ownership)
CALIBRATION = Kind("calibration", lambda name: name in ("ar1_bias.csv", "thermo_bias.csv", "seed_ratios.csv"))


def run_calibration(out: str | Path, *, force: bool = False) -> list[Path]:
    """Every table of docs/measurement.md into ``out``; returns the files written. Files
    selfprop did not write there are refused unless ``force``, and kept with it."""
    out = Path(out)
    with owning(out, CALIBRATION, force=force):
        return _run_calibration(out)


def _run_calibration(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    ar1_bias().to_csv(out / "ar1_bias.csv", index=False)

    with tempfile.TemporaryDirectory() as tmp:
        tables = []
        for base in (GAS, VORTEX):
            long = copy.deepcopy(base)
            long["run"]["t_measure"] = 600.0
            d = Path(tmp) / f"long-{base['name']}"
            run_scene(scene_from_dict(long), d)
            df = pd.read_parquet(d / "thermo.parquet")
            df = df[df["time"] >= 10.0]
            t = thermo_bias({"E": df["E"].to_numpy(), "|M|": np.abs(df["M"].to_numpy()),
                             "order": df["order"].to_numpy()})
            tables.append(t.assign(state=base["name"]))
        pd.concat(tables).to_csv(out / "thermo_bias.csv", index=False)
        ratios = []
        for base in (GAS, VORTEX):
            sums = run_summaries(base, range(1, 11), Path(tmp) / base["name"])
            ratios.append(seed_ratios(sums, fold_order=base is VORTEX).assign(state=base["name"]))
        pd.concat(ratios).to_csv(out / "seed_ratios.csv", index=False)
    return [out / n for n in ("ar1_bias.csv", "thermo_bias.csv", "seed_ratios.csv")]
