"""``selfprop reproduce --movie``: the vortex run of fig5 as a GIF, one frame per dump frame."""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from selfprop.analysis.dump import scan_dump
from selfprop.workflows.studies.reproduce import MOVIE_NAME, reproduce


def test_smoke_reproduction_writes_the_vortex_movie(tmp_path: Path) -> None:
    report = reproduce("smoke", tmp_path, progress=False, movie=True)
    movie = Path(report["movie"])
    assert movie == tmp_path / MOVIE_NAME
    snaps = {round(s["gamma"]): s for s in report["snapshots"]}
    assert 5 in snaps
    dumps = [p for p in (tmp_path / "runs").rglob("dump.lammpstrj")]
    n = max(len(scan_dump(p)) for p in dumps)  # both snapshot runs have the same length
    with Image.open(movie) as im:
        assert im.n_frames == n
