"""Reading whatever a user points ``selfprop analyze`` at: files recognised by what they
hold, compressed dumps streamed, 3D dumps refused, foreign files beside a scene.json,
thermo_style multi and yaml logs, and a pour-like deck (variable N, a shrink-wrapped top,
gravity) run with the wheel's ``lmp``."""

from __future__ import annotations

import bz2
import gzip
import lzma
import math
import os
import shutil
import subprocess
import sys
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from simhelpers import renumbered

from selfprop.analysis import dump as dump_module
from selfprop.analysis import figures
from selfprop.analysis.dump import iter_frames, read_frame, scan_dump
from selfprop.analysis.errors import ChangingSystemWarning, InputError, TruncatedDumpWarning
from selfprop.analysis.steady import phase_rule_exclusions
from selfprop.cli import main
from selfprop.engine import parse_log

DATA = Path(__file__).parent / "data"
COMPRESS: dict[str, Callable[[bytes], bytes]] = {"gz": gzip.compress, "bz2": bz2.compress, "xz": lzma.compress}


def analyze(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    rc = main(["analyze", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


def lmp(deck: Path, where: Path, log: str = "log.lammps") -> Path:
    shutil.copy(deck, where / deck.name)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([str(Path(sys.executable).parent / "lmp"), "-in", deck.name, "-log", log, "-screen", "none"],
                   cwd=where, check=True, capture_output=True, env=env)
    return where


@pytest.fixture(scope="module")
def pour_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return lmp(DATA / "pour_2d.lmp", tmp_path_factory.mktemp("pour"))


# --------------------------------------------------------------- compressed dumps
@pytest.mark.parametrize("fmt", sorted(COMPRESS))
def test_compressed_dumps_read_as_the_plain_file(gas_run: Path, tmp_path: Path, fmt: str) -> None:
    plain = gas_run / "dump.lammpstrj"
    # the format is told by the first bytes, not the name
    packed = tmp_path / "dump.packed"
    packed.write_bytes(COMPRESS[fmt](plain.read_bytes()))
    idx = scan_dump(packed)
    assert idx.compression == {"gz": "gzip", "bz2": "bzip2", "xz": "xz"}[fmt]
    a, b = list(iter_frames(plain)), list(iter_frames(idx, every=2))
    assert len(b) == len(a[::2]) == math.ceil(len(a) / 2)
    for fa, fb in zip(a[::2], b, strict=True):
        assert fa.step == fb.step
        np.testing.assert_array_equal(fa.positions, fb.positions)
        np.testing.assert_array_equal(fa.velocities, fb.velocities)
    assert read_frame(idx, -1).step == a[-1].step


@pytest.mark.parametrize("chunk", [7, 1000])
def test_where_the_stream_is_cut_into_chunks_does_not_matter(gas_run: Path, tmp_path: Path, chunk: int,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    plain = gas_run / "dump.lammpstrj"
    packed = tmp_path / "dump.lammpstrj.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    monkeypatch.setattr(dump_module._Chunks, "CHUNK", chunk)
    a, b = scan_dump(plain), scan_dump(packed)
    assert [(f.step, f.atoms, f.end) for f in a.frames] == [(f.step, f.atoms, f.end) for f in b.frames]


def test_a_damaged_frame_in_a_gzipped_dump_is_an_error(gas_run: Path, tmp_path: Path) -> None:
    lines = (gas_run / "dump.lammpstrj").read_bytes().split(b"\n")
    del lines[100:110]  # atom lines of the second frame
    packed = tmp_path / "dump.lammpstrj.gz"
    packed.write_bytes(gzip.compress(b"\n".join(lines)))
    with pytest.raises(InputError, match="has 63 atom lines where its header says 73"):
        scan_dump(packed)


def test_a_gzipped_dump_through_mdanalysis_too(gas_run: Path, tmp_path: Path) -> None:
    plain = gas_run / "dump.lammpstrj"
    packed = tmp_path / "dump.lammpstrj.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    a, b = list(iter_frames(plain)), list(iter_frames(packed, engine="mdanalysis"))
    assert [f.step for f in a] == [f.step for f in b]
    np.testing.assert_allclose(a[-1].positions, b[-1].positions, atol=2e-6)


def test_a_gzipped_dump_is_streamed(gas_run: Path, tmp_path: Path) -> None:
    """The file is not decompressed at once: reading all 1000 frames of a 4.7 MB text
    peaks below 40 % of it (what it holds is the frame index, about 1 kB a frame, one
    chunk of the stream and one frame)."""
    src = gas_run / "dump.lammpstrj"
    idx = scan_dump(src)
    one = src.read_bytes()[idx.frames[0].start : idx.frames[0].end]
    long = tmp_path / "long.gz"
    long.write_bytes(gzip.compress(renumbered(one, 1000)))
    sum(1 for _ in iter_frames(src))  # imports and caches
    tracemalloc.start()
    n = sum(1 for _ in iter_frames(long))
    _, top = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert n == 1000
    assert top < 0.4 * len(one) * 1000


def test_a_gzipped_dump_cut_mid_write_keeps_its_complete_frames(gas_run: Path, tmp_path: Path) -> None:
    data = gzip.compress((gas_run / "dump.lammpstrj").read_bytes())
    cut = tmp_path / "cut.lammpstrj.gz"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(TruncatedDumpWarning, match="incomplete"):
        idx = scan_dump(cut)
    n_all = len(scan_dump(gas_run / "dump.lammpstrj"))
    assert 0 < len(idx) < n_all
    assert len(list(iter_frames(idx))) == len(idx)


def test_the_analysis_of_a_gzipped_dump_is_that_of_the_plain_one(gas_run: Path, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    packed = tmp_path / "gas.lammpstrj.gz"
    packed.write_bytes(gzip.compress((gas_run / "dump.lammpstrj").read_bytes()))
    shutil.copy(gas_run / "scene.json", tmp_path / "scene.json")
    rc, _, err = analyze(capsys, packed, gas_run / "dump.lammpstrj", "-o", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    gz, plain = pd.read_csv(tmp_path / "out" / "summary.csv").to_dict("records")
    for key in ("N", "E", "E_err", "order", "order_err", "kurtosis", "C_centre"):
        assert gz[key] == plain[key], key


# ------------------------------------------------------------------ 3D dumps
def three_d(src: Path, dst: Path, *, z: bool, vz: bool) -> Path:
    """The gas dump with z spread over [-5, 5] and/or a random vz (columns id radius x y z vx vy vz)."""
    rng = np.random.default_rng(3)
    out = []
    for line in src.read_text().split("\n"):
        f = line.split()
        if len(f) == 8 and not line.startswith("ITEM"):
            if z:
                f[4] = f"{rng.uniform(-5, 5):.6f}"
            if vz:
                f[7] = f"{rng.normal():.6f}"
            line = " ".join(f)
        out.append(line)
    dst.write_text("\n".join(out))
    return dst


@pytest.mark.parametrize("engine", ["columnar", "mdanalysis"])
@pytest.mark.parametrize(("z", "vz", "found"), [(True, True, "z spans"), (False, True, "|vz| reaches")])
def test_a_three_dimensional_dump_is_refused(gas_run: Path, tmp_path: Path, engine: str, z: bool, vz: bool,
                                             found: str) -> None:
    dump = three_d(gas_run / "dump.lammpstrj", tmp_path / "d3.lammpstrj", z=z, vz=vz)
    with pytest.raises(InputError, match="three-dimensional") as err:
        list(iter_frames(dump, engine=engine))
    assert found in str(err.value) and "id x y vx vy" in str(err.value)


def test_a_three_dimensional_dump_exits_2_before_any_output(gas_run: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    dump = three_d(gas_run / "dump.lammpstrj", tmp_path / "d3.lammpstrj", z=True, vz=True)
    rc, _, err = analyze(capsys, dump, "-o", tmp_path / "out")
    assert rc == 2 and err.startswith("selfprop: error: dump file") and "three-dimensional" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "summary.csv").exists()


# -------------------------------------------------------------- what a file is
def strings_csv(d: Path) -> Path:
    (d / "t.csv").write_text("step,E,M\n0,1.0,x\n1,abc,y\n")
    return d / "t.csv"


def garbage_csv(d: Path) -> Path:
    # the parser's complaint about it ends with a newline
    (d / "t.csv").write_text('foo;bar\n"x\ny",1,2,3\n,,,,\n')
    return d / "t.csv"


def put(name: str, data: bytes) -> Callable[[Path], Path]:
    def make(d: Path) -> Path:
        (d / name).write_bytes(data)
        return d / name

    return make


def empty_log_in_a_run_dir(d: Path) -> Path:
    run = d / "run"
    run.mkdir()
    (run / "log.lammps").write_bytes(b"")
    return run


RANDOM = np.random.default_rng(5).integers(0, 256, 3000, dtype=np.uint8).tobytes()


@pytest.mark.parametrize(
    ("make", "key", "says"),
    [
        (strings_csv, "thermo table", "column 'E' holds a value that is not a number ('abc' in row 2)"),
        (garbage_csv, "thermo table", "Expected 4 fields in line 3, saw 5)"),
        (put("log.lammps", b""), "log file", "is empty (0 bytes); LAMMPS wrote nothing to it"),
        (empty_log_in_a_run_dir, "log file", "is empty (0 bytes)"),
        (put("dump.lammpstrj", b""), "dump file", "is empty (0 bytes); check that the run dumped"),
        (put("random.lammpstrj", RANDOM), "dump file", f"is not text (byte {RANDOM[0]:#04x} at offset 0"),
        (put("random.lammpstrj", b"ITEM? garbage\n" * 3), "dump file", "first line is not 'ITEM: TIMESTEP'"),
        (put("x.csv", b"step,E\n0,1\n\x00\x01\n"), "thermo table", "byte 0x00 at offset 11, a control character"),
        (put("dump.lammpstrj.gz", gzip.compress(RANDOM)), "dump file", "gzip-compressed but holds no LAMMPS dump"),
        (put("t.parquet", b"step,E\n0,1\n"), "thermo table", "not a Parquet file"),
        (put("notes.txt", b"a note\n"), "input", "is not a LAMMPS log, a dump or a thermo table"),
        (put("log.lammps", b"just words\n"), "log file", "is not a LAMMPS log: no 'LAMMPS (' header"),
    ],
)
def test_each_file_is_told_by_what_it_holds(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            make: Callable[[Path], Path], key: str, says: str) -> None:
    path = make(tmp_path)
    rc, _, err = analyze(capsys, path, "-o", tmp_path / "out")
    assert rc == 2
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"selfprop: error: {key} = ") and says in err, err
    assert path.name in err


def test_a_log_named_like_a_table_is_read_as_a_log(handmade_run: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    odd = tmp_path / "thermo.csv"
    shutil.copy(handmade_run / "log.lammps", odd)
    rc, _, err = analyze(capsys, odd, "-o", tmp_path / "out", "--column", "E=TotEng", "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "out" / "summary.csv").iloc[0]
    assert row["series_source"] == "thermo" and row["dt"] == 0.005 and math.isfinite(row["E"])


# --------------------------------------------------- scene.json beside foreign files
@pytest.fixture
def foreign_beside_a_scene(gas_run: Path, handmade_run: Path, tmp_path: Path) -> Path:
    """The hand-made LJ run's log and minimal dump in a folder with the gas run's scene.json."""
    d = tmp_path / "mixed"
    d.mkdir()
    for name in ("log.lammps", "dump.minimal"):
        shutil.copy(handmade_run / name, d / name)
    shutil.copy(gas_run / "scene.json", d / "scene.json")
    return d


@pytest.mark.parametrize("which", [".", "log.lammps", "dump.minimal"])
def test_a_scene_json_contradicted_by_the_files_is_an_error_naming_both(
        foreign_beside_a_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], which: str) -> None:
    d = foreign_beside_a_scene
    rc, _, err = analyze(capsys, d / which, "-o", tmp_path / "out", "--column", "E=TotEng")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith(f"selfprop: error: scene.json = '{d / 'scene.json'}'")
    # the log's own time step and pair style against the scene's
    assert f"dt = 0.000351241 there, 0.005 in {d / 'log.lammps'}" in err
    assert f"pair_style lj/cut in {d / 'log.lammps'}" in err and "Y = 100000" in err
    if which != "log.lammps":
        assert f"N = 73 there, 144 in {d / 'dump.minimal'}" in err


def test_the_scene_of_its_own_run_is_used(gas_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No contradiction: the dump beside its scene.json and log takes Y and dt from them."""
    rc, _, err = analyze(capsys, gas_run / "dump.lammpstrj", "-o", tmp_path, "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "summary.csv").iloc[0]
    assert row["Y"] == 1.0e5 and row["dt"] == pytest.approx(0.0003512407365520363, rel=1e-12)


# ----------------------------------------------------------- multi and yaml logs
LJ_DECK = """units lj
atom_style atomic
lattice fcc 0.8442
region box block 0 3 0 3 0 3
create_box 1 box
create_atoms 1 box
mass 1 1.0
velocity all create 3.0 87287 loop geom
pair_style lj/cut 2.5
pair_coeff 1 1 1.0 1.0 2.5
fix 1 all nve
thermo_style {style}
thermo 50
run 200
"""


@pytest.mark.parametrize("style", ["multi", "yaml"])
def test_multi_and_yaml_thermo_logs_are_parsed(tmp_path: Path, style: str, capsys: pytest.CaptureFixture[str]) -> None:
    deck = tmp_path / "in.lj"
    deck.write_text(LJ_DECK.format(style=style) + "thermo_style custom step temp etotal\nrun 100\n")
    (tmp_path / "run").mkdir()
    lmp(deck, tmp_path / "run")
    df = parse_log(tmp_path / "run" / "log.lammps")
    # five rows of the first run, then two of the one-line second run (its step 200 replaces the first's)
    assert list(df["step"]) == [0, 50, 100, 150, 200, 250, 300]
    assert np.all(np.isfinite(df["PotEng"].iloc[:4])) and np.all(np.isfinite(df["TotEng"].iloc[4:]))
    assert df["Temp"].iloc[0] == pytest.approx(3.0, abs=1e-4)
    rc, _, err = analyze(capsys, tmp_path / "run" / "log.lammps", "-o", tmp_path / "out", "--column", "E=PotEng",
                         "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "out" / "summary.csv").iloc[0]
    assert row["series_source"] == "thermo" and row["t_end"] == 300 and -7 < row["E"] < -4


def test_a_log_of_only_a_multi_run(tmp_path: Path) -> None:
    deck = tmp_path / "in.lj"
    deck.write_text(LJ_DECK.format(style="multi"))
    (tmp_path / "run").mkdir()
    lmp(deck, tmp_path / "run")
    df = parse_log(tmp_path / "run" / "log.lammps")
    assert list(df["step"]) == [0, 50, 100, 150, 200]
    # the multi block's values, as LAMMPS printed them (4 decimals)
    assert df["Temp"].iloc[0] == 3.0 and {"KinEng", "PotEng", "Press", "CPU"} <= set(df.columns)


# ---------------------------------------------------------- a pour (variable N)
def test_the_pour_dump_frame_by_frame(pour_run: Path) -> None:
    idx = scan_dump(pour_run / "dump.pour")
    counts = idx.atom_counts
    assert counts[0] == 0 and counts[-1] == 150 and np.all(np.diff(counts) >= 0)
    frames = list(iter_frames(idx))
    assert [f.n for f in frames] == list(counts)
    last = frames[-1]
    # boundary f fm p: walls at x = 0, 20 and y = 0; the top follows the grains (no wall)
    assert last.boundary == ("ff", "fm") and last.walls == (True, False) and last.periodic == (False, False)
    assert last.radius is not None and 0.25 <= last.radius.min() and last.radius.max() <= 0.5
    # a settled pile: every grain below the insertion slab (y 12..16), most near the floor
    assert np.median(last.positions[:, 1]) < 5.0


def test_a_poured_pile_is_analysed_with_its_own_n_and_no_phase(pour_run: Path, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str],
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    shown: dict[str, Any] = {}
    real = figures.snapshot

    def spy(*args: Any, **kwargs: Any) -> Any:
        shown.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(figures, "snapshot", spy)
    with pytest.warns(ChangingSystemWarning, match=r"N changes between frames \(0 at first, 0 to 150, 150 at last\)"):
        rc, out, err = analyze(capsys, pour_run, "-o", tmp_path)
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "summary.csv").iloc[0]
    last = read_frame(pour_run / "dump.pour", -1)
    assert last.radius is not None
    assert row["N"] == 150
    assert row["C"] == pytest.approx(np.sum(np.pi * last.radius**2) / 400.0, rel=1e-12)
    assert row["phase"] == "not applicable"
    assert row["phase_note"] == ("N changes between frames; the box is not closed by walls (boundary ff fm: "
                                 "shrink-wrapped); an external field (fix gravity)")
    assert "phase = not applicable" in out
    assert "C_wall" not in row or math.isnan(row["C_wall"])  # no ring along walls on all sides
    frames = pd.read_csv(tmp_path / pour_run.name / "frames.csv")
    assert list(frames["N"]) == list(scan_dump(pour_run / "dump.pour").atom_counts)
    assert frames["KE"].isna().iloc[0] and frames["KE"].iloc[1:].notna().all()  # the empty first frame
    assert "$N = 150$" in shown["title"] and shown["edges"] == ("ff", "fm")


def test_a_warning_is_one_line_on_the_command_line(pour_run: Path, tmp_path: Path) -> None:
    proc = subprocess.run([str(Path(sys.executable).parent / "selfprop"), "analyze", str(pour_run), "-o",
                           str(tmp_path), "--no-figures"], capture_output=True, text=True, check=True)
    warned = [line for line in proc.stderr.splitlines() if "warning" in line.lower()]
    assert warned[0].startswith(f"selfprop: warning: {pour_run / 'dump.pour'}: N changes")
    # the rest are the verdict's (a pile settling is no steady state), each one line too
    assert all(w.startswith("selfprop: warning: ") for w in warned), warned
    assert not any("not finite" in w for w in warned), warned  # the empty first frame is no blow-up


def test_a_box_that_changes_is_no_system_for_the_phase_rule(gas_run: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """The gas dump with its box widened by 1 from the middle on (as fix deform would)."""
    text = (gas_run / "dump.lammpstrj").read_text()
    frames = text.split("ITEM: TIMESTEP")
    half = len(frames) // 2
    frames[half:] = [f.replace("1.2000000000000000e+01", "1.3000000000000000e+01", 1) for f in frames[half:]]
    dump = tmp_path / "deformed.lammpstrj"
    dump.write_text("ITEM: TIMESTEP".join(frames))
    with pytest.warns(ChangingSystemWarning, match="the box changes between frames"):
        rc, _, err = analyze(capsys, dump, "-o", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "out" / "summary.csv").iloc[0]
    assert row["phase"] == "not applicable" and row["phase_note"] == "the box changes between frames"
    assert row["Lx"] == 13.0 and row["Ly"] == 12.0  # the largest box


def test_the_phase_rule_applies_to_a_closed_box_only() -> None:
    assert phase_rule_exclusions(boundary=("ff", "ff")) == []
    assert phase_rule_exclusions() == []  # nothing known: classified
    assert phase_rule_exclusions(boundary=("pp", "pp")) == [
        "the box is not closed by walls (boundary pp pp: periodic)"]
    assert phase_rule_exclusions(n_changes=True, boundary=("ff", "ff")) == ["N changes between frames"]


def test_the_selfprop_runs_keep_their_phase(vortex_run: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = analyze(capsys, vortex_run, "-o", tmp_path, "--no-figures")
    assert rc == 0, err
    row = pd.read_csv(tmp_path / "summary.csv").iloc[0]
    assert row["phase"] == "vortex" and ("phase_note" not in row or not isinstance(row["phase_note"], str))


# ------------------------------------------------------------ snapshot layout
@pytest.mark.parametrize("box", [(12.0, 12.0), (100.0, 50.0), (200.0, 20.0), (10.0, 40.0)])
def test_the_speed_key_clears_the_axis_labels(box: tuple[float, float], tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """The key's text and arrow overlap neither the x label nor the tick labels, for a
    square, a wide, a very wide and a tall box (the pour's 100 x 50 overlapped)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 1, (300, 2)) * np.array(box)
    fig = figures.snapshot(pos, rng.normal(size=(300, 2)), box, edges=("ff", "fm"), title="$N = 300$")
    ax = fig.axes[0]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    key = next(a for a in ax.get_children() if type(a).__name__ == "QuiverKey")
    key_box = key.text.get_window_extent(renderer)
    others = [ax.xaxis.label.get_window_extent(renderer)]
    others += [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_visible() and t.get_text()]
    for other in others:
        assert not key_box.overlaps(other), (box, key_box, other)
    # and it lies below the axes, inside the saved figure
    assert key_box.y1 < ax.get_window_extent(renderer).y0
    # boundary f fm: walls left, right and bottom; no line along the shrink-wrapped top
    walls = [line.get_ydata() for line in ax.lines if line.get_linewidth() == 1.6]
    assert len(walls) == 3 and [box[1], box[1]] not in [list(y) for y in walls]
