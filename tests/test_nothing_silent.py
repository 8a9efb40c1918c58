"""Issue 24, "nothing lost, nothing silent": one test per class of what a hostile probe
found. Foreign files are read for what they are; every option has one check that the
command line and the API share; scenes are checked across keys; every refusal is one
line that says what is wrong and how to fix it; ``selfprop status`` does not count a
corrupt summary; every JSON file is strict. Each test fails on the code before the fix
(83a18c5)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

import selfprop
from selfprop import cli
from selfprop.analysis.errors import InputError
from selfprop.analysis.pipeline import Overrides, analyze
from selfprop.analysis.summary import summarize, window_averages
from selfprop.errors import SceneError
from selfprop.scene import scene_from_dict
from selfprop.workflows.status import sweep_status

SMALL: dict[str, Any] = {
    "name": "small", "box": {"L": 6.0}, "disks": {"N": 8, "seed": 3}, "contact": {"Y": 2e4},
    "run": {"t_equil": 0.0, "t_measure": 0.05, "thermo_every": 10, "sample_every": 5},
    "output": {"dump_every": 10},
}


def scene_dict(**sections: dict[str, Any]) -> dict[str, Any]:
    d = json.loads(json.dumps(SMALL))
    for k, v in sections.items():
        d.setdefault(k, {}).update(v)
    return d


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run with a dump."""
    from selfprop.workflows.runs import run_scene

    d = tmp_path_factory.mktemp("small") / "run"
    run_scene(scene_from_dict(scene_dict()), d, progress=False)
    return d


def one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], starts: str) -> str:
    """Run the CLI: it must exit 2 with one line that starts with ``starts``."""
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert "\n" not in err and "Traceback" not in err, err
    assert err.startswith(f"selfprop: error: {starts}"), err
    return err


def dump_text(steps: list[int], *, n: int = 2, bounds: str = "ITEM: BOX BOUNDS ff ff pp\n0 5\n0 5\n-0.5 0.5\n",
              vel: float = 0.5) -> str:
    out = ""
    for st in steps:
        out += f"ITEM: TIMESTEP\n{st}\nITEM: NUMBER OF ATOMS\n{n}\n{bounds}ITEM: ATOMS id x y vx vy\n"
        out += "".join(f"{i + 1} {1 + 2 * i} 2 {vel} {0.1 * i}\n" for i in range(n))
    return out


# ------------------------------------------------------ foreign files read for what they are
def test_a_dump_whose_timesteps_go_back_is_refused_as_two_runs(tmp_path: Path) -> None:
    dump = tmp_path / "two.lammpstrj"
    first = dump_text([0, 10, 20])
    dump.write_text(first + dump_text([0, 10]))
    with pytest.raises(InputError) as exc:
        analyze([dump], tmp_path / "out", make_figures=False)
    msg = str(exc.value)
    assert "goes back in time" in msg and "step 0 after step 20" in msg and f"byte {len(first)}" in msg
    assert f"head -c {len(first)}" in msg
    assert not (tmp_path / "out").exists()


CRASHED_LOG = """LAMMPS (22 Jul 2025)
units lj
timestep 0.001
thermo_modify norm no
Step Time KinEng
0 0 1.0
10 0.01 1.1
20 0.02 1.2
ERROR: Lost atoms: original 2 current 1 (src/thermo.cpp:488)
Last command: run 100
"""


def test_a_log_that_ends_in_a_lammps_error_is_marked_crashed(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "log.lammps"
    log.write_text(CRASHED_LOG)
    row = analyze([log], tmp_path / "out", over=Overrides(columns={"KE": "KinEng"}), make_figures=False).iloc[0]
    assert row["crashed"] is True or row["crashed"] == True  # noqa: E712 (numpy bool)
    assert row["crash"].startswith("ERROR: Lost atoms")
    assert any("crashed" in w for w in row["warnings"])
    assert cli.main(["analyze", str(log), "-o", str(tmp_path / "cli"), "--no-figures", "--column", "KE=KinEng"]) == 0
    err = capsys.readouterr().err
    assert "log.lammps: the run crashed: its log" in err and "Lost atoms" in err
    # a log that completed is no crash, even with an ERROR caught earlier in it
    done = tmp_path / "done"
    done.mkdir()
    (done / "log.lammps").write_text(CRASHED_LOG.replace("Last command: run 100\n", "") + "Total wall time: 0:00:01\n")
    assert not analyze([done / "log.lammps"], tmp_path / "out2", over=Overrides(columns={"KE": "KinEng"}),
                       make_figures=False).iloc[0]["crashed"]


def test_a_triclinic_dump_is_refused_as_unsupported_not_damaged(tmp_path: Path) -> None:
    dump = tmp_path / "tilted.lammpstrj"
    dump.write_text(dump_text([0, 10], bounds="ITEM: BOX BOUNDS xy xz yz ff ff pp\n0 5 0.5\n0 5 0\n-0.5 0.5 0\n"))
    with pytest.raises(InputError) as exc:
        analyze([dump], tmp_path / "out", make_figures=False)
    assert "triclinic" in str(exc.value) and "damaged" not in str(exc.value)


def test_a_dump_without_masses_says_the_mass_it_assumed_and_the_log_disagrees(tmp_path: Path) -> None:
    run = tmp_path / "foreign"
    run.mkdir()
    steps = [0, 10, 20, 30, 40]
    (run / "dump.lammpstrj").write_text(dump_text(steps))
    ke_unit = 0.5 * 2 * 0.5**2 + 0.5 * 0.1**2  # two disks at m = 1
    rho = math.pi / 6  # disks of diameter 1 and density 1 (atom_style sphere)
    rows = "".join(f"{s} {s * 0.001:g} {rho * ke_unit:.10g}\n" for s in steps)
    (run / "log.lammps").write_text(f"LAMMPS (22 Jul 2025)\nunits lj\ntimestep 0.001\nthermo_modify norm no\n"
                                    f"Step Time KinEng\n{rows}Loop time of 0.1 on 1 procs for 40 steps with 2 atoms\n"
                                    "Total wall time: 0:00:00\n")
    row = analyze([run], tmp_path / "out", make_figures=False).iloc[0]
    assert row["m"] == 1.0 and row["m_source"] == "assumed"
    text = " | ".join(row["warnings"])
    assert "no mass column" in text and "m = 1 was assumed" in text
    assert "KinEng" in text and f"m = {rho:.4g}" in text
    # the mass given: no assumption, and the log agrees
    row = analyze([run], tmp_path / "out2", over=Overrides(m=rho), make_figures=False).iloc[0]
    assert row["m_source"] == "option" and not any("KinEng" in w or "assumed" in w for w in row["warnings"])


def test_a_cut_off_gzip_is_not_called_not_text(tmp_path: Path) -> None:
    gz = gzip.compress(dump_text(list(range(0, 200, 10))).encode())
    dump = tmp_path / "cut.lammpstrj.gz"
    dump.write_bytes(gz[:30])
    with pytest.raises(InputError) as exc:
        analyze([dump], tmp_path / "out", make_figures=False)
    assert "not text" not in str(exc.value) and "gzip-compressed" in str(exc.value) and "cut off" in str(exc.value)


def test_a_fifo_is_named_a_fifo_not_a_permission_problem(tmp_path: Path) -> None:
    fifo = tmp_path / "dump.lammpstrj"
    os.mkfifo(fifo)
    for call in (lambda: analyze([fifo], tmp_path / "out"), lambda: analyze([tmp_path], tmp_path / "out")):
        with pytest.raises(InputError) as exc:
            call()  # returns at once: a FIFO is never opened
        assert "FIFO" in str(exc.value) and "permission" not in str(exc.value)


@pytest.mark.parametrize(("text", "words"), [
    (dump_text([0, 10], n=0), "holds 0 atoms in every one of its 2 frames"),
    (dump_text([0, 10], bounds="ITEM: BOX BOUNDS ff ff pp\n5 0\n0 5\n-0.5 0.5\n"), "inverted at step 0: x runs from 5"),
    (dump_text([0, 10], bounds="ITEM: BOX BOUNDS ff ff pp\n0 5\n2 2\n-0.5 0.5\n"), "of zero width at step 0: y"),
])
def test_dumps_of_no_atoms_or_no_box_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        text: str, words: str) -> None:
    dump = tmp_path / "bad.lammpstrj"
    dump.write_text(text)
    err = one_line_error(capsys, ["analyze", str(dump), "-o", str(tmp_path / "out")], "dump file = ")
    assert words in err


def test_dt_against_a_log_with_its_own_time_column(tmp_path: Path) -> None:
    log = tmp_path / "log.lammps"
    log.write_text(CRASHED_LOG.replace("timestep 0.001\n", "").replace(
        "ERROR: Lost atoms: original 2 current 1 (src/thermo.cpp:488)\nLast command: run 100\n",
        "Total wall time: 0:00:00\n"))
    cols = {"KE": "KinEng"}
    with pytest.raises(InputError) as exc:
        analyze([log], tmp_path / "out", over=Overrides(dt=0.002, columns=cols), make_figures=False)
    assert exc.value.key == "--dt" and "0.001 per step" in str(exc.value)
    row = analyze([log], tmp_path / "out", over=Overrides(dt=0.001, columns=cols), make_figures=False).iloc[0]
    assert row["dt"] == pytest.approx(0.001)
    # without --dt: the dt the times say, not none
    row = analyze([log], tmp_path / "out3", over=Overrides(columns=cols), make_figures=False).iloc[0]
    assert row["dt"] == pytest.approx(0.001) and row["t_end"] == pytest.approx(0.02)


def _thermo(p_in: list[float]) -> pd.DataFrame:
    n = len(p_in)
    step = np.arange(n) * 64
    return pd.DataFrame({"step": step, "time": step * 7.85e-4, "P_in_avg": p_in, "P_diss_avg": [0.0] * n,
                         "E": np.linspace(4.0, 4.4, n), "KE": np.linspace(4.0, 4.4, n),
                         "M": np.zeros(n), "order": np.zeros(n)})


def test_a_window_shorter_than_one_power_average_reports_no_zero_power() -> None:
    scene = scene_from_dict(scene_dict())
    summary = summarize(_thermo([0.0, 0.0]), scene)  # LAMMPS's 0 before the first average
    assert summary["P_in"] is None and summary["P_diss"] is None
    assert "no complete power average" in summary["null_reasons"]["P_in"]
    # the zero that opens every run is no sample of a driven run's power
    assert window_averages(_thermo([0.0, 8.0, 9.0]), driven=True)["P_in"] == pytest.approx(8.5)
    # an undriven run's zero is a value
    assert window_averages(_thermo([0.0, 0.0]))["P_in"] == 0.0


# --------------------------------------- one validation path, shared by the CLI and the API
def test_the_api_runs_a_dict_and_refuses_what_is_no_scene(tmp_path: Path) -> None:
    assert selfprop.run(scene_dict(), tmp_path / "ok", progress=False).summary["N"] == 8
    with pytest.raises(SceneError) as exc:
        selfprop.run(None, tmp_path / "a", progress=False)  # type: ignore[arg-type]
    assert exc.value.key == "scene" and "NoneType" in str(exc.value)
    with pytest.raises(SceneError) as exc:
        selfprop.run(scene_dict(box={"L": -1.0}), tmp_path / "b", progress=False)
    assert exc.value.key == "box.L"
    sc = scene_from_dict(scene_dict())
    # a Scene is frozen, but a copy made past validation is validated again
    sc = dataclasses.replace(sc, contact=dataclasses.replace(sc.contact, Y=-5.0))
    with pytest.raises(SceneError) as exc:
        selfprop.run(sc, tmp_path / "c", progress=False)
    assert exc.value.key == "contact.Y"
    assert not any((tmp_path / n).exists() for n in "abc")
    assert (tmp_path / "ok" / "summary.json").is_file()


@pytest.mark.parametrize(("kw", "key", "words"), [
    ({"Y": -5}, "Y", "must be > 0"), ({"dt": 0}, "dt", "must be > 0"), ({"dt": math.nan}, "dt", "must be finite"),
    ({"every": 0}, "every", "must be >= 1"), ({"R": math.inf}, "R", "must be finite"),
    ({"gamma": -1}, "gamma", "must be >= 0"),
])
def test_the_api_refuses_the_analysis_options_the_cli_refuses(tmp_path: Path, small_run: Path, kw: dict[str, Any],
                                                              key: str, words: str) -> None:
    with pytest.raises(SceneError) as exc:
        selfprop.analyze(small_run, tmp_path / "out", figures=False, **kw)
    assert exc.value.key == key and words in str(exc.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("workers", [0, -3, 1.5, True])
def test_the_api_refuses_workers_the_cli_refuses(tmp_path: Path, workers: Any) -> None:
    spec = {"name": "w", "base": scene_dict()}
    with pytest.raises(SceneError) as exc:
        selfprop.sweep(spec, tmp_path / "sw", workers=workers, progress=False)
    assert exc.value.key == "workers"
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize(("option", "words"), [
    (["--dt", "-1"], "--dt = -1.0: must be > 0"), (["--R", "-1"], "--R = -1.0: must be > 0"),
    (["--R", "0"], "--R = 0.0: must be > 0"), (["--R", "1e30"], "--R = 1e+30: is more than half the side"),
    (["--width", "1000000"], "--width = 1000000: is above 7680 pixels"),
    (["--width", "60000"], "--width = 60000: is above 7680"), (["--fps", "0"], "--fps = 0: must be >= 1"),
    (["--every", "0"], "--every = 0: must be >= 1"),
])
def test_movie_options_are_bounded_before_anything_is_drawn(tmp_path: Path, small_run: Path,
                                                            capsys: pytest.CaptureFixture[str],
                                                            option: list[str], words: str) -> None:
    t0 = time.perf_counter()
    one_line_error(capsys, ["movie", str(small_run), "-o", str(tmp_path / "m.gif"), *option], words)
    assert time.perf_counter() - t0 < 10
    assert list(tmp_path.iterdir()) == []


def test_a_box_too_narrow_for_the_canvas_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dump = tmp_path / "narrow.lammpstrj"
    dump.write_text(dump_text([0, 10], bounds="ITEM: BOX BOUNDS ff ff pp\n0 5\n0 5000\n-0.5 0.5\n"))
    one_line_error(capsys, ["movie", str(dump), "-o", str(tmp_path / "m.mp4")], "--width = 640: gives frames")


def test_run_seeds_is_bounded_like_a_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "s.toml"
    scene.write_text('[box]\nL = 6.0\n[disks]\nN = 8\n')
    t0 = time.perf_counter()
    one_line_error(capsys, ["run", str(scene), "-o", str(tmp_path / "e"), "--seeds", "1000000"],
                   "--seeds = 1000000: is more than 1000 runs")
    assert time.perf_counter() - t0 < 10
    # no negative seed bound is suggested
    err = one_line_error(capsys, ["run", str(scene), "-o", str(tmp_path / "e"), "--seeds", "99999999999999999999"],
                         "--seeds = 99999999999999999999")
    assert re.search(r"-\d", err) is None
    assert not (tmp_path / "e").exists()


# ------------------------------------------------------ cross-key checks at validation
@pytest.mark.parametrize(("sections", "key", "words"), [
    ({"drive": {"density_c_star": 0.5, "density_rc": 3.5}}, "drive.density_rc", "more than half the box"),
    ({"disks": {"init_velocity": "two_vortices", "positions": [[1.0, 1.0], [3.0, 1.0]],
                "velocities": [[0.0, 1.0], [1.0, 0.0]], "N": 2}}, "disks.init_velocity", "is ignored"),
    ({"run": {"t_measure": 0.005}}, "run.t_measure", "shorter than one thermo interval"),
])
def test_cross_key_checks(sections: dict[str, Any], key: str, words: str) -> None:
    with pytest.raises(SceneError) as exc:
        scene_from_dict(scene_dict(**sections))
    assert exc.value.key == key and words in str(exc.value)


# ---------------------------------------------------------------------- unclear errors
def test_output_paths_that_cannot_be_written_are_one_line(tmp_path: Path, small_run: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere" / "target")
    one_line_error(capsys, ["analyze", str(small_run), "-o", str(link)], f"-o = '{link}': is a symbolic link")
    one_line_error(capsys, ["movie", str(small_run), "-o", str(link)], f"-o = '{link}': is a symbolic link")
    folder = tmp_path / "film.gif"
    folder.mkdir()
    one_line_error(capsys, ["movie", str(small_run), "-o", str(folder), "--force"], f"-o = '{folder}': is a directory")
    frozen = tmp_path / "frozen"
    frozen.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(frozen)]).returncode != 0:
        return  # no immutable folders here (not root, or a file system without them)
    try:
        one_line_error(capsys, ["movie", str(small_run), "-o", str(frozen / "m.gif")],
                       f"-o = '{frozen / 'm.gif'}': cannot be written (Operation not permitted)")
    finally:
        subprocess.run(["chattr", "-i", str(frozen)], check=True)


@pytest.mark.parametrize("value", ["abc", "1.5"])
def test_a_bad_workers_value_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", str(tmp_path / "x.toml"), "-o", str(tmp_path / "o"), "--workers", value])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and "\n" not in err and "usage" not in err
    assert err == f"selfprop: error: --workers = '{value}': is not a whole number; see selfprop sweep --help"


def test_sweep_errors_quote_a_key_with_a_newline_and_show_list_fixes(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    base = '[base]\n[base.box]\nL = 6.0\n[base.disks]\nN = 8\n'
    sw = tmp_path / "nl.toml"
    sw.write_text(base + '[grid]\n"drive.a\\nx" = [1.0]\n')
    one_line_error(capsys, ["sweep", str(sw), "-o", str(tmp_path / "o")], "'drive.a\\nx' = 1.0: is not a scene key")
    sw.write_text(base + "[continuation]\nvalues = [true, false]\n")
    err = one_line_error(capsys, ["sweep", str(sw), "-o", str(tmp_path / "o")], "continuation.values = True")
    assert err.endswith("write values = [1.0, ...]")
    sw.write_text(base + '[grid]\n"drive.a" = [true]\n')
    err = one_line_error(capsys, ["sweep", str(sw), "-o", str(tmp_path / "o")], "grid.drive.a = True")
    assert err.endswith('write "drive.a" = [1.0, ...]')


def test_an_unreachable_scheduler_is_refused_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("dask.distributed")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sw = tmp_path / "sw.toml"
    sw.write_text('[base]\n[base.box]\nL = 6.0\n[base.disks]\nN = 8\n')
    t0 = time.perf_counter()
    one_line_error(capsys, ["sweep", str(sw), "-o", str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{port}"],
                   f"--scheduler = 'tcp://127.0.0.1:{port}': cannot be reached")
    assert time.perf_counter() - t0 < 15  # dask's own wait is 30 s
    with pytest.raises(SceneError) as exc:
        selfprop.sweep({"name": "s", "base": scene_dict()}, tmp_path / "o", scheduler=f"tcp://127.0.0.1:{port}")
    assert exc.value.key == "scheduler"
    assert not (tmp_path / "o").exists()


def test_an_accented_name_is_refused_as_outside_ascii() -> None:
    with pytest.raises(SceneError) as exc:
        scene_from_dict({**scene_dict(), "name": "café"})
    assert "outside ASCII" in str(exc.value) and "use ASCII letters" in str(exc.value)


# ---------------------------------------------------------------------------- status
def test_status_does_not_count_a_corrupt_summary_as_done(tmp_path: Path) -> None:
    root = tmp_path / "sweep"
    steps = ["000-up-1", "001-up-2"]
    (root).mkdir()
    (root / "sweep-plan.json").write_text(json.dumps({"chains": [{"chain": "c1", "point": {}, "steps": steps}]}))
    for s in steps:
        (root / "chains" / "c1" / s).mkdir(parents=True)
    (root / "chains" / "c1" / steps[0] / "summary.json").write_text('{"N": 8}')
    (root / "chains" / "c1" / steps[1] / "summary.json").write_text('{"N": 8, "E": ')  # cut off
    chain = sweep_status(root).chains[0]
    assert chain.done == 1 and chain.state == "incomplete"
    assert "summary.json of step 001-up-2 is corrupt" in chain.line()


# ----------------------------------------------------------------------- strict JSON
def test_json_files_are_strict(tmp_path: Path) -> None:
    from selfprop.files import finite_or_null, write_json

    with pytest.raises(ValueError, match=r"\.a\.b\[1\] is not finite"):
        write_json(tmp_path / "x.json", {"a": {"b": [1.0, math.nan]}})
    data = finite_or_null({"a": {"b": [1.0, math.nan], "c": math.inf}, "d": np.float64("nan"), "e": 1},
                          {"b": "no second sample", "*": "undefined"})
    write_json(tmp_path / "x.json", data)
    back = json.loads((tmp_path / "x.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert back == {"a": {"b": [1.0, None], "c": None, "null_reasons": {"b": "no second sample", "c": "undefined"}},
                    "d": None, "e": 1, "null_reasons": {"d": "undefined"}}


# ---------------------------------------------------------------------- the README
def test_the_readme_lists_exit_codes_and_the_api_exceptions() -> None:
    from selfprop.analysis.errors import InputError as AnalysisInputError

    text = (Path(__file__).parent.parent / "README.md").read_text()
    section = text.split("### Errors: exit codes and exceptions", 1)[1].split("\n### ", 1)[0]
    for status in ("| 0 |", "| 1 |", "| 2 |"):
        assert status in section
    # each exception with the base the table gives it, so that the table cannot drift
    for name, cls, base in (("selfprop.SceneError", selfprop.SceneError, ValueError),
                            ("selfprop.analysis.errors.InputError", AnalysisInputError, selfprop.SceneError),
                            ("selfprop.RunError", selfprop.RunError, RuntimeError)):
        assert f"| `{name}` | `{base.__name__}` |" in section
        assert issubclass(cls, base)
