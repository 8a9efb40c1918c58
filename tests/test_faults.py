"""Faults: a catalogue of bad inputs (exit 2, one line naming key, value and fix, no
LAMMPS process), LAMMPS failing mid-run (its own message, the run directory, partial
outputs kept, the run marked failed; a sweep goes on), output directories that cannot
be written."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import selfprop.engine
import selfprop.simulate
import selfprop.workflows.refine
from selfprop import cli
from selfprop.errors import RunError
from selfprop.layout import FAILED, SUMMARY
from selfprop.rundir import RunDir
from selfprop.scene import load_scene
from selfprop.workflows.runs import run_scene

SELFPROP = str(Path(sys.executable).parent / "selfprop")

#: 12 soft disks for half a time unit: a fraction of a second when it runs at all
BASE = """\
name = "base"
[box]
L = 6.0
[disks]
N = 12
seed = 3
[contact]
Y = 2.0e4
gamma = 1.0
[drive]
a = 1.0
[run]
dt = "tc/25"
t_equil = 0.2
t_measure = 0.3
thermo_every = 50
"""


def edit(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def section(name: str, body: str) -> str:
    """BASE with lines added at the end of one of its sections."""
    head = f"[{name}]\n"
    if head not in BASE:
        return BASE + head + body
    i = BASE.index(head) + len(head)
    return BASE[:i] + body + BASE[i:]


# ------------------------------------------------------------------ catalogue
@dataclass(frozen=True)
class Bad:
    """argv (with {scene}, {sweep}, {out}, {tmp} placeholders), the files to write first,
    and the start of the message: ``key = value: ``."""

    argv: tuple[str, ...]
    expect: str
    scene: str | None = BASE
    sweep: str | None = None
    setup: Callable[[Path], None] | None = None


def run_bad(text: str, expect: str) -> Bad:
    return Bad(("run", "{scene}", "-o", "{out}"), expect, scene=text)


def sweep_bad(text: str, expect: str, scene: str | None = BASE) -> Bad:
    return Bad(("sweep", "{sweep}", "-o", "{out}"), expect, scene=scene, sweep=text)


SWEEP = ('base = "scene.toml"\n[grid]\n"drive.a" = [1.0, 2.0]\n'
         '[continuation]\nkey = "contact.gamma"\nvalues = [1.0, 2.0]\n')


def _write(path: Path, text: str) -> None:
    path.write_text(text)


def _fifo(tmp: Path) -> None:
    os.mkfifo(tmp / "fifo.toml")


def _latin1(tmp: Path) -> None:
    (tmp / "latin1.toml").write_bytes(BASE.replace('"base"', '"b\xe4se"').encode("latin-1"))


def _blocker(tmp: Path) -> None:
    (tmp / "a_file").write_text("not a directory\n")


def _deck_only(tmp: Path) -> None:
    assert cli.main(["deck", str(tmp / "scene.toml"), "-o", str(tmp / "deck_only")]) == 0


def _sweep_step(tmp: Path) -> None:
    _deck_only(tmp)
    info = json.loads((tmp / "deck_only" / "scene.json").read_text())
    (tmp / "deck_only" / "scene.json").write_text(json.dumps({**info, "continues_from": "../000-up-1/restart.end"}))


CATALOGUE: dict[str, Bad] = {
    # wrong types
    "L string": run_bad(edit("L = 6.0", 'L = "six"'), "box.L = 'six': must be a number"),
    "L boolean": run_bad(edit("L = 6.0", "L = true"), "box.L = True: must be a number"),
    "L list": run_bad(edit("L = 6.0", "L = [6.0]"), "box.L = [6.0]: must be a number"),
    "N float": run_bad(edit("N = 12", "N = 2.5"), "disks.N = 2.5: must be an integer"),
    "Y string": run_bad(edit("Y = 2.0e4", 'Y = "stiff"'), "contact.Y = 'stiff': must be a number"),
    "seed float": run_bad(edit("seed = 3", "seed = 1.5"), "disks.seed = 1.5: must be an integer"),
    "name number": run_bad("name = 5\n" + BASE.split("\n", 1)[1], "name = 5: must be a string"),
    "section scalar": run_bad(BASE.replace("[box]\nL = 6.0\n", "").replace('name = "base"\n', 'name = "b"\nbox = 3\n'),
                              "box = 3: must be a table"),
    "flag string": run_bad(section("contact", 'allow_overdamped = "yes"\n'),
                           "contact.allow_overdamped = 'yes': must be true or false"),
    "restart_every float": run_bad(section("output", "restart_every = 2.5\n"),
                                   "output.restart_every = 2.5: must be an integer"),
    # negative, zero and non-finite sizes
    "L negative": run_bad(edit("L = 6.0", "L = -6.0"), "box.L = -6.0: must be > 0"),
    "L zero": run_bad(edit("L = 6.0", "L = 0"), "box.L = 0: must be > 0"),
    "L infinite": run_bad(edit("L = 6.0", "L = inf"), "box.L = inf: must be finite"),
    "R zero": run_bad(section("disks", "R = 0.0\n"), "disks.R = 0.0: must be > 0"),
    "m negative": run_bad(section("disks", "m = -1.0\n"), "disks.m = -1.0: must be > 0"),
    "Y zero": run_bad(edit("Y = 2.0e4", "Y = 0.0"), "contact.Y = 0.0: must be > 0"),
    "gamma negative": run_bad(edit("gamma = 1.0", "gamma = -1.0"), "contact.gamma = -1.0: must be >= 0"),
    "gamma nan": run_bad(edit("gamma = 1.0", "gamma = nan"), "contact.gamma = nan: must be finite"),
    "a negative": run_bad(edit("a = 1.0\n[run]", "a = -1.0\n[run]"), "drive.a = -1.0: must be >= 0"),
    "t_equil negative": run_bad(edit("t_equil = 0.2", "t_equil = -1.0"), "run.t_equil = -1.0: must be >= 0"),
    "nothing to run": run_bad(edit("t_equil = 0.2\nt_measure = 0.3", "t_equil = 0.0\nt_measure = 0.0"),
                              "run.t_measure = 0.0: leaves nothing to run"),
    "thermo_every zero": run_bad(edit("thermo_every = 50", "thermo_every = 0"), "run.thermo_every = 0: must be >= 1"),
    "dump_every negative": run_bad(section("output", "dump_every = -1\n"), "output.dump_every = -1: must be >= 0"),
    "init_speed zero": run_bad(section("disks", "init_speed = 0.0\n"), "disks.init_speed = 0.0: must be > 0"),
    # unknown keys and choices
    "unknown key": run_bad(edit("gamma = 1.0", "gama = 1.0"), "contact.gama = 1.0: is not a scene key"),
    "unknown section": run_bad(BASE + "[boxx]\nL = 1\n", "boxx = {'L': 1}: is not a scene section"),
    "unknown walls": run_bad(section("box", 'walls = "sticky"\n'), "box.walls = 'sticky': is not allowed"),
    "unknown wall fix": run_bad(section("box", 'wall_fix = "wall/region"\n'),
                                "box.wall_fix = 'wall/region': is not allowed"),
    "unknown driver": run_bad(section("drive", 'driver = "magic"\n'), "drive.driver = 'magic': is not allowed"),
    "unknown integrator": run_bad(section("run", 'integrator = "rk4"\n'), "run.integrator = 'rk4': is not allowed"),
    "unknown dump field": run_bad(section("output", 'dump_every = 10\ndump_fields = ["q"]\n'),
                                  "output.dump_fields = 'q': is not a dump field"),
    "rest needs selfprop": run_bad(section("drive", 'driver = "propel_self"\nrest = "random"\n'),
                                   "drive.rest = 'random': is only implemented by driver = 'selfprop'"),
    # packing fractions beyond the initial state's reach, N = 0, tiny boxes
    "C beyond rsa": run_bad(edit("N = 12", 'C = 0.53\ninit = "rsa"'), "disks.C = 0.53: gives C = 0.5236 beyond"),
    "C beyond square": run_bad(edit("N = 12", 'C = 0.8\ninit = "square"'), "disks.C = 0.8: gives C = 0.8072 beyond"),
    "C beyond triangular": run_bad(edit("N = 12", 'C = 0.95\ninit = "triangular"'), "disks.C = 0.95: gives C"),
    "N beyond square lattice": run_bad(edit("L = 6.0", "L = 6.5").replace("N = 12", 'N = 37\ninit = "square"'),
                                       "disks.N = 37: gives N = 37, more than the 36 disks"),
    "C negative": run_bad(edit("N = 12", "C = -0.1"), "disks.C = -0.1: must be > 0"),
    "N zero": run_bad(edit("N = 12", "N = 0"), "disks.N = 0: must be >= 1"),
    "N negative": run_bad(edit("N = 12", "N = -3"), "disks.N = -3: must be >= 1"),
    "N and C disagree": run_bad(edit("N = 12", "N = 12\nC = 0.4"), "disks.N = 12: disagrees with C = 0.4"),
    "L below a diameter": run_bad(edit("L = 6.0", "L = 0.8"), "box.L = 0.8: is below a disk diameter 2R = 1"),
    "L missing": run_bad(edit("L = 6.0\n", ""), "box.L = None: is missing"),
    "disks overlap": run_bad(edit("N = 12", "positions = [[1.0, 1.0], [1.2, 1.0]]"),
                             "disks.positions[1] = [1.2, 1.0]: overlaps disk 0"),
    "disk in a wall": run_bad(edit("N = 12", "positions = [[0.2, 1.0]]"),
                              "disks.positions[0] = [0.2, 1.0]: overlaps a wall"),
    # time steps and dissipation
    "dt above tc/5": run_bad(edit('dt = "tc/25"', 'dt = "tc/2"'), "run.dt = 'tc/2': is 0.007854, above tc/5"),
    "dt number too large": run_bad(edit('dt = "tc/25"', "dt = 0.01"), "run.dt = 0.01: is 0.01, above tc/5"),
    "dt unresolved dashpot": run_bad(edit('dt = "tc/25"', 'dt = "tc/5"').replace("gamma = 1.0", "gamma = 150.0"),
                                     "run.dt = 'tc/5': is 0.003142, so 2*gamma"),
    "dt not tc/K": run_bad(edit('dt = "tc/25"', 'dt = "tc/abc"'), "run.dt = 'tc/abc': has no number after tc/"),
    "dt negative": run_bad(edit('dt = "tc/25"', "dt = -1e-4"), "run.dt = -0.0001: must be > 0"),
    "overdamped gamma": run_bad(edit("gamma = 1.0", "gamma = 500.0"),
                                "contact.gamma = 500.0: is at or above critical damping sqrt(2Y) = 200"),
    "overdamped gamma_n": run_bad(section("contact", "gamma_n = 1000.0\n"), "contact.gamma_n = 1000.0: is at or above"),
    "sample_every not dividing": run_bad(section("run", "sample_every = 7\n"),
                                         "run.sample_every = 7: does not divide thermo_every = 50"),
    "overlap_limit above 1": run_bad(section("run", "overlap_limit = 1.5\n"),
                                     "run.overlap_limit = 1.5: must be below 1"),
    # seeds out of LAMMPS's range
    "seed zero": run_bad(edit("seed = 3", "seed = 0"), "disks.seed = 0: is outside LAMMPS's seed range"),
    "seed too large": run_bad(edit("seed = 3", "seed = 900000001"), "disks.seed = 900000001: is outside"),
    "seed negative": run_bad(edit("seed = 3", "seed = -7"), "disks.seed = -7: is outside"),
    # files that are missing, unreadable or not TOML
    "missing file": Bad(("run", "{tmp}/nowhere.toml", "-o", "{out}"),
                        "scene file = '{tmp}/nowhere.toml': does not exist"),
    "directory as file": Bad(("run", "{tmp}", "-o", "{out}"), "scene file = '{tmp}': is a directory"),
    "fifo as file": Bad(("run", "{tmp}/fifo.toml", "-o", "{out}"),
                        "scene file = '{tmp}/fifo.toml': is not a regular file", setup=_fifo),
    "not utf-8": Bad(("run", "{tmp}/latin1.toml", "-o", "{out}"),
                     "scene file = '{tmp}/latin1.toml': is not UTF-8 text (byte 0xe4 on line 1)", setup=_latin1),
    "toml syntax": run_bad(BASE + "[disks\n", "scene file = '{tmp}/scene.toml': is not valid TOML"),
    "empty file": run_bad("", "box.L = None: is missing"),
    "deck: toml syntax": Bad(("deck", "{scene}", "-o", "{out}"), "scene file = '{tmp}/scene.toml': is not valid TOML",
                             scene="L = = 3\n"),
    "scene.json not json": Bad(("run", "{tmp}/x.json", "-o", "{out}"), "scene file = '{tmp}/x.json': is not valid JSON",
                               setup=lambda t: _write(t / "x.json", "{nope")),
    # sweeps
    "sweep axis no scene key": sweep_bad(SWEEP.replace('"drive.a"', '"drive.force"'),
                                         "drive.force = 1.0: is not a scene key"),
    "sweep axis no section": sweep_bad(SWEEP.replace('"drive.a"', '"force"'), "force = 1.0: is not a scene key"),
    "sweep continuation key": sweep_bad(SWEEP.replace('key = "contact.gamma"', 'key = "contact.gama"'),
                                        "continuation.key = 'contact.gama': names no scene key"),
    "sweep grid value": sweep_bad(SWEEP.replace('"drive.a" = [1.0, 2.0]', '"disks.seed" = [1, 0]'),
                                  "disks.seed = 0: (grid point {'disks.seed': 0}"),
    "sweep empty values": sweep_bad(SWEEP.replace("values = [1.0, 2.0]", "values = []"),
                                    "continuation.values = []: must be a non-empty list"),
    "sweep unknown key": sweep_bad(SWEEP + "[extra]\nx = 1\n", "extra = {'x': 1}: is not a sweep key"),
    "sweep toml syntax": sweep_bad(SWEEP + "[grid\n", "sweep file = '{tmp}/sweep.toml': is not valid TOML"),
    "sweep missing base": sweep_bad(SWEEP, "scene file = '{tmp}/scene.toml': does not exist", scene=None),
    "sweep file directory": Bad(("sweep", "{tmp}", "-o", "{out}"), "sweep file = '{tmp}': is a directory"),
    "sweep workers zero": Bad(("sweep", "{sweep}", "-o", "{out}", "--workers", "0"), "--workers = 0: must be >= 1",
                              sweep=SWEEP),
    # options and output directories
    "np zero": Bad(("run", "{scene}", "-o", "{out}", "--np", "0"), "--np = 0: must be >= 1"),
    "templates missing": Bad(("run", "{scene}", "-o", "{out}", "--templates", "{tmp}/none"),
                             "--templates = '{tmp}/none': is not a directory"),
    "no output": Bad(("run", "{scene}"), "-o = None: is missing"),
    "output under a file": Bad(("run", "{scene}", "-o", "{tmp}/a_file/out"),
                               "-o = '{tmp}/a_file/out': cannot be written (Not a directory): {tmp}/a_file is a file",
                               setup=_blocker),
    "output is a file": Bad(("run", "{scene}", "-o", "{tmp}/a_file"), "-o = '{tmp}/a_file': is a file, not a directory",
                            setup=_blocker),
    "output in /proc": Bad(("run", "{scene}", "-o", "/proc/selfprop-out"),
                           "-o = '/proc/selfprop-out': cannot be written"),
    "resume no run directory": Bad(("run", "--resume", "{tmp}"), "--resume = '{tmp}': is not a run directory"),
    "resume and a scene": Bad(("run", "{scene}", "--resume", "{tmp}"), "--resume = '{tmp}/scene.toml': takes no scene"),
    "resume without restarts": Bad(("run", "--resume", "{tmp}/deck_only"),
                                   "--resume = '{tmp}/deck_only': holds no complete restart file", setup=_deck_only),
    "resume a sweep step": Bad(("run", "--resume", "{tmp}/deck_only"),
                               "--resume = '{tmp}/deck_only': is a step of a sweep", setup=_sweep_step),
}


def no_lammps(*args: Any, **kwargs: Any) -> Any:
    raise AssertionError(f"a LAMMPS process was started: {args}")


@pytest.fixture
def forbid_lammps(monkeypatch: pytest.MonkeyPatch) -> Callable[[], None]:
    """Arms a ban: every way this package starts LAMMPS, made to fail the test."""
    return lambda: _forbid(monkeypatch)


def _forbid(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(subprocess, "Popen", no_lammps)
    for module in (selfprop.engine, selfprop.simulate):
        for name in ("open_lammps", "run_lmp", "run_inprocess", "restart_step"):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, no_lammps)
    monkeypatch.setattr(selfprop.workflows.refine, "execute_chains", no_lammps)


def materialise(case: Bad, tmp: Path) -> tuple[list[str], str, Path]:
    if case.scene is not None:
        (tmp / "scene.toml").write_text(case.scene)
    if case.sweep is not None:
        (tmp / "sweep.toml").write_text(case.sweep)
    if case.setup is not None:
        case.setup(tmp)
    out = tmp / "out"
    subs = {"{scene}": str(tmp / "scene.toml"), "{sweep}": str(tmp / "sweep.toml"),
            "{out}": str(out), "{tmp}": str(tmp)}

    def fill(s: str) -> str:
        for k, v in subs.items():
            s = s.replace(k, v)
        return s

    return [fill(a) for a in case.argv], fill(case.expect), out


def check_one_line(err: str, expect: str) -> None:
    assert err.endswith("\n") and err.count("\n") == 1, err
    line = err.rstrip("\n")
    assert line.startswith(f"selfprop: error: {expect}"), line
    # key = value: problem; fix -- the fix is the text after the last "; "
    assert " = " in line and ": " in line.split(" = ", 1)[1]
    fix = line.rsplit("; ", 1)[-1]
    assert "; " in line and len(fix) >= 5 and fix != line, line


def test_catalogue_is_large() -> None:
    assert len(CATALOGUE) >= 30


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_bad_input(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                   forbid_lammps: Callable[[], None]) -> None:
    case = CATALOGUE[name]
    argv, expect, out = materialise(case, tmp_path)
    capsys.readouterr()  # what the setup printed
    forbid_lammps()
    rc = cli.main(argv)
    captured = capsys.readouterr()
    assert rc == 2, captured
    check_one_line(captured.err, expect)
    assert captured.out == ""
    assert not list(tmp_path.rglob("log.lammps"))
    assert not (out / "in.lmp").exists()


@pytest.mark.parametrize("name", ["dt above tc/5", "fifo as file", "sweep axis no scene key"])
def test_bad_input_through_the_installed_command(name: str, tmp_path: Path) -> None:
    argv, expect, out = materialise(CATALOGUE[name], tmp_path)
    proc = subprocess.run([SELFPROP, *argv], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 2
    check_one_line(proc.stderr, expect)
    assert not list(tmp_path.rglob("log.lammps")) and not (out / "in.lmp").exists()


def test_a_full_disk_is_refused_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch,
                                               forbid_lammps: Callable[[], None]) -> None:
    """'Full' cannot be made without mounting a tiny file system (not possible here):
    the probe's write fails with ENOSPC, or the free space is below the run's estimate."""
    (tmp_path / "scene.toml").write_text(section("output", "dump_every = 1\n"))
    forbid_lammps()
    real_write = Path.write_bytes

    def enospc(self: Path, data: Any) -> int:
        if self.name.startswith(".selfprop-write-test"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return real_write(self, data)

    with monkeypatch.context() as m:
        m.setattr(Path, "write_bytes", enospc)
        assert cli.main(["run", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "a")]) == 2
    check_one_line(capsys.readouterr().err, f"-o = '{tmp_path / 'a'}': cannot be written (No space left on device)")
    assert not (tmp_path / "a").exists()  # refused before the directory is created
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]  # and the probe is gone

    need = selfprop.simulate.output_bytes(load_scene(tmp_path / "scene.toml"))
    assert need > 12 * 796 * 8 * 10  # a dump of 796 frames of 12 disks is counted
    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10**9, 10**9 - 1000, 1000))
    assert cli.main(["run", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "b")]) == 2
    check_one_line(capsys.readouterr().err, f"-o = '{tmp_path / 'b'}': has 0.001 MB free, and the run writes about")


def test_a_disk_that_fills_during_the_run_gives_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "scene.toml").write_text(BASE)

    def full(self: RunDir, df: Any, csv: bool = True) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path / "thermo.parquet.tmp"))

    monkeypatch.setattr(RunDir, "write_tables", full)
    assert cli.main(["run", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "o")]) == 1
    # LAMMPS ran to the end (its progress line says so); writing its tables failed
    progress, err = capsys.readouterr().err.split("\n", 1)
    assert progress.startswith("selfprop: run 'base': ") and "(100%)" in progress
    assert err.count("\n") == 1 and err.startswith("selfprop: run failed: [Errno 28] No space left on device"), err
    assert not (tmp_path / "o" / SUMMARY).exists()


# ------------------------------------------------------------- mid-run failures
NO_WALLS = """\
{% extends "selfprop/deck.lmp.j2" %}
{% block walls %}
# no walls: the disks leave the box through its fixed boundaries
{% endblock %}
{% block guards %}
variable        max_overlap equal c_contacts[7]
{% endblock %}
"""

BAD_COMMAND = """\
{% extends "selfprop/deck.lmp.j2" %}
{% block enforce2d %}
fix             plane all enforce2d
fix_modifyy     plane energy yes
{% endblock %}
"""

#: name: (scene, user template or None, LAMMPS's words, rows logged before the error)
FAILURES: dict[str, tuple[str, str | None, str, bool]] = {
    "lost atoms": (edit("N = 12\n", 'N = 2\ninit_velocity = "uniform"\ninit_speed = 5.0\n')
                   .replace("t_equil = 0.2", "t_equil = 1.0"),
                   NO_WALLS, "ERROR: Lost atoms: original 2 current 1", True),
    "blow-up": (edit("N = 12", "C = 0.45").replace("gamma = 1.0", "gamma = 150.0")
                .replace('dt = "tc/25"', 'dt = "tc/2"\nallow_large_dt = true')
                .replace("thermo_every = 50", "thermo_every = 10"),
                None, "ERROR: Fix halt condition for fix-id guard_overlap met on step", True),
    "bad command": (BASE, BAD_COMMAND, "ERROR: Unknown command: fix_modifyy", False),
}


@pytest.mark.parametrize("name", list(FAILURES))
def test_lammps_failure(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text, template, words, has_rows = FAILURES[name]
    (tmp_path / "scene.toml").write_text(text)
    argv = ["run", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "out")]
    if template is not None:
        (tmp_path / "tpl").mkdir()
        (tmp_path / "tpl" / "deck.lmp.j2").write_text(template)
        argv += ["--templates", str(tmp_path / "tpl")]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    # a guard's trip is explained first; LAMMPS's own message is always in the line
    assert err.count("\n") == 1 and err.startswith("selfprop: run failed: ") and words in err, err
    out = tmp_path / "out"
    assert f"(run directory: {out})" in err
    # marked failed, with LAMMPS's message; everything written so far is kept
    assert words in (out / FAILED).read_text()
    assert not (out / SUMMARY).exists()
    for name_ in ("in.lmp", "data.lmp", "scene.json", "log.lammps"):
        assert (out / name_).exists()
    assert (out / "thermo.csv").exists() == has_rows
    if has_rows:
        assert len((out / "thermo.csv").read_text().splitlines()) >= 3


def test_library_error_carries_the_directory(tmp_path: Path) -> None:
    (tmp_path / "tpl").mkdir()
    (tmp_path / "tpl" / "deck.lmp.j2").write_text(BAD_COMMAND)
    (tmp_path / "s.toml").write_text(BASE)
    with pytest.raises(RunError, match="Unknown command: fix_modifyy") as info:
        run_scene(load_scene(tmp_path / "s.toml"), tmp_path / "o", template_dirs=[tmp_path / "tpl"])
    assert info.value.run_dir == tmp_path / "o"
    # a rerun that succeeds clears the marker of the failure
    run_scene(load_scene(tmp_path / "s.toml"), tmp_path / "o")
    assert (tmp_path / "o" / SUMMARY).exists() and not (tmp_path / "o" / FAILED).exists()


def test_a_sweep_goes_on_and_lists_its_failures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = edit("N = 12", "C = 0.45").replace("gamma = 1.0", "gamma = 150.0")
    (tmp_path / "scene.toml").write_text(base.replace('dt = "tc/25"', 'dt = "tc/25"\nallow_large_dt = true')
                                         .replace("thermo_every = 50", "thermo_every = 10"))
    (tmp_path / "sweep.toml").write_text(
        'base = "scene.toml"\n[grid]\n"run.dt" = ["tc/2", "tc/25", "tc/1.5"]\n'
        '[continuation]\nkey = "contact.gamma"\nvalues = [100.0, 150.0]\n')
    rc = cli.main(["sweep", str(tmp_path / "sweep.toml"), "-o", str(tmp_path / "sw"), "--workers", "1"])
    out = capsys.readouterr().out.splitlines()
    assert rc == 1
    failed = [ln for ln in out if ln.startswith("FAILED chain")]
    # the failures come last, one line each, with LAMMPS's words and the step directory
    assert len(failed) == 2 and out[-2:] == failed
    assert all("ERROR: Fix halt condition for fix-id guard_" in ln for ln in failed)
    assert {"'run.dt': 'tc/2'", "'run.dt': 'tc/1.5'"} == {ln.split("{", 1)[1].split("}")[0] for ln in failed}
    info = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert len(info["failures"]) == 2
    for f in info["failures"]:
        d = Path(f["dir"])
        assert (d / FAILED).exists() and (d / "log.lammps").exists() and (d / "thermo.parquet").exists()
        assert not (d / SUMMARY).exists()
    # the good chain ran all its steps (up 100, 150, down 100); the others, theirs up to the failure
    table = selfprop.workflows.sweep.summary_table(tmp_path / "sw")
    assert list(table[table["grid_dt"] == "tc/25"]["value"]) == [100.0, 150.0, 100.0]
