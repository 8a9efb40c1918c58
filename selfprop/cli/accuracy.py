"""``selfprop accuracy``: the accuracy-cost study of the time step (workflows/studies/accuracy.py),
and with ``--stiffness`` the stiffness at fixed restitution (workflows/studies/stiffness.py)."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_accuracy(args: argparse.Namespace) -> int:
    from selfprop.errors import SceneError
    from selfprop.files import writable_dir
    from selfprop.workflows.studies.accuracy import rule_text, run_study
    from selfprop.workflows.studies.accuracy_config import FULL, QUICK

    if args.jobs < 1:
        raise SceneError("--jobs", args.jobs, "must be >= 1", "give the number of runs at a time, e.g. --jobs 2")
    out = writable_dir(args.output)
    cfg = QUICK if args.quick else FULL
    if args.stiffness:
        from selfprop.workflows.studies.stiffness import QUICK_STIFFNESS, STIFFNESS, run_stiffness

        st = QUICK_STIFFNESS if args.quick else STIFFNESS
        print(f"stiffness study ({'quick' if args.quick else 'full'}): Y in "
              f"{', '.join(f'{y:g}' for y in st.Y_values)} at fixed restitution -> {out}")
        files = run_stiffness(out, cfg, st, progress=print if args.verbose else None, force=args.force)
        print("\n".join(str(p) for p in files.values()))
        return 0
    print(f"accuracy study ({'quick' if args.quick else 'full'}): dt = tc/k, k in "
          f"{', '.join(f'{k:g}' for k in cfg.k_values)}; {', '.join(cfg.integrators)} -> {out}")
    result = run_study(out, cfg, jobs=args.jobs, progress=print if args.verbose else None, force=args.force)
    print(f"done in {result.wall_s:.0f} s: {', '.join(str(p) for p in result.files.values())}")
    print(rule_text(result.rule, cfg.tolerance))
    if args.quick:
        print("(--quick runs are too short for conclusions: use the full study for the dt rule)")
    return 0


def register(sub: Any) -> None:
    a = sub.add_parser("accuracy", help="errors and cost of each integrator against dt = tc/k; the dt rule")
    a.add_argument("-o", "--output", default="accuracy", help="output directory (default: ./accuracy)")
    a.add_argument("--quick", action="store_true", help="3 time steps, short runs: a smoke test (about a minute)")
    a.add_argument("--jobs", type=int, default=1,
                   help="steady-state runs at a time (default 1: timings need an otherwise idle core)")
    a.add_argument("--stiffness", action="store_true",
                   help="the stiffness study instead: Y moved at fixed restitution, the biases' hard-disk limit "
                        "and the transition against Y (docs/accuracy.md)")
    a.add_argument("--force", action="store_true",
                   help="write into a directory holding files selfprop did not write (they are kept)")
    a.add_argument("-v", "--verbose", action="store_true", help="print each run as it finishes")
    a.set_defaults(func=_cmd_accuracy)
