"""What a user meets first: --version, --help, -v/-q, the printed run command, ``selfprop lmp``
and ``selfprop deck --portable`` run by a plain ``lmp`` that knows nothing of selfprop."""

from __future__ import annotations

import logging
import os
import shlex
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

import selfprop
from selfprop import cli
from selfprop.engine import parse_log

BIN = Path(sys.executable).parent
SELFPROP = str(BIN / "selfprop")

COMMANDS = ["deck", "run", "info", "lmp", "sweep", "status", "reproduce", "analyze", "accuracy", "bench", "movie",
            "explore", "export", "examples", "plot"]




def _plain_lmp_env() -> dict[str, str]:
    """The environment of an lmp outside selfprop's venv: no plugin path, no entry points
    (the binary is called directly, not through the wheel's ``lmp`` script that adds them)."""
    env = {k: v for k, v in os.environ.items() if k != "LAMMPS_PLUGIN_PATH"}
    env["OMP_NUM_THREADS"] = "1"
    # liblammps links the mpich wheel's libmpi, which the wheel's script puts on the path
    mpi = next(p for p in metadata.files("mpich") or [] if "libmpi.so" in str(p)).locate().parent
    env["LD_LIBRARY_PATH"] = str(mpi)
    return env


def _plain_lmp() -> str:
    import lammps

    return str(Path(lammps.__file__).parent / "lmp")


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"selfprop {selfprop.__version__}"
    assert selfprop.__version__ == metadata.version("selfprop")


def test_top_level_help_is_for_users(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "calls the library" not in out  # not the module docstring
    assert "selfprop examples ex" in out and "selfprop run ex/gas.toml -o runs/gas" in out
    for command in COMMANDS:
        assert command in out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_a_description_and_an_example(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    out = capsys.readouterr().out
    description = out.split("\n\n")[1]
    assert not description.startswith(("positional", "options")) and len(description) > 40, out
    assert "example" in out and f"selfprop {command}" in out.split("example", 1)[1], out


def test_logging_levels(capsys: pytest.CaptureFixture[str]) -> None:
    log = logging.getLogger("selfprop.somewhere")
    try:
        for verbosity, shown in ((0, ["warning"]), (1, ["progress", "warning"]), (-1, []),
                                 (2, ["detail", "progress", "warning"])):
            cli.configure_logging(verbosity)
            log.debug("detail")
            log.info("progress")
            log.warning("careful")
            err = capsys.readouterr().err
            assert ("selfprop: [selfprop.somewhere] detail" in err) == ("detail" in shown)
            assert ("selfprop: progress\n" in err) == ("progress" in shown)
            assert ("selfprop: warning: careful\n" in err) == ("warning" in shown)
    finally:
        cli.configure_logging(0)


def test_run_progress_line_and_log_lines(scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The progress line by default, the log lines with -v, no progress with -q."""
    try:
        assert cli.main(["-q", "run", str(scene), "-o", str(tmp_path / "quiet")]) == 0
        # errors only: no progress line, and not the warnings about this short window either
        assert capsys.readouterr().err == ""
        assert cli.main(["run", str(scene), "-o", str(tmp_path / "default")]) == 0
        err = capsys.readouterr().err.splitlines()
        assert [ln for ln in err if ln.startswith("selfprop: run ")][-1].startswith(
            "selfprop: run 'short': 427/427 steps (100%)"), err
        # the verdict's warnings, through logging, one line each
        assert "selfprop: warning: the measured window earns no verdict (summary.json: steady = null):" in err
        assert cli.main(["-v", "run", str(scene), "-o", str(tmp_path / "loud")]) == 0
        err = capsys.readouterr().err
        assert err.startswith("selfprop: run 'short' in ") and "N = 51, 427 steps" in err, err
        assert "selfprop: [selfprop." not in err  # debugging detail is -vv's
        assert cli.main(["-vv", "run", str(scene), "-o", str(tmp_path / "louder")]) == 0
        err = capsys.readouterr().err
        assert "selfprop: [selfprop.engine] in " in err and " -in in.lmp -log log.lammps" in err, err
    finally:
        cli.configure_logging(0)


def test_analyze_warnings_and_progress_go_through_logging(scene: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert cli.main(["-q", "run", str(scene), "-o", str(run)]) == 0
    capsys.readouterr()
    try:
        assert cli.main(["-q", "analyze", str(run), "-o", str(tmp_path / "a0"), "--no-figures"]) == 0
        assert capsys.readouterr().err == ""
        assert cli.main(["analyze", str(run), "-o", str(tmp_path / "a1"), "--no-figures"]) == 0
        err = capsys.readouterr().err.splitlines()
        assert err and all(line.startswith("selfprop: warning: run: ") for line in err), err
        assert cli.main(["-v", "analyze", str(run), "-o", str(tmp_path / "a2"), "--no-figures"]) == 0
        assert "selfprop: run: 0 frames read" not in (err := capsys.readouterr().err) and "[selfprop." not in err
        assert cli.main(["-vv", "analyze", str(run), "-o", str(tmp_path / "a3"), "--no-figures"]) == 0
        assert f"selfprop: [selfprop.analysis.pipeline] run: thermo {run}/thermo.parquet" in capsys.readouterr().err
    finally:
        cli.configure_logging(0)


def test_no_module_prints_a_warning_itself() -> None:
    """Every warning goes through logging (loggers selfprop.*), so -q silences it."""
    root = Path(__file__).resolve().parents[1]
    sources = [p for d in ("selfprop", "analysis", "workflows") for p in (root / d).rglob("*.py")]
    offenders = [f"{p.relative_to(root)}:{i}" for p in sources for i, line in enumerate(p.read_text().splitlines(), 1)
                 if "print(" in line and ("warning" in line or "file=sys.stderr" in line)]
    # the exceptions: main's last line of a failed command (error or failure), printed as the command ends,
    # and the API's explore progress display (like the progress bars: off with progress=False, as -q passes it)
    assert all(o.startswith(("selfprop/cli/__init__.py", "selfprop/api.py")) for o in offenders), offenders
    assert len([o for o in offenders if o.startswith("selfprop/api.py")]) == 1


def test_the_api_surface() -> None:
    import inspect

    assert dir(selfprop) == sorted(selfprop.__all__)
    assert not {"Any", "TYPE_CHECKING", "annotations"} & set(dir(selfprop))
    assert list(inspect.signature(selfprop.run).parameters)[:2] == ["scene", "directory"]
    assert list(inspect.signature(selfprop.export).parameters)[:2] == ["source", "output"]
    assert list(inspect.signature(selfprop.plot).parameters) == ["sweep_dir"]


def _printed_commands(out: str) -> list[str]:
    return [line.split(": ", 1)[1] for line in out.splitlines() if line.lstrip().startswith(("run it:", "or"))]


def test_deck_prints_the_command_that_runs_it(scene: Path, tmp_path: Path) -> None:
    out = tmp_path / "deck"
    proc = subprocess.run([SELFPROP, "deck", str(scene), "-o", str(out)], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    commands = _printed_commands(proc.stdout)
    assert len(commands) == 2, proc.stdout
    exact = commands[0]
    assert shlex.split(exact)[3] == str(BIN / "lmp")  # cd DIR && /path/to/venv/lmp -in in.lmp
    # from an unrelated directory, with the venv not on PATH
    env = {**os.environ, "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    subprocess.run(exact, shell=True, check=True, cwd="/", env=env, capture_output=True)
    assert len(parse_log(out / "log.lammps")) > 1


def test_selfprop_lmp_runs_a_deck(scene: Path, tmp_path: Path) -> None:
    out = tmp_path / "deck"
    assert cli.main(["deck", str(scene), "-o", str(out)]) == 0
    proc = subprocess.run([SELFPROP, "lmp", "--", "-in", "in.lmp", "-log", "log.by-wrapper", "-screen", "none"],
                          cwd=out, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = parse_log(out / "log.by-wrapper")
    assert int(rows["step"].iloc[-1]) > 0
    # LAMMPS's own exit status comes back
    bad = subprocess.run([SELFPROP, "lmp", "--", "-in", "no-such-file.lmp"], cwd=out, capture_output=True)
    assert bad.returncode != 0


def test_portable_deck_holds_no_path_and_runs_in_a_plain_lmp(scene: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """A portable deck names the plugin, holds no absolute path, and runs in an lmp that
    knows nothing of selfprop once LAMMPS_PLUGIN_PATH names the plugin's folder."""
    from selfprop.fix_selfprop import plugin_path

    plain, env = _plain_lmp(), _plain_lmp_env()
    normal, portable = tmp_path / "normal", tmp_path / "portable"
    assert cli.main(["deck", str(scene), "-o", str(normal)]) == 0
    capsys.readouterr()
    assert cli.main(["deck", str(scene), "-o", str(portable), "--portable"]) == 0
    hint = capsys.readouterr().out.splitlines()[-1]
    deck = (portable / "in.lmp").read_text()
    assert "plugin load" not in deck and "plugin load" not in (normal / "in.lmp").read_text()
    assert "#     selfpropplugin.so, built for LAMMPS 22Jul2025 (the lammps wheel 2025.7.22.4.0)." in deck
    assert "export LAMMPS_PLUGIN_PATH=FOLDER-OF-selfpropplugin.so" in deck
    # no absolute path in any line: the deck runs wherever it is copied
    assert not [w for line in deck.splitlines() for w in line.split() if w.lstrip("\"'").startswith("/")]
    assert str(plugin_path().parent) not in deck and str(tmp_path) not in deck
    assert hint.endswith(f"LAMMPS_PLUGIN_PATH={plugin_path().parent} lmp -in in.lmp")
    # copied elsewhere, without the plugin's folder a plain lmp does not know the styles
    moved = tmp_path / "elsewhere" / "run"
    shutil.copytree(portable, moved)
    failed = subprocess.run([plain, "-in", "in.lmp", "-log", "none"], cwd=moved, env=env, capture_output=True,
                            text=True)
    assert failed.returncode != 0 and "Unrecognized fix style 'selfprop" in failed.stdout + failed.stderr
    ok = subprocess.run([plain, "-in", "in.lmp", "-screen", "none"], cwd=moved, capture_output=True, text=True,
                        env={**env, "LAMMPS_PLUGIN_PATH": str(plugin_path().parent)})
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert f"Loaded 1 plugins from {plugin_path().parent}" in (moved / "log.lammps").read_text()
    # the same physics as through selfprop: bit-identical thermo output
    ref = tmp_path / "ref"
    assert cli.main(["run", str(scene), "-o", str(ref)]) == 0
    a, b = parse_log(moved / "log.lammps"), parse_log(ref / "log.lammps")
    assert a.equals(b)


PLUGIN_FREE = """\
name = "native"
[box]
L = 10.0
wall_fix = "wall/gran"
[disks]
C = 0.4
seed = 3
[drive]
a = 1.0
driver = "propel_self"
[run]
t_equil = 0.05
t_measure = 0.3
[output]
contacts = false
"""


def test_a_deck_without_the_contact_tally_needs_no_plugin(tmp_path: Path) -> None:
    """output.contacts = false with LAMMPS's own drive, walls and integrator: the deck names
    no selfprop style, a plain lmp (no plugin path) runs it, and selfprop run gives the same
    thermo rows, with the kinetic energy (no E, E_el or P_diss: nothing tallies them)."""
    scene = tmp_path / "native.toml"
    scene.write_text(PLUGIN_FREE)
    deck = tmp_path / "deck"
    assert cli.main(["deck", str(scene), "-o", str(deck), "--portable"]) == 0
    text = (deck / "in.lmp").read_text()
    commands = [line.split()[:3] for line in text.splitlines() if line.strip() and not line.startswith("#")]
    assert not any("selfprop" in w for c in commands for w in c), [c for c in commands if "selfprop" in " ".join(c)]
    assert "plugin load" not in text
    ok = subprocess.run([_plain_lmp(), "-in", "in.lmp", "-screen", "none"], cwd=deck, env=_plain_lmp_env(),
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    ref = tmp_path / "ref"
    assert cli.main(["-q", "run", str(scene), "-o", str(ref)]) == 0
    a, b = parse_log(deck / "log.lammps"), parse_log(ref / "log.lammps")
    assert a.equals(b)
    assert {"KE", "M", "order", "P_in_avg"} <= set(a) and not {"E", "E_el", "P_diss_avg"} & set(a)
    import json

    summary = json.loads((ref / "summary.json").read_text())
    assert summary["KE"] > 0 and "E" not in summary and "steady" in summary


def test_no_contact_tally_with_a_plugin_style_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "mixed.toml"
    scene.write_text(PLUGIN_FREE.replace('driver = "propel_self"', 'driver = "selfprop"'))
    assert cli.main(["deck", str(scene), "-o", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("selfprop: error: output.contacts = False: ") and 'drive.driver = "selfprop"' in err, err
    assert "\n" not in err and not (tmp_path / "d").exists()
