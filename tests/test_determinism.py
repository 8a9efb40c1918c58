"""Determinism and provenance: one rank, the same scene and seed give bit-identical
thermo output however LAMMPS is started; another seed gives another trajectory; every
run directory records what it ran with and one command that runs it again."""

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
from selfprop.deck import write_deck
from selfprop.engine import parse_log, run_inprocess, run_lmp
from selfprop.fix_selfprop import plugin_path
from selfprop.mapping import to_lammps
from selfprop.provenance import run_code_hash as code_hash
from selfprop.provenance import scene_identity
from selfprop.scene import scene_from_dict
from selfprop.workflows.runs import run_scene
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.sweep import run_sweep

BIN = Path(sys.executable).parent

#: 60 disks, 1591 steps, with contacts between disks and with the walls
SCENE: dict[str, Any] = {
    "name": "det",
    "box": {"L": 10.0},
    "disks": {"N": 60, "seed": 7},
    "contact": {"Y": 2.0e4, "gamma": 2.0},
    "drive": {"a": 1.0},
    "run": {"dt": "tc/25", "t_equil": 0.5, "t_measure": 0.5, "thermo_every": 50},
}


def scene(**updates: Any) -> Any:
    return scene_from_dict(SCENE).with_updates(updates)


def thermo_bytes(d: Path) -> bytes:
    return (d / "thermo.csv").read_bytes()


@pytest.mark.parametrize("updates", [
    {},
    {"drive.driver": "propel_self"},
    {"drive.driver": "addforce", "run.integrator": "gear3"},
    {"drive.rest": "random", "disks.init_velocity": "rest"},  # the drive's own random numbers
], ids=["selfprop", "propel_self", "addforce-gear3", "rest-random"])
def test_same_seed_same_bits(updates: dict[str, Any], tmp_path: Path) -> None:
    s = scene(**updates)
    run_scene(s, tmp_path / "a")
    run_scene(s, tmp_path / "b")
    assert thermo_bytes(tmp_path / "a") == thermo_bytes(tmp_path / "b")
    assert (tmp_path / "a" / "data.lmp").read_bytes() == (tmp_path / "b" / "data.lmp").read_bytes()
    df = pd.read_csv(tmp_path / "a" / "thermo.csv")
    assert df["n_contacts"].sum() > 0 and df["E"].nunique() > 10  # something happened


def test_lmp_and_inprocess_agree_bit_for_bit(tmp_path: Path) -> None:
    s = scene()
    for d in ("sub", "inp"):
        write_deck(s, tmp_path / d)
    run_lmp(tmp_path / "sub")
    run_inprocess(tmp_path / "inp")
    a, b = (parse_log(tmp_path / d / "log.lammps") for d in ("sub", "inp"))
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_a_kept_instance_runs_bit_for_bit_like_a_new_one(tmp_path: Path) -> None:
    """Sweep steps reuse one LAMMPS instance (clear between runs): after another scene ran
    in it (other walls, integrator, drive), a deck gives the same thermo, to the bit, as in
    a new instance; and its log holds that run only."""
    s = scene()
    for d in ("new", "kept", "other"):
        write_deck(s if d != "other" else scene(**{"box.walls": "periodic", "run.integrator": "gear3",
                                                   "drive.driver": "propel_self"}), tmp_path / d)
    run_inprocess(tmp_path / "new")
    run_inprocess(tmp_path / "other", reuse=True)
    run_inprocess(tmp_path / "kept", reuse=True)
    a, b = (parse_log(tmp_path / d / "log.lammps") for d in ("new", "kept"))
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert "gear3" not in (tmp_path / "kept" / "log.lammps").read_text()


def test_another_seed_another_trajectory(tmp_path: Path) -> None:
    run_scene(scene(), tmp_path / "a")
    run_scene(scene(**{"disks.seed": 8}), tmp_path / "b")
    a, b = (pd.read_csv(tmp_path / d / "thermo.csv") for d in ("a", "b"))
    assert (tmp_path / "a" / "data.lmp").read_bytes() != (tmp_path / "b" / "data.lmp").read_bytes()
    # the initial speeds are equal (init_speed), the states are not
    assert a["KE"].iloc[0] == b["KE"].iloc[0]
    assert (a["M"] != b["M"]).all() and (a["E"].iloc[1:] != b["E"].iloc[1:]).all()


# ------------------------------------------------------------------ provenance
def test_provenance_and_the_reproduce_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "s.toml").write_text(
        'name = "prov"\n[box]\nL = 10.0\n[disks]\nN = 60\nseed = 7\n[contact]\nY = 2.0e4\ngamma = 2.0\n'
        '[run]\ndt = "tc/25"\nt_equil = 0.5\nt_measure = 0.5\nthermo_every = 50\n')
    out = tmp_path / "run"
    assert cli.main(["run", str(tmp_path / "s.toml"), "-o", str(out)]) == 0
    capsys.readouterr()
    info = json.loads((out / "scene.json").read_text())
    s = scene_from_dict(info["scene"])
    assert scene_identity(s) == info["identity"] == json.loads((out / "summary.json").read_text())["identity"]
    assert info["code_hash"] == code_hash()
    # every derived LAMMPS number, and the versions
    derived = to_lammps(s).to_dict()
    assert {k: info["derived"][k] for k in derived} == json.loads(json.dumps(derived))
    for key in ("dt", "kn", "gamman", "gammat", "wall_kn", "n_equil", "n_measure", "e_pair", "tc_pair"):
        assert key in info["derived"]
    v = info["versions"]
    assert v["selfprop"] == selfprop.__version__
    assert v["lammps"].startswith("2025.7.22")
    assert "selfpropplugin.so" in v["plugin"] and plugin_path().is_file()
    for dist in ("numpy", "scipy", "mpich"):
        assert v[dist][0].isdigit(), (dist, v[dist])
    # the one command, typed in the run directory: it needs nothing but the directory (the
    # scene file may be gone), works in a copy, and writes a fresh sibling
    cmd = info["reproduce"]
    assert cmd == "selfprop run scene.json -o ../run-reproduced"
    (tmp_path / "s.toml").unlink()
    copy = tmp_path / "moved" / "copy"
    shutil.copytree(out, copy)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    proc = subprocess.run(cmd, shell=True, cwd=copy, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PATH": f"{BIN}:{os.environ['PATH']}"})
    assert proc.returncode == 0, proc.stderr
    again = tmp_path / "moved" / "run-reproduced"
    assert (again / "thermo.csv").read_bytes() == (out / "thermo.csv").read_bytes()
    summary, redone = (json.loads((d / "summary.json").read_text()) for d in (out, again))
    assert {k: v for k, v in redone.items() if k != "wall_time_s"} == {
        k: v for k, v in summary.items() if k != "wall_time_s"}
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the original is untouched


def test_a_sweep_step_reproduces_by_hand(tmp_path: Path) -> None:
    spec = sweep_from_dict({"name": "p", "base": {k: v for k, v in SCENE.items() if k != "name"},
                            "continuation": {"key": "contact.gamma", "values": [1.0, 2.0]}})
    res = run_sweep(spec, tmp_path / "sw", workers=1, progress=False)
    assert not res.failures
    step = next((tmp_path / "sw" / "chains").iterdir()) / "001-up-2"
    info = json.loads((step / "scene.json").read_text())
    assert info["continues_from"] == "../000-up-1/restart.end"
    assert set(info["versions"]) >= {"selfprop", "lammps", "plugin"}
    before = parse_log(step / "log.lammps")
    assert info["reproduce"] == "lmp -in in.lmp"  # typed in the step's directory, as every reproduce command
    proc = subprocess.run(info["reproduce"], shell=True, cwd=step, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PATH": f"{BIN}:{os.environ['PATH']}"})
    assert proc.returncode == 0, proc.stderr
    pd.testing.assert_frame_equal(before, parse_log(step / "log.lammps"), check_exact=True)
