"""Dump reading: real dumps of a selfprop run and of a hand-written deck, both engines,
truncated and damaged files, bounded memory."""

from __future__ import annotations

import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from simhelpers import renumbered

from selfprop.analysis import observables as ob
from selfprop.analysis.dump import iter_frames, read_frame, scan_dump
from selfprop.analysis.errors import InputError, TruncatedDumpWarning


def frames(path: Path | str, engine: str) -> list:
    return list(iter_frames(path, engine=engine))


def assert_same_frames(a: list, b: list) -> None:
    assert len(a) == len(b) > 0
    for fa, fb in zip(a, b, strict=True):
        assert fa.step == fb.step
        assert (fa.lx, fa.ly, fa.periodic) == (fb.lx, fb.ly, fb.periodic)
        np.testing.assert_array_equal(fa.ids, fb.ids)
        # MDAnalysis stores positions and velocities as float32
        np.testing.assert_allclose(fa.positions, fb.positions, rtol=2e-7, atol=2e-6)
        np.testing.assert_allclose(fa.velocities, fb.velocities, rtol=2e-7, atol=2e-6)
        for x, y in ((fa.radius, fb.radius), (fa.mass, fb.mass)):
            assert (x is None) == (y is None)
            if x is not None:
                np.testing.assert_allclose(x, y)


# ------------------------------------------------------------------ real dumps
def test_columnar_matches_mdanalysis_on_a_selfprop_dump(gas_run: Path) -> None:
    dump = gas_run / "dump.lammpstrj"
    assert_same_frames(frames(dump, "columnar"), frames(dump, "mdanalysis"))


def test_columnar_matches_mdanalysis_on_a_handmade_padded_dump(handmade_run: Path) -> None:
    dump = handmade_run / "dump.padded"
    assert_same_frames(frames(dump, "columnar"), frames(dump, "mdanalysis"))


@pytest.mark.parametrize("engine", ["columnar", "mdanalysis"])
def test_scaled_positions_in_a_box_off_the_origin(handmade_run: Path, engine: str) -> None:
    """xs ys zs are unscaled with the box from the file (MDAnalysis 2.11 alone would also
    subtract xlo from them; the reader undoes that)."""
    scaled = frames(handmade_run / "dump.scaled", engine)
    plain = frames(handmade_run / "dump.padded", "columnar")
    for a, b in zip(scaled, plain, strict=True):
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-4)


def test_box_and_boundaries_come_from_the_file(gas_run: Path, handmade_run: Path) -> None:
    f = read_frame(gas_run / "dump.lammpstrj", 0)
    assert (f.lx, f.ly, f.periodic, f.walls) == (12.0, 12.0, (False, False), (True, True))
    assert f.radius is not None and np.all(f.radius == 0.5)
    h = read_frame(handmade_run / "dump.padded", -1)
    side = 12 * np.sqrt(2)  # 12 lattice spacings of sqrt(1 / 0.5)
    assert h.lx == pytest.approx(side) and h.ly == pytest.approx(side)
    assert h.periodic == (True, True)
    assert h.origin == pytest.approx((-side / 2, -side / 2))
    assert h.n == 144 and h.step == 3000
    # positions are measured from the lower corner; the periodic box lets atoms drift a little out
    assert np.all(h.positions > -0.5) and np.all(h.positions < side + 0.5)


def test_the_minimal_two_dimensional_dump(handmade_run: Path) -> None:
    """'id type x y vx vy': no z, which MDAnalysis cannot read; the columnar engine can."""
    mini = frames(handmade_run / "dump.minimal", "columnar")
    padded = frames(handmade_run / "dump.padded", "columnar")
    assert [f.step for f in mini] == [f.step for f in padded]
    for a, b in zip(mini, padded, strict=True):
        np.testing.assert_allclose(a.positions, b.positions, atol=2e-5)  # dump.minimal has 6 digits
        np.testing.assert_allclose(a.velocities, b.velocities, rtol=1e-5, atol=1e-5)
    with pytest.raises(InputError, match=r"no z column.*--engine columnar"):
        frames(handmade_run / "dump.minimal", "mdanalysis")


def test_dump_observables_match_the_thermo_lammps_computed(gas_run: Path) -> None:
    """M, order, KE and E_el from the dump agree with what LAMMPS printed at the same steps."""
    thermo = pd.read_parquet(gas_run / "thermo.parquet").set_index("step")
    checked = 0
    for f in iter_frames(gas_run / "dump.lammpstrj"):
        if f.step not in thermo.index:
            continue
        row = thermo.loc[f.step]
        c = f.centre
        assert ob.kinetic_momentum(f.positions, f.velocities, c) == pytest.approx(row["M"], rel=1e-7, abs=1e-6)
        assert ob.order_parameter(f.positions, f.velocities, c) == pytest.approx(row["order"], abs=1e-8)
        assert ob.kinetic_energy(f.velocities) == pytest.approx(row["KE"], rel=1e-8)
        e_el = ob.elastic_energy(f.positions, f.radius, 1.0e5, box=(f.lx, f.ly), walls=f.walls)
        assert e_el == pytest.approx(row["E_el"], rel=1e-5, abs=1e-6)
        checked += 1
    assert checked >= 10


# ------------------------------------------------------------ truncated files
def cut_copy(src: Path, dst: Path, nbytes: int) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[:nbytes])
    return dst


def frame_starts(path: Path) -> list[int]:
    return [f.start for f in scan_dump(path).frames]


@pytest.mark.parametrize("engine", ["columnar", "mdanalysis"])
@pytest.mark.parametrize("where", ["mid-line", "after-a-line", "in-header"])
def test_truncated_last_frame_is_dropped_with_a_warning(gas_run: Path, tmp_path: Path, engine: str,
                                                        where: str) -> None:
    src = gas_run / "dump.lammpstrj"
    starts = frame_starts(src)
    full = frames(src, "columnar")
    last = starts[-1]
    data = src.read_bytes()
    atoms = data.index(b"ITEM: ATOMS", last)
    first_atom = data.index(b"\n", atoms) + 1
    cut = {
        "mid-line": first_atom + 500 + 7,
        "after-a-line": data.index(b"\n", first_atom + 500) + 1,
        "in-header": last + 20,
    }[where]
    dump = cut_copy(src, tmp_path / "cut.lammpstrj", cut)
    with pytest.warns(TruncatedDumpWarning, match="cut off mid-write"):
        got = frames(dump, engine)
    assert len(got) == len(full) - 1
    assert [f.step for f in got] == [f.step for f in full[:-1]]


def test_last_atom_line_without_its_newline_is_incomplete(gas_run: Path, tmp_path: Path) -> None:
    src = gas_run / "dump.lammpstrj"
    size = src.stat().st_size
    dump = cut_copy(src, tmp_path / "cut.lammpstrj", size - 3)  # the last number lost two digits
    with pytest.warns(TruncatedDumpWarning):
        idx = scan_dump(dump)
    assert len(idx) == len(scan_dump(src)) - 1


def test_a_complete_file_raises_no_warning(gas_run: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        idx = scan_dump(gas_run / "dump.lammpstrj")
    assert not idx.truncated


def test_a_cut_header_of_the_next_frame_keeps_the_complete_one(gas_run: Path, tmp_path: Path) -> None:
    src = gas_run / "dump.lammpstrj"
    starts = frame_starts(src)
    dump = cut_copy(src, tmp_path / "cut.lammpstrj", starts[2] + 3)  # "ITE"
    with pytest.warns(TruncatedDumpWarning):
        got = frames(dump, "columnar")
    assert len(got) == 2


def test_the_warning_can_be_filtered(gas_run: Path, tmp_path: Path) -> None:
    src = gas_run / "dump.lammpstrj"
    dump = cut_copy(src, tmp_path / "cut.lammpstrj", src.stat().st_size - 100)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", TruncatedDumpWarning)
        assert len(scan_dump(dump)) >= 1


# ------------------------------------------------------------- bad input
def test_damaged_middle_frame_is_an_error(gas_run: Path, tmp_path: Path) -> None:
    src = gas_run / "dump.lammpstrj"
    lines = src.read_bytes().split(b"\n")
    del lines[30]  # an atom line of the first frame
    dump = tmp_path / "damaged.lammpstrj"
    dump.write_bytes(b"\n".join(lines))
    with pytest.raises(InputError, match="damaged"):
        scan_dump(dump)


def test_empty_dump(tmp_path: Path) -> None:
    dump = tmp_path / "empty.lammpstrj"
    dump.write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        scan_dump(dump)


def test_a_dump_with_no_complete_frame(gas_run: Path, tmp_path: Path) -> None:
    dump = cut_copy(gas_run / "dump.lammpstrj", tmp_path / "cut.lammpstrj", 300)
    with pytest.raises(InputError, match="no complete frame"):
        scan_dump(dump)


def test_missing_columns_are_named(gas_run: Path, tmp_path: Path) -> None:
    text = (gas_run / "dump.lammpstrj").read_text().replace("ITEM: ATOMS id radius x y z vx vy vz",
                                                             "ITEM: ATOMS id radius x y z fx fy fz")
    dump = tmp_path / "forces.lammpstrj"
    dump.write_text(text)
    with pytest.raises(InputError, match=r"lacks the column\(s\) vx, vy"):
        scan_dump(dump)


def test_not_a_dump_and_not_there(gas_run: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="ITEM: TIMESTEP"):
        scan_dump(gas_run / "log.lammps")
    with pytest.raises(InputError, match="does not exist"):
        scan_dump(tmp_path / "nothing.lammpstrj")
    with pytest.raises(InputError, match="directory"):
        scan_dump(tmp_path)
    with pytest.raises(ValueError, match="engine"):
        iter_frames(gas_run / "dump.lammpstrj", engine="fast")


def test_nan_in_a_frame_is_an_error(gas_run: Path, tmp_path: Path) -> None:
    lines = (gas_run / "dump.lammpstrj").read_text().split("\n")
    fields = lines[12].split()
    fields[5] = "nan"
    lines[12] = " ".join(fields)
    dump = tmp_path / "nan.lammpstrj"
    dump.write_text("\n".join(lines))
    with pytest.raises(InputError, match="non-finite"):
        frames(dump, "columnar")


# --------------------------------------------------------------- bounded memory
@pytest.mark.parametrize("engine", ["columnar", "mdanalysis"])
def test_memory_does_not_grow_with_the_number_of_frames(gas_run: Path, tmp_path: Path, engine: str) -> None:
    src = gas_run / "dump.lammpstrj"
    idx = scan_dump(src)
    one = src.read_bytes()[idx.frames[0].start : idx.frames[0].end]
    short, long = tmp_path / "short.lammpstrj", tmp_path / "long.lammpstrj"
    short.write_bytes(renumbered(one, 5))
    long.write_bytes(renumbered(one, 100))

    def peak(path: Path) -> int:
        tracemalloc.start()
        n = sum(1 for _ in iter_frames(path, engine=engine))
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert n == (5 if path == short else 100)
        return top

    peak(short)  # imports and caches
    assert peak(long) < 1.5 * peak(short) + 200_000


def test_every_and_read_frame(gas_run: Path) -> None:
    dump = gas_run / "dump.lammpstrj"
    allf = frames(dump, "columnar")
    some = list(iter_frames(dump, every=3, start=1))
    assert [f.step for f in some] == [f.step for f in allf[1::3]]
    assert read_frame(dump, -1).step == allf[-1].step
    with pytest.raises(IndexError, match="complete frame"):
        read_frame(dump, len(allf))

