"""Kills and resumption: ``selfprop run --resume DIR`` after a SIGKILL, and a sweep
killed half-way and started again. Real processes, real kills.

LAMMPS restarts are exact continuations only where the original run also started a
new ``run`` (a full setup) at the restart step; the packaged deck does that whenever
restart files are written (as does the user template CHUNKED), and with it a resumed
run is bit-identical to an uninterrupted one."""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop import cli
from selfprop.engine import RESUME_MARK, lammps_error, parse_log
from selfprop.layout import RUN_RECORD, SUMMARY
from selfprop.simulate import merged_thermo, truncate_dump

SELFPROP = str(Path(sys.executable).parent / "selfprop")

#: 100 disks, 159154 steps: about a second of LAMMPS, long enough to be killed half-way
LONG = """\
name = "long"
[box]
L = 15.0
[disks]
N = 100
seed = 11
[contact]
Y = 2.0e4
gamma = 1.0
[drive]
a = 1.0
[run]
dt = "tc/25"
t_equil = 10.0
t_measure = 90.0
thermo_every = 1000
[output]
restart_every = 10000
dump_every = 5000
"""
N_STEPS = 159154

#: the run block, cut at every restart step (what makes a restart an exact continuation)
CHUNKED = """\
{% extends "selfprop/deck.lmp.j2" %}
{% block run %}
timestep        {{ p.dt|g }}
{{ callback_mark }}
{% for k in range(s.output.restart_every, n_steps, s.output.restart_every) if resume_step is none or k > resume_step %}
run             {{ k }} upto
{% endfor %}
run             {{ n_steps }} upto
{% endblock %}
"""

IGNORED = {"wall_time_s", "resumed"}


def env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1"}


def last_step(log: Path) -> int:
    steps = re.findall(rb"^\s*(\d+) ", log.read_bytes(), re.MULTILINE) if log.exists() else []
    return int(steps[-1]) if steps else -1


def kill_when(argv: list[str], ready: Callable[[], bool], timeout: float = 120.0) -> None:
    """Start ``selfprop argv``, SIGKILL its whole process group once ``ready()``."""
    proc = subprocess.Popen([SELFPROP, *argv], env=env(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while not ready():
            assert proc.poll() is None, "the process ended before it could be killed"
            assert time.monotonic() - t0 < timeout
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        # the run's LAMMPS holds the directory lock until it has exited, which a loaded
        # machine can delay past the selfprop process's own end
        t0 = time.monotonic()
        while live_in_group(proc.pid) and time.monotonic() - t0 < 60:
            time.sleep(0.02)


def same_summary(a: dict[str, object], b: dict[str, object]) -> None:
    assert set(a) - IGNORED == set(b) - IGNORED
    for k in set(a) - IGNORED:
        assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), (k, a[k], b[k])  # NaN == NaN here


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """LONG and CHUNKED, and each run uninterrupted (in DIR/full-chunked, DIR/full-plain)."""
    d = tmp_path_factory.mktemp("resume")
    (d / "long.toml").write_text(LONG)
    (d / "chunked").mkdir()
    (d / "chunked" / "deck.lmp.j2").write_text(CHUNKED)
    chunked = ["--templates", str(d / "chunked")]
    assert cli.main(["run", str(d / "long.toml"), "-o", str(d / "full-chunked"), *chunked]) == 0
    assert cli.main(["run", str(d / "long.toml"), "-o", str(d / "full-plain")]) == 0
    return d


def kill_run(d: Path, out: Path, *extra: str, at: int = 75000) -> None:
    kill_when(["run", str(d / "long.toml"), "-o", str(out), *extra], lambda: last_step(out / "log.lammps") >= at)
    assert not (out / SUMMARY).exists() and not (out / "FAILED").exists()
    assert at <= last_step(out / "log.lammps") < N_STEPS


def test_killed_run_resumes_bit_identical(scenes: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = scenes / "killed-chunked"
    kill_run(scenes, out, "--templates", str(scenes / "chunked"))
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(out)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert re.fullmatch(r"resumed from step (70000|80000) \(restart\.[ab]\)", first), first
    full = scenes / "full-chunked"
    # the same rows, bit for bit, and the same particle dump: nothing lost, nothing doubled
    assert (out / "thermo.csv").read_bytes() == (full / "thermo.csv").read_bytes()
    assert (out / "dump.lammpstrj").read_bytes() == (full / "dump.lammpstrj").read_bytes()
    pd.testing.assert_frame_equal(pd.read_parquet(out / "thermo.parquet"), pd.read_parquet(full / "thermo.parquet"))
    a, b = (json.loads((p / SUMMARY).read_text()) for p in (full, out))
    same_summary(a, b)
    assert b["resumed"][0]["step"] in (70000, 80000)


def test_resume_takes_the_newest_complete_restart(scenes: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A restart file cut short (its writer killed) is passed over for the other one."""
    out = scenes / "cut-restart"
    shutil.copytree(scenes / "full-chunked", out)
    for name in (RUN_RECORD, SUMMARY, "thermo.csv", "thermo.parquet"):  # as killed
        (out / name).unlink()
    files = sorted(out.glob("restart.[ab]"), key=lambda p: p.stat().st_mtime_ns)
    older, newest = files
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])
    assert cli.main(["run", "--resume", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"resumed from step 140000 ({older.name})")
    full = scenes / "full-chunked"
    assert (out / "thermo.csv").read_bytes() == (full / "thermo.csv").read_bytes()
    # and a complete run is left alone
    before = (out / SUMMARY).read_bytes()
    assert cli.main(["run", "--resume", str(out)]) == 0
    assert "complete already" in capsys.readouterr().out
    assert (out / SUMMARY).read_bytes() == before


def test_packaged_deck_resumes_bit_identically(scenes: Path) -> None:
    """The packaged deck starts a new ``run`` at every restart step (templates/deck.lmp.j2),
    so the continuation repeats the uninterrupted run exactly, rows and statistics."""
    out = scenes / "killed-plain"
    kill_run(scenes, out)
    assert cli.main(["run", "--resume", str(out)]) == 0
    full = scenes / "full-plain"
    a, b = pd.read_csv(full / "thermo.csv"), pd.read_csv(out / "thermo.csv")
    assert list(a["step"]) == list(b["step"]) == [*range(0, N_STEPS, 1000), N_STEPS]
    pd.testing.assert_frame_equal(a, b)
    sa, sb = (json.loads((p / SUMMARY).read_text()) for p in (full, out))
    for key in ("E", "E_err", "P_in", "order"):
        assert sa[key] == sb[key]


def test_resume_is_refused_while_the_run_is_alive(scenes: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = scenes / "full-plain"
    fd = os.open(out / ".selfprop.lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running selfprop (or its LAMMPS) holds it
        assert cli.main(["run", "--resume", str(out)]) == 2
        assert cli.main(["run", str(scenes / "long.toml"), "-o", str(out), "--force"]) == 2
        deck_before = (out / "in.lmp").read_bytes()
        assert cli.main(["deck", str(scenes / "long.toml"), "-o", str(out), "--force"]) == 2
        assert (out / "in.lmp").read_bytes() == deck_before  # the running deck is left alone
    finally:
        os.close(fd)
    err = capsys.readouterr().err.splitlines()
    busy = "is in use by another selfprop run (or its LAMMPS); wait until it ends, or choose another directory"
    assert err == [f"selfprop: error: --resume = '{out}': {busy}", f"selfprop: error: -o = '{out}': {busy}",
                   f"selfprop: error: -o = '{out}': {busy}"]


def test_resume_of_a_callback_driven_run_refuses_two_ranks(scenes: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """The python_callback drive runs in this process only: --np 2 is refused before the
    run directory is touched (no FAILED marker, no resume deck)."""
    out = tmp_path / "callback"
    shutil.copytree(scenes / "full-plain", out)
    info = json.loads((out / "scene.json").read_text())
    info["scene"]["drive"]["driver"] = "python_callback"
    (out / "scene.json").write_text(json.dumps(info))
    before = sorted(p.name for p in out.iterdir())
    assert cli.main(["run", "--resume", str(out), "--np", "2"]) == 2
    assert capsys.readouterr().err.startswith(
        "selfprop: error: --np = 2: cannot run driver = 'python_callback' (a Python callback in this process, "
        "one rank); resume it with --np 1")
    assert sorted(p.name for p in out.iterdir()) == before


# ------------------------------------------------------------ the pieces, by hand
def _log(rows: list[tuple[int, float]]) -> str:
    body = "\n".join(f"{s} {s * 0.1:.1f} {e} 0" for s, e in rows)
    return f"LAMMPS\nStep Time v_E f_power[1]\n{body}\nLoop time of 1 on 1 procs\n"


def test_merged_thermo_takes_each_continuation_after_its_restart(tmp_path: Path) -> None:
    first = _log([(0, 1.0), (100, 2.0), (200, 3.0), (300, 4.0)])  # killed after 300, restart at 200
    second = _log([(200, 99.0), (300, 5.0), (400, 6.0)])  # killed after 400, restart at 300
    third = _log([(300, 98.0), (400, 7.0), (500, 8.0)])
    (tmp_path / "log.lammps").write_text(first + "selfprop: resumed at step 200 from restart.b\n" + second
                                         + "selfprop: resumed at step 300 from restart.a\n" + third)
    df = merged_thermo(tmp_path / "log.lammps", thermo_every=100)
    assert list(df["step"]) == [0, 100, 200, 300, 400, 500]
    # rows at a restart step stay those logged before it (a new run's averages start empty)
    assert list(df["E"]) == [1.0, 2.0, 3.0, 5.0, 7.0, 8.0]
    assert parse_log(tmp_path / "log.lammps")["E"].iloc[3] == 98.0  # what plain parsing would keep


def test_truncate_dump(tmp_path: Path) -> None:
    frame = "ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n1\nITEM: ATOMS id x\n1 0.5\n"
    p = tmp_path / "dump.lammpstrj"
    p.write_text(frame.format(0) + frame.format(50) + frame.format(100) + "ITEM: TIMESTEP\n15")
    truncate_dump(p, 100)
    assert p.read_text() == frame.format(0) + frame.format(50)


# --------------------------------------------------------------------- sweeps
#: 9425 steps of 100 disks per step of a chain
SWEEP_BASE = LONG.replace("t_equil = 10.0", "t_equil = 2.0").replace("t_measure = 90.0", "t_measure = 4.0")
SWEEP_BASE = SWEEP_BASE.split("[output]")[0]
SWEEP = """\
base = "base.toml"
[grid]
"drive.a" = [1.0, 2.0]
[continuation]
key = "contact.gamma"
values = [1.0, 2.0]
"""


def live_in_group(pgid: int) -> list[int]:
    """Processes of a process group that are not zombies (killed, not yet reaped)."""
    live = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                fields = (p / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                live.append(int(p.name))
    return live


def _chain_locked(chain: Path) -> bool:
    fd = os.open(chain, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def test_killed_sweep_reuses_completed_runs(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text(SWEEP_BASE)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    sweep = ["sweep", str(tmp_path / "sweep.toml"), "--workers", "2"]
    ref = subprocess.run([SELFPROP, *sweep, "-o", str(tmp_path / "ref")], env=env(), capture_output=True, text=True,
                         timeout=300)
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "killed"

    def summaries() -> list[Path]:
        """The finished steps: a LAMMPS run is done when its run.json is written (its summary
        may follow a moment later, or be derived again from the step's files)."""
        return list(out.glob("chains/*/*/run.json"))

    # kill the sweep alone, not its workers: they must not outlive it
    proc = subprocess.Popen([SELFPROP, *sweep, "-o", str(out)], env=env(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while len(summaries()) < 2:
            assert proc.poll() is None and time.monotonic() - t0 < 120
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t0 = time.monotonic()
        while live_in_group(proc.pid):
            assert time.monotonic() - t0 < 5, f"workers outlived the killed sweep: {live_in_group(proc.pid)}"
            time.sleep(0.05)
        assert not any(_chain_locked(c) for c in (out / "chains").iterdir())
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    done = summaries()
    assert 2 <= len(done) < 6
    for s in [*done, *out.glob("chains/*/*/summary.json")]:  # written atomically: each one complete
        json.loads(s.read_text())
    again = subprocess.run([SELFPROP, *sweep, "-o", str(out)], env=env(), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "6 steps in" in again.stdout and f"({len(done)} reused)" in again.stdout, again.stdout
    assert not list(out.rglob("*.tmp"))
    cols = lambda t: t.drop(columns=["wall_time_s"])  # noqa: E731
    a, b = (pd.read_parquet(d / "sweep.parquet") for d in (tmp_path / "ref", out))
    pd.testing.assert_frame_equal(cols(a), cols(b))
    assert np.all(b.groupby("chain")["index"].apply(list).map(lambda x: x == [0, 1, 2]))


def test_error_of_a_resumed_run_is_its_own(tmp_path: Path) -> None:
    """A resumed run appends to the log that may hold the ERROR of an earlier attempt:
    the message reported is the one after the last resume mark, or the fallback."""
    log = tmp_path / "log.lammps"
    old = "ERROR: Fix halt condition for fix-id guard_overlap met on step 500 with value 0.3\n"
    mark = RESUME_MARK.format(step=400, restart="restart.a")
    log.write_text(f"Step E\n400 1.0\n{old}{mark}\nStep E\n400 1.0\n")
    assert lammps_error(log, "Segmentation fault") == "Segmentation fault"
    log.write_text(log.read_text() + "ERROR: Lost atoms: original 129 current 128\nLast input line: run 900 upto\n")
    assert lammps_error(log) == "ERROR: Lost atoms: original 129 current 128 Last input line: run 900 upto"
    # a log never resumed: its last error
    (tmp_path / "plain.lammps").write_text(old)
    assert lammps_error(tmp_path / "plain.lammps") == old.strip()
