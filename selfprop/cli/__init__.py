"""The ``selfprop`` command line. It parses arguments and calls the library, nothing more.

Bad input (SceneError, missing or unreadable files, an output directory that cannot
be written or lacks the space) prints one line ``selfprop: error: ...`` and exits with
status 2 before any LAMMPS process starts; a failed LAMMPS run exits 1.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shlex
import subprocess
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from selfprop.errors import RunError, SceneError, one_line
from selfprop.files import check_path, writable_dir

if TYPE_CHECKING:
    from selfprop.scene import Scene

log = logging.getLogger(__name__)


def load_scene_file(path: str) -> Scene:
    """selfprop.rundir.load_scene_file, imported when a command needs a scene: ``selfprop
    --help`` stays free of pandas."""
    from selfprop.rundir import load_scene_file as load

    return load(path)


def _cmd_deck(args: argparse.Namespace) -> int:
    from selfprop.deck import portable_plugin, write_deck
    from selfprop.layout import INPUTS
    from selfprop.provenance import scene_identity
    from selfprop.rundir import RunDir
    from selfprop.scene import plugin_styles
    from selfprop.simulate import callback_driven

    scene = load_scene_file(args.scene)
    templates = _templates(args)
    # a deck of LAMMPS's own styles only (output.contacts = false and native drive, walls,
    # integrator) runs in any LAMMPS with the GRANULAR package: no plugin line to write
    plugin_free = not plugin_styles(scene)
    plugin = portable_plugin() if args.portable and not plugin_free else None
    plugin_name = None if plugin is None else plugin.name
    out = writable_dir(args.output)
    rd = RunDir(out, scene_identity(scene, templates), writes=frozenset(INPUTS))
    if rd.check(force=args.force) is not None:
        if args.portable:
            # its in.lmp is the run's own deck, which names no plugin: replacing it would
            # change the record of a finished run
            raise SceneError("-o", str(out), "holds this scene's finished run, whose deck is not the portable one",
                             "write the portable deck to another directory")
        print(f"{out} holds this scene's finished run already: left as it is")
        return 0
    # under the lock: a deck written under a running LAMMPS would replace the files it reads
    with rd.lock():
        if rd.check(force=args.force) is not None:  # finished there since the first look
            return 0
        rd.clear(inputs=True)
        deck = write_deck(scene, out, template_dirs=templates, ident=rd.identity, plugin=plugin_name)
    print(f"wrote {deck.input}, {out / 'data.lmp'}, {out / 'scene.json'}  (N = {scene.N}, C = {scene.C:.4f})")
    if callback_driven(scene):
        print(f"its drive is a Python callback: run it with selfprop run {shlex.quote(args.scene)} -o DIR")
        return 0
    for line in run_hints(out, deck.input.name, portable=plugin.parent if plugin else plugin_free):
        print(line)
    return 0


def run_hints(directory: Path, deck_name: str, *, portable: bool | Path = False) -> list[str]:
    """The exact commands that run a deck by hand, from any working directory; ``portable``:
    the plugin's folder, which another lmp finds through LAMMPS_PLUGIN_PATH (True: a deck of
    LAMMPS's own styles, which needs none)."""
    from selfprop.engine import lmp_command

    cd = f"cd {shlex.quote(str(directory.resolve()))} && "
    lmp = shlex.join(lmp_command())
    lines = [f"run it: {cd}{lmp} -in {deck_name}",
             f"    or: {cd}selfprop lmp -- -in {deck_name}"]
    if isinstance(portable, Path):
        lines.append(f"    or, with any lmp of the same LAMMPS version: {cd}"
                     f"LAMMPS_PLUGIN_PATH={shlex.quote(str(portable))} lmp -in {deck_name}")
    elif portable:
        lines.append(f"    or, with any lmp of the same LAMMPS version: {cd}lmp -in {deck_name}")
    return lines


def _cmd_lmp(args: argparse.Namespace) -> int:
    """The wheel's LAMMPS with selfprop's plugin, from anywhere (no venv on PATH needed)."""
    from selfprop.engine import lmp_command, run_env

    if args.np < 1:
        raise SceneError("--np", args.np, "must be >= 1", "give the number of MPI ranks, e.g. --np 2")
    rest = list(args.lmp_args)
    if rest[:1] == ["--"]:
        rest = rest[1:]
    cmd = [*lmp_command(args.np), *rest]
    log.info("running %s", shlex.join(cmd))
    return subprocess.call(cmd, env=run_env())


def _cmd_run(args: argparse.Namespace) -> int:
    from selfprop.layout import RUN_RECORD
    from selfprop.rundir import scene_from_json
    from selfprop.simulate import output_bytes
    from selfprop.workflows.runs import extend_run, resume_run, run_scene

    if args.np < 1:
        raise SceneError("--np", args.np, "must be >= 1", "give the number of MPI ranks, e.g. --np 2")
    if args.seeds is not None:
        return _run_seeds(args)
    if (args.by is None) != (args.extend is None):
        given, missing = ("--by", "--extend DIR") if args.extend is None else ("--extend", "--by T")
        raise SceneError(given, args.by if args.extend is None else args.extend, f"needs {missing}",
                         "extend a finished run with: selfprop run --extend DIR --by T")
    if args.extend is not None:
        if args.scene is not None or args.output is not None or args.resume is not None:
            raise SceneError("--extend", args.extend, "takes no scene file, -o or --resume",
                             "give only the run directory and --by T: it holds its scene and its deck")
        out = writable_dir(args.extend, key="--extend")
        summary = extend_run(out, args.by, np_ranks=args.np, progress=args.quietness == 0)
        print(f"{out}: measured {args.by:g} time units longer, to t = {summary['t_end']:.6g}")
        _print_summary(summary, out)
        return 0
    if args.resume is not None:
        if args.scene is not None or args.output is not None or args.templates is not None or args.force:
            given = next(a for a in (args.scene, args.output, args.templates, "--force") if a)
            raise SceneError("--resume", given, "takes no scene file, -o, --templates or --force",
                             "give only the run directory: it holds its scene and its deck")
        d = Path(args.resume)
        if not (d / "scene.json").is_file():
            raise SceneError("--resume", str(d), "is not a run directory (no scene.json)",
                             "give the directory of a killed selfprop run")
        out = writable_dir(d, need_bytes=output_bytes(scene_from_json(d / "scene.json", "--resume")),
                            key="--resume")
        complete = (out / RUN_RECORD).is_file()
        summary = resume_run(out, np_ranks=args.np, progress=args.quietness == 0)
        if complete:
            print(f"{out} was complete already: nothing to resume")
        elif summary.get("resumed"):
            last = summary["resumed"][-1]
            print(f"resumed from step {last['step']} ({last['restart']})")
    else:
        if args.scene is None or args.output is None:
            missing = "scene" if args.scene is None else "-o"
            raise SceneError(missing, None, "is missing", "give a scene file and -o DIR, or --resume DIR")
        scene = load_scene_file(args.scene)
        templates = _templates(args)
        out = writable_dir(args.output, need_bytes=output_bytes(scene))
        summary = run_scene(scene, out, np_ranks=args.np, template_dirs=templates, force=args.force,
                            progress=args.quietness == 0,
                            on_reuse=lambda _s: print(f"{out} holds this scene's finished run already "
                                                      "(same identity): reused, nothing was run"))
    _print_summary(summary, out)
    return 0


def _print_summary(summary: Mapping[str, Any], out: Path) -> None:
    """The run's numbers on stdout, its verdict's warnings on stderr (as log records)."""
    kinetic = () if "E" in summary else ("KE", "KE_err")  # a run without the contact tally has no E
    keys = ("N", "C", "gamma", "a", "E", "E_err", *kinetic, "abs_M", "abs_M_err", "order", "order_err", "phase",
            "phase_note", "steady",
            "P_in", "P_diss", "balance_residual", "max_overlap", "wall_time_s")
    for k in keys:
        if k in summary:
            v = summary[k]
            print(f"{k:>18} = {v:.6g}" if isinstance(v, float) else f"{k:>18} = {v}")
    if isinstance(summary.get("measured"), dict):
        m = summary["measured"]
        print(f"{'measured':>18} = until t = {m['t_run']:.6g} ({m['stopped']}, {m['extensions']} extension"
              f"{'s' if m['extensions'] != 1 else ''}; at most {m['t_max']:g})")
    print(f"outputs in {out}: log.lammps thermo.parquet thermo.csv summary.json")
    if summary.get("steady", True) is False:
        log.warning("the measured window is not a steady state (summary.json: steady = false):")
    elif summary.get("steady", True) is None:
        log.warning("the measured window earns no verdict (summary.json: steady = null):")
    for w in summary.get("warnings", []):
        log.warning("%s", w)


def _run_seeds(args: argparse.Namespace) -> int:
    """``selfprop run SCENE --seeds K -o DIR``: K seeds, each in DIR/seed-S, and DIR/ensemble.json."""
    from selfprop.simulate import output_bytes
    from selfprop.workflows.ensemble import ENSEMBLE_JSON, parse_seed_count, run_ensemble, seed_scenes, table_lines

    k = parse_seed_count(args.seeds)
    if args.resume is not None:
        raise SceneError("--resume", args.resume, "takes no --seeds",
                         "resume one seed's run: selfprop run --resume DIR/seed-S, then run --seeds again")
    if args.scene is None or args.output is None:
        missing = "scene" if args.scene is None else "-o"
        raise SceneError(missing, None, "is missing", "give a scene file and -o DIR with --seeds")
    scene = load_scene_file(args.scene)
    seed_scenes(scene, k)  # the seed range, before the disk is probed
    out = writable_dir(args.output, need_bytes=k * output_bytes(scene))
    result = run_ensemble(scene, out, k, np_ranks=args.np, template_dirs=_templates(args), force=args.force,
                          on_reuse=lambda seed, _s: print(f"seed {seed}: finished run reused"))
    for line in table_lines(result):
        print(line)
    print(f"runs in {out}/seed-S; the ensemble in {out / ENSEMBLE_JSON}")
    agg = result["aggregate"]
    if not agg["steady"]:
        seeds = [result["seeds"][i] for i in agg["not_steady"]]
        log.warning("%d of %d measured windows are not a steady state (seeds %s); the means include them",
                    agg["n_not_steady"], agg["n_runs"], ", ".join(map(str, seeds)))
    for w in agg["warnings"]:
        log.warning("%s (%d of %d runs)", w["text"], w["runs"], agg["n_runs"])
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from selfprop.info import info

    data = info()
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        for k, v in data.items():
            if isinstance(v, dict):
                print(f"{k}:")
                for kk, vv in v.items():
                    print(f"  {kk}: {vv}")
            else:
                print(f"{k}: {v}")
    return 0


def _templates(args: argparse.Namespace) -> list[Path] | None:

    if getattr(args, "templates", None):
        d = check_path("--templates", args.templates)
        if not d.is_dir():
            raise SceneError("--templates", str(d), "is not a directory", "give a folder holding deck.lmp.j2 overrides")
        return [d]
    return None


USAGE = """\
Simulate self-driven inelastic disks (Limon Duparcmeur, Herrmann & Troadec 1995) in
LAMMPS: scenes in the study's parameters become decks and runs; sweeps, the study's six
experiments, analyses of any 2D LAMMPS dump, movies and benchmarks."""

WORKFLOW = """\
start here:
  selfprop examples ex                                    the example scenes and sweeps, written into ex/
  selfprop run ex/gas.toml -o runs/gas                    one run of a scene file
  selfprop sweep ex/hysteresis.toml -o runs/h             gamma up and down, a chain per grid point
  selfprop status runs/h                                  which chains are done, running or failed
  selfprop plot runs/h -o h.png                           E, |M| and order against gamma, per chain and leg
  selfprop analyze runs/gas -o runs/gas-analysis          observables with error bars, phase, figures
  selfprop movie runs/vortex -o vortex.gif                an animation of a run's dump
  selfprop reproduce --quick -o reproduction              the study's experiments, figures and report

Each command has its own help: selfprop COMMAND --help. Bad input stops with one line
'selfprop: error: KEY = VALUE: problem; fix' and exit status 2; a failed LAMMPS run exits 1.
The scene keys are in the README; the model in docs/model.md."""

#: description and example of every command: (description, epilog)
COMMAND_HELP: dict[str, tuple[str, str]] = {
    "deck": ("Write the LAMMPS input of a scene (in.lmp, data.lmp, scene.json) without running it, and print "
             "the exact command that runs it.",
             "example:\n  selfprop deck examples/gas.toml -o runs/gas\n"
             "  selfprop deck examples/gas.toml -o runs/gas-portable --portable   # for another lmp of the "
             "same LAMMPS version"),
    "run": ("Render a scene, run it in LAMMPS and summarise it: log.lammps, thermo.parquet, thermo.csv and "
            "summary.json (averages with error bars) in the run directory.",
            "examples:\n  selfprop run examples/gas.toml -o runs/gas\n"
            "  selfprop run examples/gas.toml -o runs/gas2 --np 2     # 2 MPI ranks\n"
            "  selfprop run --resume runs/gas                          # continue a killed run\n"
            "  selfprop run examples/gas.toml -o runs/gas-seeds --seeds 3   # 3 seeds, mean and errors"),
    "info": ("Show the LAMMPS version and packages, and whether selfprop's plugin styles load.",
             "example:\n  selfprop info --json"),
    "lmp": ("Run the LAMMPS executable of selfprop's environment, with the plugin found, from any directory: "
            "everything after -- goes to lmp.",
            "examples:\n  cd runs/gas && selfprop lmp -- -in in.lmp\n  selfprop lmp --np 2 -- -in in.lmp"),
    "sweep": ("Run a sweep file: every grid point is a chain of runs along the continuation axis, each step "
              "starting from the previous step's restart file. Completed steps are reused on a rerun.",
              "example:\n  selfprop sweep examples/hysteresis.toml -o runs/hysteresis\n"
              "  selfprop sweep examples/phase-slice.toml -o runs/phase --workers 2"),
    "status": ("List the chains of a sweep directory, one line each: done, reused (the last sweep found every "
               "step done), running (its lock is held), failed (a step left FAILED), incomplete or pending; "
               "then a total. It reads the files only, so it works while the sweep runs.",
               "examples:\n  selfprop status runs/hysteresis\n"
               "  selfprop status reproduction/runs      # the chains of every sweep of a reproduction"),
    "reproduce": ("Run the six experiments of the 1995 study and write fig1-fig6, report.md and report.json.",
                  "examples:\n  selfprop reproduce --quick -o reproduction        # about 2 minutes on 2 cores\n"
                  "  selfprop reproduce --full -o reproduction-full    # the study's resolution"),
    "analyze": ("", "examples:\n  selfprop analyze runs/gas -o runs/gas-analysis\n"
                    "  selfprop analyze log.lammps dump.lammpstrj -o out --Y 1e5 --gamma 1 --a 1"),
    "accuracy": ("Measure the errors and the cost of each integrator against the time step dt = tc/k, and "
                 "derive the dt rule (docs/accuracy.md).",
                 "example:\n  selfprop accuracy --quick -o accuracy-smoke"),
    "bench": ("Benchmarks measured side by side in one run (ratios are medians of interleaved repeats).",
              "example:\n  selfprop bench drivers --quick"),
    "movie": ("", "examples:\n  selfprop movie runs/vortex -o vortex.gif\n"
                  "  selfprop movie runs/vortex/dump.lammpstrj -o vortex.mp4 --fps 20 --every 2"),
}
FORCE_HELP = ("replace what selfprop wrote in the output directory (another scene's run, files of its names); "
              "other files are kept")


_BAD_VALUE = re.compile(r"argument (?:\S+/)?(\S+): invalid (\w+) value: (.*)")
_BAD_CHOICE = re.compile(r"argument (?:\S+/)?(\S+): invalid choice: ('.*?'|\S+) \(choose from (.*)\)")
_TYPE_WORDS = {"int": "is not a whole number", "float": "is not a number"}


def usage_error(prog: str, message: str) -> str:
    """An argparse complaint as one line: ``KEY = VALUE: problem; fix`` for a value of the
    wrong type or outside the choices, else argparse's words and where the help is."""
    command = prog.removeprefix("selfprop").strip() or "selfprop"
    see = f"see selfprop {command} --help" if command != "selfprop" else "see selfprop --help"
    m = _BAD_CHOICE.fullmatch(message)
    if m:
        return f"{m.group(1)} = {m.group(2)}: is not one of the choices; choose from {m.group(3)}"
    m = _BAD_VALUE.fullmatch(message)
    if m:
        what = _TYPE_WORDS.get(m.group(2), f"is not a valid {m.group(2)}")
        return f"{m.group(1)} = {m.group(3)}: {what}; {see}"
    return f"{command}: {one_line(message)}; {see}"


class _Parser(argparse.ArgumentParser):
    """argparse, whose errors are one line like every other refusal (no usage block)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"selfprop: error: {usage_error(self.prog, message)}\n")


def build_parser() -> argparse.ArgumentParser:
    from selfprop.version import __version__

    p = _Parser(prog="selfprop", description=USAGE, epilog=WORKFLOW,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"selfprop {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, dest="verbosity",
                   help="progress lines (-v), and debugging detail (-vv)")
    p.add_argument("-q", "--quiet", action="count", default=0, dest="quietness",
                   help="errors only: no warnings, no progress")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("deck", help="write DIR/in.lmp, the data file and scene.json")
    d.add_argument("scene", help="scene TOML file (or the scene.json of a run directory)")
    d.add_argument("-o", "--output", required=True, help="output directory")
    d.add_argument("--templates", help="directory of user templates searched before the packaged ones")
    d.add_argument("--portable", action="store_true",
                   help="a deck with no absolute path, for an lmp outside this environment: it names the plugin, "
                        "which that lmp loads from LAMMPS_PLUGIN_PATH (docs/plugin-build.md)")
    d.add_argument("--force", action="store_true", help=FORCE_HELP)
    d.set_defaults(func=_cmd_deck)

    r = sub.add_parser("run", help="render, run and summarise a scene")
    r.add_argument("scene", nargs="?", help="scene TOML file (or the scene.json of a run directory)")
    r.add_argument("-o", "--output", help="run directory")
    r.add_argument("--np", type=int, default=1, help="MPI ranks (through the wheel's mpirun)")
    r.add_argument("--templates", help="directory of user templates searched before the packaged ones")
    r.add_argument("--extend", metavar="DIR",
                   help="measure the finished run in DIR longer, in place (it must hold its final restart file: "
                        "runs measured until_steady and sweep steps do), by --by T time units")
    r.add_argument("--by", type=float, metavar="T", help="with --extend: the time units to add")
    r.add_argument("--resume", metavar="DIR",
                   help="continue the killed run in DIR from its last restart file ([output] restart_every)")
    r.add_argument("--seeds", metavar="K",
                   help="K independent runs at disks.seed = S .. S+K-1, each in DIR/seed-S, and DIR/ensemble.json: "
                        "the mean over seeds with its standard error beside the within-run errors")
    r.add_argument("--force", action="store_true", help=FORCE_HELP)
    r.set_defaults(func=_cmd_run)

    i = sub.add_parser("info", help="LAMMPS version, packages, plugin location")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=_cmd_info)

    lm = sub.add_parser("lmp", help="run this environment's lmp with the plugin: selfprop lmp -- -in in.lmp")
    lm.add_argument("--np", type=int, default=1, help="MPI ranks (through the wheel's mpirun)")
    lm.add_argument("lmp_args", nargs=argparse.REMAINDER, metavar="-- LMP_ARGS", help="arguments of lmp")
    lm.set_defaults(func=_cmd_lmp)

    for register in _extensions():
        register(sub)
    _document(sub)
    return p


def _document(sub: Any) -> None:
    """Give every command its description and example (the extensions register theirs bare)."""
    for name, parser in sub.choices.items():
        description, example = COMMAND_HELP.get(name, ("", ""))
        if description and not parser.description:
            parser.description = description
        if example and not parser.epilog:
            parser.epilog = example
        parser.formatter_class = argparse.RawDescriptionHelpFormatter


def _extensions() -> list[Callable[[Any], None]]:
    """Subcommands that live in the analysis and workflows parts of the package."""
    regs: list[Callable[[Any], None]] = []
    for mod in (
        "selfprop.cli.analyze",
        "selfprop.cli.sweep",
        "selfprop.cli.accuracy",
        "selfprop.cli.bench",
        "selfprop.cli.explore",
        "selfprop.cli.studies",
        "selfprop.cli.movie",
        "selfprop.cli.export",
        "selfprop.cli.examples",
        "selfprop.cli.plot",
    ):
        try:
            module = __import__(mod, fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
            continue
        regs.append(module.register)
    return regs


class _StderrHandler(logging.Handler):
    """Writes to the sys.stderr of the moment, which callers and tests may swap."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
        except Exception:
            self.handleError(record)


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"selfprop: {record.levelname.lower()}: {msg}"
        if record.levelno < logging.INFO:
            return f"selfprop: [{record.name}] {msg}"
        return f"selfprop: {msg}"


def configure_logging(verbosity: int) -> None:
    """The ``selfprop`` loggers at -q (errors), default (warnings), -v (progress), -vv (debug)."""
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(
        max(-1, min(verbosity, 2)), logging.DEBUG)
    root = logging.getLogger("selfprop")
    for h in [h for h in root.handlers if isinstance(h, _StderrHandler)]:
        root.removeHandler(h)
    handler = _StderrHandler()
    handler.setFormatter(_Formatter())
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False  # one line per record, whatever the caller set up on the root logger


def _warning_line(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """A Python warning (e.g. a truncated dump) as one ``selfprop: warning:`` line."""
    logging.getLogger("selfprop").warning("%s", message)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbosity - args.quietness)
    try:
        # scoped: a caller's warning filters (pytest's "error" among them) still apply
        with warnings.catch_warnings():
            if args.quietness:
                warnings.simplefilter("ignore")
            if argv is None:  # the selfprop program itself, not a caller that may record warnings
                warnings.showwarning = _warning_line
            return int(args.func(args))
    except SceneError as exc:
        print(f"selfprop: error: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"selfprop: run failed: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # the reader of the output left (selfprop ... | head); the work itself is done
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # e.g. the disk filled up while the results were written
        print(f"selfprop: {args.command} failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
