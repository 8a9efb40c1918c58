"""``selfprop export``: a dump becomes GSD or extended XYZ, and the field's own readers
(``gsd.hoomd``, the library OVITO and HOOMD-blue read GSD with; ASE for extended XYZ)
read back every frame as it was written, to the bit."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gsd.hoomd
import numpy as np
import pandas as pd
import pytest

import selfprop
from selfprop import cli
from selfprop.analysis.dump import GSD_POSITION, GSD_TIME, iter_frames, scan_dump
from selfprop.analysis.export import export_trajectory
from selfprop.errors import SceneError


def _dt(run: Path) -> float:
    return float(json.loads((run / "scene.json").read_text())["derived"]["dt"])


def test_gsd_reads_back_every_frame_exactly(gas_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "gas.gsd"
    assert cli.main(["export", str(gas_run), "-o", str(out)]) == 0
    frames = list(iter_frames(gas_run / "dump.lammpstrj"))
    dt = _dt(gas_run)
    with gsd.hoomd.open(str(out)) as traj:
        assert len(traj) == len(frames) > 10
        for f, g in zip(frames, traj, strict=True):
            half = np.array([f.lx, f.ly]) / 2
            assert g.configuration.step == f.step
            assert g.configuration.dimensions == 2
            np.testing.assert_array_equal(g.configuration.box, np.float32([f.lx, f.ly, 0, 0, 0, 0]))
            assert g.particles.N == f.n
            # HOOMD's schema: single precision, centred on the box's centre, z = 0
            np.testing.assert_array_equal(g.particles.position[:, :2], (f.positions - half).astype(np.float32))
            np.testing.assert_array_equal(g.particles.position[:, 2], 0)
            np.testing.assert_array_equal(g.particles.velocity[:, :2], f.velocities.astype(np.float32))
            assert f.radius is not None
            np.testing.assert_array_equal(g.particles.diameter, (2 * f.radius).astype(np.float32))
            np.testing.assert_array_equal(g.particles.mass, np.float32(1.0))
            assert g.particles.types == ["1"] and not g.particles.typeid.any()
            # selfprop's log chunks: the time, and LAMMPS's frame at full precision
            assert g.log[GSD_TIME.removeprefix("log/")][0] == f.step * dt
            np.testing.assert_array_equal(g.log[GSD_POSITION.removeprefix("log/")], f.positions)


def test_analyze_reads_the_gsd_as_it_reads_the_dump(gas_run: Path, tmp_path: Path) -> None:
    d = tmp_path / "bare"
    d.mkdir()
    shutil.copy(gas_run / "dump.lammpstrj", d / "dump.lammpstrj")
    export_trajectory(gas_run, d / "gas.gsd")
    assert [f.step for f in iter_frames(d / "gas.gsd")] == list(scan_dump(d / "dump.lammpstrj").steps)
    for a, b in zip(iter_frames(d / "dump.lammpstrj"), iter_frames(d / "gas.gsd"), strict=True):
        for field in ("ids", "positions", "velocities", "radius"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        assert (a.lx, a.ly, a.origin, a.boundary) == (b.lx, b.ly, b.origin, b.boundary)
    rows = selfprop.analyze([d / "dump.lammpstrj", d / "gas.gsd"], tmp_path / "an", figures=False)
    dump_frames = pd.read_csv(tmp_path / "an" / "bare-dump.lammpstrj" / "frames.csv")
    gsd_frames = pd.read_csv(tmp_path / "an" / "gas" / "frames.csv")
    pd.testing.assert_frame_equal(dump_frames, gsd_frames)
    # counts are written as integers ("250", not "250.0")
    assert {c: str(dump_frames[c].dtype) for c in ("step", "N", "n_vortices")} == dict.fromkeys(
        ("step", "N", "n_vortices"), "int64")
    assert (tmp_path / "an" / "gas" / "frames.csv").read_text().splitlines()[2].startswith("250,")
    numbers = [c for c in rows.columns if c != "run" and pd.api.types.is_float_dtype(rows[c])]
    pd.testing.assert_series_equal(rows.iloc[0][numbers], rows.iloc[1][numbers], check_names=False)


def test_gsd_of_a_foreign_periodic_dump_off_the_origin(handmade_run: Path, tmp_path: Path) -> None:
    """The hand-written deck's dump: types, a periodic box centred on the origin, no z column."""
    src = handmade_run / "dump.minimal"
    out = selfprop.export(src, tmp_path / "hand.gsd")
    frames = list(iter_frames(src))
    with gsd.hoomd.open(str(out)) as traj:
        for f, g in zip(frames, traj, strict=True):
            pos = g.particles.position[:, :2]
            assert np.all(pos >= -f.lx / 2) and np.all(pos < f.lx / 2)  # inside HOOMD's box
            assert g.particles.types == ["1"]
            assert f.origin[0] < 0 and tuple(g.log["selfprop/box_lo"][:2]) == f.origin
            assert bytes(g.log["selfprop/boundary"]) == b"pppppp"
            assert g.log["selfprop/dt"][0] == 0.005  # from the log beside the dump
    for a, b in zip(frames, iter_frames(out), strict=True):
        assert a.types is not None and b.types is not None
        np.testing.assert_array_equal(a.types, b.types)
        np.testing.assert_array_equal(a.positions, b.positions)
        assert (a.origin, a.periodic) == (b.origin, b.periodic)


def test_a_gsd_written_by_another_program_is_read(tmp_path: Path) -> None:
    """HOOMD's own GSD (no selfprop chunks): a periodic box centred on the origin, named types."""
    path = tmp_path / "hoomd.gsd"
    rng = np.random.default_rng(1)
    with gsd.hoomd.open(str(path), "w") as traj:
        for step in (0, 100):
            g = gsd.hoomd.Frame()
            g.configuration.step = step
            g.configuration.box = [8.0, 6.0, 0, 0, 0, 0]
            g.configuration.dimensions = 2
            g.particles.N = 3
            g.particles.position = np.column_stack([rng.uniform(-3, 3, (3, 2)), np.zeros(3)]).astype(np.float32)
            g.particles.velocity = np.column_stack([rng.normal(size=(3, 2)), np.zeros(3)]).astype(np.float32)
            g.particles.types = ["A", "B"]
            g.particles.typeid = [0, 1, 1]
            traj.append(g)
    frames = list(iter_frames(path))
    assert [f.step for f in frames] == [0, 100]
    f = frames[1]
    assert (f.lx, f.ly, f.origin, f.boundary) == (8.0, 6.0, (-4.0, -3.0), ("pp", "pp"))
    assert f.types is not None and list(f.types) == [1, 2, 2]
    with gsd.hoomd.open(str(path)) as traj:
        single = traj[1].particles.position[:, :2].astype(np.float64)
        np.testing.assert_array_equal(f.positions, single + np.array([4.0, 3.0]))
    assert f.radius is None  # no diameter chunk: the analysis's R applies


def test_extxyz_reads_back_in_ase(gas_run: Path, tmp_path: Path) -> None:
    ase_io = pytest.importorskip("ase.io")
    out = tmp_path / "gas.extxyz"
    assert cli.main(["export", str(gas_run / "dump.lammpstrj"), "-o", str(out), "--every", "3"]) == 0
    frames = list(iter_frames(gas_run / "dump.lammpstrj", every=3))
    atoms = ase_io.read(str(out), index=":", format="extxyz")
    dt = _dt(gas_run)
    assert len(atoms) == len(frames)
    for f, a in zip(frames, atoms, strict=True):
        assert a.info["Timestep"] == f.step and a.info["Time"] == f.step * dt
        np.testing.assert_array_equal(a.cell.lengths(), [f.lx, f.ly, 1.0])
        assert list(a.pbc) == [False, False, True]  # walls in x and y
        np.testing.assert_array_equal(a.positions[:, :2], f.positions)  # the box starts at 0
        np.testing.assert_array_equal(a.arrays["velo"][:, :2], f.velocities)
        np.testing.assert_array_equal(a.arrays["radius"], f.radius)
        np.testing.assert_array_equal(a.arrays["id"], f.ids)


def test_export_refuses_what_it_cannot_write(gas_run: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "gas.gsd"
    out.write_text("mine")
    assert cli.main(["export", str(gas_run), "-o", str(out)]) == 2
    assert capsys.readouterr().err == (f"selfprop: error: -o = '{out}': exists; choose another name, or pass "
                                       "--force to replace it\n")
    assert out.read_text() == "mine"
    assert cli.main(["export", str(gas_run), "-o", str(out), "--force"]) == 0
    with gsd.hoomd.open(str(out)) as traj:
        assert len(traj) == len(scan_dump(gas_run / "dump.lammpstrj"))
    with pytest.raises(SceneError, match=r"^-o = '.*gas\.pdb': is neither a \.gsd nor an \.extxyz file; end the"):
        export_trajectory(gas_run, tmp_path / "gas.pdb")
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(gas_run / "dump.lammpstrj", bare / "dump.lammpstrj")
    with pytest.raises(SceneError, match=r"^--dt = None: is needed: neither a scene\.json nor a log beside"):
        export_trajectory(bare / "dump.lammpstrj", tmp_path / "bare.gsd")
    assert export_trajectory(bare / "dump.lammpstrj", tmp_path / "bare.gsd", dt=0.5).dt == 0.5
    with pytest.raises(SceneError, match=r"^export input = '.*': holds no dump; set \[output\] dump_every"):
        export_trajectory(gas_run / "log.lammps", tmp_path / "log.gsd")
    assert not (tmp_path / "log.gsd").exists() and not list(tmp_path.glob(".*part*"))


def test_the_mdanalysis_engine_says_how_to_install_it(gas_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """MDAnalysis is an extra: without it the reference engine is refused in one line that
    names the extra, and the default reader works as before."""
    import sys

    # as if it were not installed: its submodules too, which an earlier test may have imported
    for name in [n for n in sys.modules if n == "MDAnalysis" or n.startswith("MDAnalysis.")] or ["MDAnalysis"]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "MDAnalysis.coordinates.LAMMPS", None)
    assert cli.main(["analyze", str(gas_run), "-o", str(tmp_path / "a"), "--engine", "mdanalysis",
                     "--no-figures"]) == 2
    assert capsys.readouterr().err == (
        "selfprop: error: --engine = 'mdanalysis': needs MDAnalysis, which is not installed; pip install "
        '"selfprop[mdanalysis]" (or pip install MDAnalysis), or use the default columnar reader\n')
    assert cli.main(["analyze", str(gas_run), "-o", str(tmp_path / "b"), "--no-figures"]) == 0
