"""The ``selfprop`` command line: deck, run, info, and bad input (exit 2, one line on
stderr, no LAMMPS process)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

import selfprop
from selfprop import cli
from selfprop.engine import parse_log

BIN = Path(sys.executable).parent
SELFPROP = str(BIN / "selfprop")
LMP = str(BIN / "lmp")

#: the study's gas, 1495 steps of 129 disks: a fraction of a second
SHORT_GAS = """\
name = "short_gas"
[box]
L = 15.0
[disks]
C = 0.45
seed = 7
[contact]
gamma = 1.0
[drive]
a = 1.0
[run]
t_equil = 0.05
t_measure = 0.16
"""


def env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1"}


def selfprop_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([SELFPROP, *args], capture_output=True, text=True, env=env(), cwd=cwd, timeout=300)


@pytest.fixture
def gas(tmp_path: Path) -> Path:
    p = tmp_path / "short_gas.toml"
    p.write_text(SHORT_GAS)
    return p


def test_deck_writes_three_files(tmp_path: Path, gas: Path) -> None:
    out = tmp_path / "deck"
    proc = selfprop_cli("deck", str(gas), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [".selfprop-files.json", ".selfprop.lock", "data.lmp", "in.lmp",
                                                    "scene.json"]
    assert "lmp -in in.lmp" in proc.stdout
    info = json.loads((out / "scene.json").read_text())
    assert info["derived"]["N"] == 129 and info["derived"]["kn"] == 1.0e5
    assert info["versions"]["selfprop"] == selfprop.__version__


def test_run_outputs_and_by_hand_identity(tmp_path: Path, gas: Path) -> None:
    out = tmp_path / "run"
    proc = selfprop_cli("run", str(gas), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    for name in ("in.lmp", "data.lmp", "scene.json", "log.lammps", "thermo.parquet", "thermo.csv", "summary.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    for key in ("E", "E_err", "M", "abs_M", "P_in", "P_diss", "N", "C"):
        assert key in summary, key
    assert summary["N"] == 129 and summary["E"] > 0
    table = pd.read_parquet(out / "thermo.parquet")
    pd.testing.assert_frame_equal(table, pd.read_csv(out / "thermo.csv"), check_dtype=False)
    derived = json.loads((out / "scene.json").read_text())["derived"]
    assert table["step"].iloc[-1] == derived["n_equil"] + derived["n_measure"]

    # the same deck by hand, in a fresh directory, with plain lmp
    hand = tmp_path / "hand"
    hand.mkdir()
    for name in ("in.lmp", "data.lmp"):
        shutil.copy(out / name, hand / name)
    proc = subprocess.run([LMP, "-in", "in.lmp"], cwd=hand, capture_output=True, text=True, env=env(), timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:]
    by_hand = parse_log(hand / "log.lammps")
    pd.testing.assert_frame_equal(by_hand, table, check_exact=True)


def test_info(tmp_path: Path) -> None:
    proc = selfprop_cli("info")
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert f"selfprop: {selfprop.__version__}" in text
    assert "lammps: " in text and "2025" in text
    for pkg in ("GRANULAR", "BROWNIAN", "PLUGIN"):
        assert f"{pkg}: yes" in text
    plugin = next(ln.split(": ", 1)[1] for ln in text.splitlines() if ln.startswith("plugin: "))
    assert plugin.endswith("selfpropplugin.so") and Path(plugin).is_file()
    for style in ("fix selfprop", "fix selfprop/walls", "fix gear3", "compute selfprop/contacts"):
        assert f"{style}: loaded" in text


BAD: dict[str, tuple[str | None, str]] = {
    # name: (scene text, or None for a missing file; start of the message)
    "missing file": (None, "scene file = "),
    "bad toml": ("[box]\nL = 15\n[disks\n", "scene file = "),
    "unknown key": (SHORT_GAS.replace("gamma = 1.0", "gama = 1.0"), "contact.gama = 1.0: is not a scene key"),
    "overdamped": (SHORT_GAS.replace("gamma = 1.0", "gamma = 500.0"), "contact.gamma = 500.0: "),
    "dt": (SHORT_GAS + 'dt = "tc/2"\n', "run.dt = 'tc/2': "),
    "seed": (SHORT_GAS.replace("seed = 7", "seed = 0"), "disks.seed = 0: "),
    "rsa reach": (SHORT_GAS.replace("L = 15.0", "L = 3.0").replace("C = 0.45", 'C = 0.5\ninit = "rsa"'),
                  "disks.C = "),
}


def _scene_file(tmp_path: Path, text: str | None) -> Path:
    p = tmp_path / "bad.toml"
    if text is not None:
        p.write_text(text)
    return p


@pytest.mark.parametrize("case", ["missing file", "overdamped", "rsa reach"])
def test_bad_input_exits_2_with_one_line(tmp_path: Path, case: str) -> None:
    text, start = BAD[case]
    out = tmp_path / "out"
    proc = selfprop_cli("run", str(_scene_file(tmp_path, text)), "-o", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"selfprop: error: {start}"), proc.stderr
    assert not (out / "log.lammps").exists()


@pytest.mark.parametrize("case", list(BAD))
@pytest.mark.parametrize("command", ["run", "deck"])
def test_bad_input_starts_no_lammps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str], case: str, command: str) -> None:
    def no_lammps(*args: Any, **kwargs: Any) -> None:
        raise AssertionError(f"a LAMMPS process was started: {args}")

    import selfprop.engine

    monkeypatch.setattr(subprocess, "Popen", no_lammps)
    monkeypatch.setattr(selfprop.engine, "open_lammps", no_lammps)
    text, start = BAD[case]
    out = tmp_path / "out"
    rc = cli.main([command, str(_scene_file(tmp_path, text)), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith(f"selfprop: error: {start}"), err
    assert not (out / "in.lmp").exists()


def test_bad_np(tmp_path: Path, gas: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", str(gas), "-o", str(tmp_path / "o"), "--np", "0"]) == 2
    assert capsys.readouterr().err.startswith("selfprop: error: --np = 0: must be >= 1")
    # a Python callback drive lives in this process: one rank, refused before anything is written
    callback = tmp_path / "callback.toml"
    callback.write_text(gas.read_text().replace("[drive]", '[drive]\ndriver = "python_callback"'))
    assert cli.main(["run", str(callback), "-o", str(tmp_path / "cb"), "--np", "2"]) == 2
    assert capsys.readouterr().err.startswith("selfprop: error: --np = 2: cannot run driver = 'python_callback'")
    assert not list((tmp_path / "cb").glob("*"))
