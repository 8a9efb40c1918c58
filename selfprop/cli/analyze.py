"""``selfprop analyze RUN_DIR_OR_FILES... -o OUT``: parses arguments, calls
:func:`selfprop.analysis.pipeline.analyze`, prints the summary. Bad input raises
:class:`~selfprop.analysis.errors.InputError` (a SceneError), which ``selfprop`` prints as
one line and turns into exit status 2.
"""

from __future__ import annotations

import argparse
import logging
import math
import warnings
from typing import Any

from selfprop.analysis.dump import ENGINES
from selfprop.analysis.errors import InputError

log = logging.getLogger(__name__)

SHOWN = ("N", "C", "gamma", "a", "n_samples", "steady", "n_frames_steady", "E", "M", "abs_M", "order", "phase",
         "phase_note", "En",
         "ks_D_pooled", "kurtosis", "xi", "C_centre", "C_wall")


def _column_map(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        ours, sep, theirs = item.partition("=")
        if not sep or not ours or not theirs:
            raise InputError("--column", item, "is not NAME=COLUMN", "write e.g. --column E=TotEng")
        out[ours] = theirs  # the names are checked with the other options (pipeline.check_options)
    return out


def _cmd_analyze(args: argparse.Namespace) -> int:
    from selfprop.analysis.pipeline import Overrides, analyze, check_options
    from selfprop.files import writable_dir

    over = check_options(Overrides(Y=args.Y, R=args.R, m=args.m, dt=args.dt, t_equil=args.t_equil, gamma=args.gamma,
                                   a=args.a, columns=_column_map(args.column or [])), args.every, cli=True)
    out = writable_dir(args.output)
    # a warning is one line like the errors, not Python's file:line report with its source line
    shown = warnings.formatwarning
    warnings.formatwarning = lambda message, *_, **__: f"selfprop: warning: {message}\n"
    try:
        table = analyze(args.inputs, out, over=over, engine=args.engine, every=args.every,
                        make_figures=not args.no_figures, progress=lambda s: log.info("%s", s),
                        force=args.force)
    finally:
        warnings.formatwarning = shown
    for _, row in table.iterrows():
        print(f"{row['run']}:")
        for key in SHOWN:
            if key not in row or row[key] is None or (isinstance(row[key], float) and math.isnan(row[key])):
                continue
            val = row[key]
            err = row.get(f"{key}_err")
            text = f"{val:.6g}" if isinstance(val, float) else str(val)
            if isinstance(err, float) and math.isfinite(err):
                text += f" +- {err:.2g}"
            print(f"  {key:>16} = {text}")
        for w in row.get("warnings", []):
            log.warning("%s: %s", row["run"], w)
    print(f"wrote {out / 'summary.parquet'}, {out / 'summary.csv'} and per-run tables and figures in {out}/<run>/")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand to the ``selfprop`` parser."""
    p = subparsers.add_parser(
        "analyze", help="observables with error bars, phase and figures of runs, logs and dumps",
        description="Analyse runs: each input is one run (a run directory, a LAMMPS log, a thermo table "
                    ".parquet/.csv, or a LAMMPS dump custom file). Writes OUT/summary.parquet and "
                    "OUT/summary.csv (one row per run, with errors) and OUT/<run>/ tables and figures.",
    )
    p.add_argument("inputs", nargs="+", metavar="RUN_DIR_OR_FILE", help="run directories or files")
    p.add_argument("-o", "--output", required=True, help="output directory")
    p.add_argument("--force", action="store_true",
                   help="write into a directory holding files selfprop did not write (they are kept)")
    p.add_argument("--engine", choices=ENGINES, default="columnar",
                   help="dump reader: columnar (fast, default) or mdanalysis (the reference)")
    p.add_argument("--every", type=int, default=1, help="read every K-th dump frame (default 1)")
    p.add_argument("--no-figures", action="store_true", help="write the tables only")
    p.add_argument("--t-equil", dest="t_equil", type=float, help="discard t < T before the MSER cut "
                   "(default: the scene's run.t_equil, or 0)")
    p.add_argument("--dt", type=float, help="time step, for runs whose log and scene do not say it")
    p.add_argument("--Y", type=float, help="contact stiffness per unit mass, for the elastic energy of dumps")
    p.add_argument("--R", type=float, help="disk radius when the dump has no radius column (default 0.5)")
    p.add_argument("--m", type=float, help="disk mass when the dump has no mass column (default 1)")
    p.add_argument("--gamma", type=float, help="dissipation gamma, for En = E gamma / (N m a)")
    p.add_argument("--a", type=float, help="force factor a, for En")
    p.add_argument("--column", action="append", metavar="NAME=COLUMN",
                   help="take the series NAME (E, KE, M, order) from thermo column COLUMN, e.g. E=TotEng")
    p.set_defaults(func=_cmd_analyze)
