"""``selfprop analyze`` end to end: selfprop runs, a hand-written deck's files, and bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop.analysis.errors import TruncatedDumpWarning
from selfprop.cli import main

FIGURES = ("snapshot", "M_t", "E_t", "speeds", "density_profile", "velocity_field")


def analyze(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    rc = main(["analyze", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def gas_analysis(gas_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    out = tmp_path_factory.mktemp("analysis")
    assert main(["analyze", str(gas_run), "-o", str(out)]) == 0
    return out, pd.read_parquet(out / "summary.parquet")


def test_summary_table_of_a_selfprop_run(gas_run: Path, gas_analysis: tuple[Path, pd.DataFrame]) -> None:
    out, table = gas_analysis
    assert len(table) == 1
    row = table.iloc[0]
    assert row["run"] == gas_run.name and row["series_source"] == "thermo"
    assert row["N"] == 73 and row["Lx"] == 12.0
    for key in ("E", "M", "abs_M", "order", "abs_order", "En", "kurtosis", "C_centre", "C_wall"):
        assert math.isfinite(row[key]) and math.isfinite(row[f"{key}_err"]) and row[f"{key}_err"] > 0
    assert row["phase"] in ("disordered", "undetermined")
    assert row["t_start"] >= 1.0  # the scene's t_equil
    assert 0 < row["ks_D_pooled"] < 0.2 and 0 <= row["ks_reject_fraction"] <= 1
    assert row["n_frames_steady"] > 5
    csv = pd.read_csv(out / "summary.csv")
    assert list(csv.columns) == list(table.columns)
    # the same thermo and the same t_equil as `selfprop run`: the energy agrees within the error bars
    summary = json.loads((gas_run / "summary.json").read_text())
    assert abs(row["E"] - summary["E"]) < 3 * math.hypot(row["E_err"], summary["E_err"])


def test_figures_and_tables_are_written(gas_run: Path, gas_analysis: tuple[Path, pd.DataFrame]) -> None:
    out, _ = gas_analysis
    run = out / gas_run.name
    for stem in FIGURES:
        png, pdf = run / f"{stem}.png", run / f"{stem}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", stem
        assert pdf.read_bytes()[:5] == b"%PDF-", stem
    frames = pd.read_csv(run / "frames.csv")
    assert {"step", "time", "KE", "M", "order", "order_noise", "ks_D", "kurtosis", "xi",
            "n_vortices"} <= set(frames.columns)
    assert (frames["n_vortices"] >= 0).all() and (frames["n_vortices"] % 1 == 0).all()
    prof = pd.read_csv(run / "density_profile.csv")
    assert {"r_lo", "r_hi", "C", "C_err"} == set(prof.columns)
    assert (run / "speed_histogram.csv").is_file() and (run / "velocity_correlation.csv").is_file()


def test_the_dump_alone_gives_the_same_energy_and_phase(gas_run: Path, gas_analysis: tuple[Path, pd.DataFrame],
                                                       tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The dump of a selfprop run, without its thermo table: E = KE + E_el from the frames
    (Y and t_equil from the scene.json beside it) agrees with the thermo average."""
    rc, _, err = analyze(capsys, gas_run / "dump.lammpstrj", "-o", tmp_path, "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "summary.csv").iloc[0]
    ref = gas_analysis[1].iloc[0]
    assert row["series_source"] == "dump" and row["Y"] == 1.0e5
    assert abs(row["E"] - ref["E"]) < 3 * math.hypot(row["E_err"], ref["E_err"])
    assert abs(row["order"] - ref["order"]) < 3 * math.hypot(row["order_err"], ref["order_err"])
    frames = pd.read_csv(tmp_path / f"{gas_run.name}-dump.lammpstrj" / "frames.csv")
    assert (frames["E_el"] > 0).any() and np.allclose(frames["E"], frames["KE"] + frames["E_el"])


def test_vortex_and_gas_phases(gas_run: Path, vortex_run: Path, tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = analyze(capsys, gas_run, vortex_run, "-o", tmp_path, "--no-figures")
    assert rc == 0, err
    gas, vortex = pd.read_parquet(tmp_path / "summary.parquet").to_dict("records")
    assert vortex["phase"] == "vortex" and abs(vortex["order"]) > 0.5
    assert gas["phase"] != "vortex" and abs(gas["order"]) < 0.25
    # one vortex in the vortex state (median over the steady frames), none in the gas
    assert vortex["n_vortices"] == 1 and gas["n_vortices"] == 0
    # the study: vortex states are denser near the walls; their speeds are not Maxwellian
    assert vortex["C_wall"] - vortex["C_centre"] > 3 * math.hypot(vortex["C_wall_err"], vortex["C_centre_err"])
    assert vortex["ks_D_pooled"] > gas["ks_D_pooled"]
    assert vortex["kurtosis"] + 3 * vortex["kurtosis_err"] < 3.0
    assert "phase = vortex" in out
    # the verdict: 160 time units of the vortex are steady; the gas is still heating up in
    # its 4 (E drifts) and they hold too few autocorrelation times, but its order parameter
    # lies clearly below the threshold: the data decide its phase all the same
    assert vortex["steady"] is True and len(vortex["warnings"]) == 0
    assert gas["steady"] is False and "drift:E" in list(gas["failed"]) and gas["phase"] == "disordered"
    assert any("autocorrelation times" in w for w in gas["warnings"]) and gas["err_factor"] > 1
    assert f"warning: {gas['run']}: " in err and "steady = True" in out


def test_a_single_frame_dump(gas_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = gas_run / "dump.lammpstrj"
    data = src.read_bytes()
    one = tmp_path / "one.lammpstrj"
    one.write_bytes(data[: data.index(b"ITEM: TIMESTEP", 10)])
    rc, _, err = analyze(capsys, one, "-o", tmp_path / "out", "--t-equil", "0")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "out" / "summary.csv").iloc[0]
    assert row["n_frames"] == 1 and math.isnan(row["order_err"]) and row["phase"] == "undetermined"
    assert (tmp_path / "out" / "one" / "snapshot.png").is_file()


def test_handmade_dump_and_log(handmade_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A deck selfprop did not write: its dump (no z, no radius) with its log next to it."""
    rc, out, err = analyze(capsys, handmade_run / "dump.minimal", "-o", tmp_path, "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "summary.csv").iloc[0]
    assert row["series_source"] == "dump" and row["N"] == 144
    assert row["dt"] == 0.005 and row["time_axis"] == "time"  # from the log's timestep line
    assert row["Lx"] == pytest.approx(12 * math.sqrt(2))
    assert math.isfinite(row["order"]) and math.isfinite(row["order_err"])
    assert math.isnan(row["E"]) if "E" in row else True  # no stiffness given: no elastic energy
    assert row["KE"] > 0 and math.isfinite(row["xi"])
    assert "dump.minimal" in out


def test_several_inputs_one_row_each(gas_run: Path, handmade_run: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    copy = tmp_path / "again" / gas_run.name
    shutil.copytree(gas_run, copy)
    rc, _, err = analyze(capsys, gas_run, copy, handmade_run / "dump.padded", "-o", tmp_path / "out",
                         "--no-figures", "--every", "2", "--engine", "mdanalysis")
    assert rc == 0, err
    table = pd.read_parquet(tmp_path / "out" / "summary.parquet")
    assert list(table["run"]) == [gas_run.name, f"{gas_run.name}-2", f"{handmade_run.name}-dump.padded"]


def test_a_foreign_log_with_a_column_map(handmade_run: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = analyze(capsys, handmade_run / "log.lammps", "-o", tmp_path, "--column", "E=TotEng")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "summary.csv").iloc[0]
    assert row["series_source"] == "thermo" and math.isfinite(row["E"])
    assert (tmp_path / f"{handmade_run.name}-log.lammps" / "E_t.png").is_file()


def test_truncated_dump_warns_and_is_analysed(gas_run: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "cut"
    shutil.copytree(gas_run, run)
    dump = run / "dump.lammpstrj"
    dump.write_bytes(dump.read_bytes()[:-1000])
    with pytest.warns(TruncatedDumpWarning):
        rc, _, err = analyze(capsys, run, "-o", tmp_path / "out", "--no-figures")
    assert rc == 0, err


# ------------------------------------------------------------------ bad input
def write(name: str, content: bytes | str) -> object:
    def make(d: Path) -> Path:
        p = d / name
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
        return p

    return make


def mkdir(d: Path) -> Path:
    (d / "emptydir").mkdir()
    return d / "emptydir"


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda d: d / "nothing", "does not exist"),
        (write("empty.lammpstrj", b""), "is empty"),
        (write("x.csv", "a,b\n1,2\n"), "no step or time column"),
        (write("log.x", "LAMMPS (22 Jul 2025)\nno thermo\n"), "holds no thermo output"),
        (write("t.parquet", "not parquet"), "cannot be read"),
        (mkdir, "holds no thermo table"),
    ],
)
def test_bad_inputs_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], make: object,
                                         message: str) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    rc, _, err = analyze(capsys, path, "-o", tmp_path / "out")
    assert rc == 2
    assert err.startswith("selfprop: error:") and message in err
    assert len(err.strip().splitlines()) == 1


def test_a_foreign_log_without_our_columns_names_them(handmade_run: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = analyze(capsys, handmade_run / "log.lammps", "-o", tmp_path)
    assert rc == 2
    assert "none of the columns E, KE, M, order" in err and "TotEng" in err and "--column" in err


def test_missing_dump_columns_are_named(gas_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (gas_run / "dump.lammpstrj").read_text().replace("id radius x y z vx vy vz", "id radius x y z vz vy vx2")
    bad = tmp_path / "bad.lammpstrj"
    bad.write_text(text)
    rc, _, err = analyze(capsys, bad, "-o", tmp_path / "out")
    assert rc == 2 and "lacks the column(s) vx" in err


def test_directory_with_two_dumps(handmade_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = analyze(capsys, handmade_run, "-o", tmp_path)
    assert rc == 2 and "several dumps" in err and "dump.minimal" in err


def test_bad_options(gas_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = analyze(capsys, gas_run, "-o", tmp_path, "--every", "0")
    assert rc == 2 and "--every" in err
    rc, _, err = analyze(capsys, gas_run, "-o", tmp_path, "--column", "E")
    assert rc == 2 and "NAME=COLUMN" in err
    rc, _, err = analyze(capsys, gas_run, "-o", tmp_path, "--t-equil", "1e9")
    assert rc == 2 and "leaves no sample" in err
