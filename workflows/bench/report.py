"""The benchmarks' figures as Markdown: one table per benchmark, with the issue's target
beside each headline number."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

#: targets of issue 6, printed next to the measured figure (never asserted)
TARGETS = {
    "selfprop_vs_propel_self": 1.03,
    "scaling_flatness": 1.30,
    "mpi_speedup_1e6": 1.7,
    "sweep_speedup": 1.8,
    "run_overhead": 0.05,
    "rsa_1e5_s": 10.0,
    "density_vs_plain": 1.10,  # issue 16: the density drive's run within 10 % of the plain drive's
}


def _fmt(x: Any) -> str:
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return "-"
        return f"{x:.3g}" if abs(x) < 1e4 else f"{x:.4g}"
    return str(x)


def table(rows: Sequence[dict[str, Any]], cols: Sequence[str]) -> str:
    """A Markdown table of the given columns."""
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def format_result(res: dict[str, Any]) -> str:
    """Figures of one benchmark, with the issue's target beside each headline number."""
    name = res["name"]
    head = (f"## {name}  ({res['elapsed_s']:.0f} s; load average {res['loadavg_start'][0]:.1f} -> "
            f"{res['loadavg_end'][0]:.1f})")
    out = [head]
    rows = res["rows"]
    if name == "analysis":
        out += res["text"]
    elif name == "drivers":
        drivers = [r for r in rows if r["deck"] != "full-alt"]
        out.append(table(drivers, ["N", "deck", "driver", "copies", "steps", "cpu_ns", "wall_ns", "modify_frac",
                                   "ratio_vs_propel_self", "ratio_range", "drive_cpu_ns",
                                   "drive_ratio_vs_propel_self", "drive_ratio_range"]))
        for r in drivers:
            if r["driver"] == "selfprop":
                out.append(f"selfprop / propel_self, N = {r['N']}, {r['deck']} deck: total "
                           f"{_fmt(r.get('ratio_vs_propel_self'))}, drive alone "
                           f"{_fmt(r.get('drive_ratio_vs_propel_self'))} "
                           f"(target <= {TARGETS['selfprop_vs_propel_self']})")
        variants = [r for r in rows if r["deck"] == "full-alt"]
        if variants:
            out.append("fix selfprop's variants against the plain drive, production decks taking turns in one "
                       "process (cost per disk-step; the drive alone is the cost over no drive):")
            out.append(table(variants, ["N", "driver", "density_every", "steps", "cpu_ns", "modify_frac",
                                        "neigh_frac", "ratio_vs_selfprop", "ratio_vs_selfprop_range",
                                        "drive_cpu_ns", "drive_ratio_vs_selfprop", "drive_ratio_vs_selfprop_range"]))
            for r in variants:
                if r["driver"] == "selfprop_density":
                    out.append(f"density drive (every {r['density_every']}) / plain drive, N = {r['N']}: run "
                               f"{_fmt(r['ratio_vs_selfprop'])} ({r['ratio_vs_selfprop_range']}), drive alone "
                               f"{_fmt(r.get('drive_ratio_vs_selfprop'))} "
                               f"(target: run <= {TARGETS['density_vs_plain']})")
    elif name == "scaling":
        out.append(table(rows, ["N", "steps", "repeats", "cpu_ns", "wall_ns", "neigh_builds", "lammps_mb",
                                "max_rss_mb", "lammps_bytes_per_disk", "rss_bytes_per_disk", "data_file_s",
                                "startup_s"]))
        out.append(f"max/min cost per disk-step: CPU {res['flatness_cpu']:.2f}, wall {res['flatness_wall']:.2f} "
                   f"(target <= {TARGETS['scaling_flatness']})")
        if "marginal_rss_bytes_per_disk" in res:
            out.append(f"marginal memory per disk: {res['marginal_rss_bytes_per_disk']:.0f} B (max RSS), "
                       f"{res['marginal_lammps_bytes_per_disk']:.0f} B (LAMMPS's own count)")
    elif name == "mpi":
        out.append(table(rows, ["N", "ranks", "steps", "loop_s", "wall_ns", "cpu_use", "comm_frac", "speedup",
                                "memory_mb_per_rank"]))
        out.append(f"(target: speedup >= {TARGETS['mpi_speedup_1e6']} at 10^6 disks on 2 ranks)")
    elif name == "sweep":
        out.append(f"chains: {len(res['chain']['grid'])} grid axes {res['chain']['grid']}, N = {res['chain']['N']}, "
                   f"{len(res['chain']['gammas'])} steps each, t_equil = {res['chain']['t_equil']}, "
                   f"t_measure = {res['chain']['t_measure']}")
        cols = ["workers", "chains", "runs", "wall_s", "runs_per_min", "loop_s_total", "loop_inflation",
                "overhead_frac", "speedup", "speedup_est_free_cores"]
        out.append(table(rows, cols))
        if "quick_sample" in res:
            names = ", ".join(res["quick_sample"]["sweeps"])
            out.append(f"the quick reproduction's sweeps {names} (all their chains):")
            out.append(table(res["quick_sample"]["rows"], cols))
        out.append(f"(target: speedup >= {TARGETS['sweep_speedup']} with 2 workers)")
        ov = res["overhead"]
        out.append(f"per-run overhead, N = {ov['N']}, {ov['steps']} steps (loop {ov['loop_s']:.3f} s): fresh "
                   f"{ov['overhead_fresh_s']:.3f} s = {ov['overhead_fresh_frac']:.1%}, continued "
                   f"{ov['overhead_continued_s']:.3f} s = {ov['overhead_continued_frac']:.1%} "
                   f"(target < {TARGETS['run_overhead']:.0%})")
        out.append(f"of which start-up and continuation (render, data file, instance, LAMMPS set-up): fresh "
                   f"{ov['startup_fresh_frac']:.1%}, continued {ov['startup_continued_frac']:.1%}; "
                   f"reading the output (log, table, summary): {ov['output_frac']:.1%}")
        out.append(table([{"piece": k, "seconds": v} for k, v in ov["pieces_s"].items()], ["piece", "seconds"]))
    elif name == "rsa":
        out.append(table(rows, ["N", "C", "L", "time_s", "min_s", "repeats", "disks_per_s", "overlaps"]))
        out.append(f"(target: 10^5 disks under {TARGETS['rsa_1e5_s']:g} s)")
    elif name == "tuning":
        flat = [{**r, **{f"{k}%": 100 * v for k, v in r["sections"].items()}} for r in rows]
        out.append(table(flat, ["N", "group", "variant", "mode", "steps", "samples", "cpu_ns", "wall_ns", "metric",
                                "ratio",
                                "ratio_range", "neigh_builds", "dangerous_builds", "Pair%", "Neigh%", "Modify%",
                                "Output%"]))
    return "\n".join(out) + "\n"
