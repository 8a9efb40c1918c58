"""``selfprop calibrate`` and ``selfprop waiting``: the studies behind the verdict's
thresholds (workflows/studies/calibration.py) and the step duration of the reproduction's
sweeps (workflows/studies/waiting.py)."""

from __future__ import annotations

import argparse
from typing import Any

from selfprop.errors import SceneError


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from selfprop.files import writable_dir
    from selfprop.workflows.studies.calibration import run_calibration

    out = writable_dir(args.output)
    for path in run_calibration(out, quick=args.quick, force=args.force):
        print(path)
    return 0


def _cmd_waiting(args: argparse.Namespace) -> int:
    from selfprop.files import writable_dir
    from selfprop.workflows.studies.waiting import analyse, check_output, make_plan, parse_durations, run, summary_lines

    for key, value in (("--seeds", args.seeds), ("--workers", args.workers)):
        if value < 1:
            raise SceneError(key, value, "must be >= 1", f"give {key} 3, say")
    out = writable_dir(args.output)
    check_output(out, args.force)
    plan = make_plan(parse_durations(args.durations), range(1, args.seeds + 1))
    res = analyse(out, plan) if args.analyse else run(out, plan, force=args.force, workers=args.workers)
    for line in summary_lines(res):
        print(line)
    return 1 if res["failures"] else 0


def register(sub: Any) -> None:
    c = sub.add_parser("calibrate", help="the measurements behind the verdict's thresholds (docs/measurement.md)",
                       description="Measure the error bars and the stationarity test on series of known "
                                   "autocorrelation time and on long runs, and the within-run errors against "
                                   "the scatter of seeds: the tables of docs/measurement.md.",
                       epilog="example:\n  selfprop calibrate -o calibration")
    c.add_argument("-o", "--output", default="calibration", help="output directory (default ./calibration)")
    c.add_argument("--quick", action="store_true", help="fewer replicas and shorter runs: a look, not the tables")
    c.add_argument("--force", action="store_true",
                   help="write into a directory holding files selfprop did not write (they are kept)")
    c.set_defaults(func=_cmd_calibrate)

    from selfprop.workflows.studies.waiting import DURATIONS, SEEDS

    w = sub.add_parser("waiting", help="gamma_c and the hysteresis width against the step duration",
                       description="How long a gamma step must wait: gamma_c up and down and the hysteresis width "
                                   "at the reproduction's hysteresis point, one sweep per step duration "
                                   "(docs/reproduction.md).",
                       epilog="examples:\n  selfprop waiting -o waiting --workers 2\n"
                              "  selfprop waiting -o waiting --analyse        # the figure again, no runs")
    w.add_argument("-o", "--output", default="waiting", help="output directory (default ./waiting)")
    w.add_argument("--durations", default=",".join(f"{t:g}" for t in DURATIONS),
                   help="step durations t_step, comma-separated (default %(default)s)")
    w.add_argument("--seeds", type=int, default=len(SEEDS), help="seeds 1..K per duration (default %(default)s)")
    w.add_argument("--workers", type=int, default=1, help="chains at a time (default 1)")
    w.add_argument("--force", action="store_true", help="redo finished runs, write beside foreign files")
    w.add_argument("--analyse", action="store_true",
                   help="no runs: waiting.json and the figure from the sweep tables of an earlier run in DIR")
    w.set_defaults(func=_cmd_waiting)
