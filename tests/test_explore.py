"""workflows/studies/explore.py (`selfprop explore`): its scenes, its measures on known inputs, and
one section run end to end (the periodic stream, whose physics is exact)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from selfprop.cli import main as cli_main
from selfprop.workflows.batch import Job, run_scenes
from selfprop.workflows.spec import load_sweep
from selfprop.workflows.studies import explore as ex

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize(("which", "file"), [("noise", "noise-gamma-c.toml"), ("density", "density-gamma-c.toml"),
                                             ("noise-shift", "noise-shift.toml")])
def test_the_sweeps_are_the_example_files(which: str, file: str) -> None:
    """A user who runs the example file runs the chains the explorations run."""
    from selfprop.workflows.chain import build_chains

    mine, theirs = ex.sweep_spec(which), load_sweep(EXAMPLES / file)
    assert (mine.grid, mine.values, mine.direction, mine.refine, mine.settle) == (
        theirs.grid, theirs.values, theirs.direction, theirs.refine, theirs.settle)
    assert [c.identity for c in build_chains(mine, Path("a"))] == [c.identity for c in build_chains(theirs, Path("b"))]


def test_first_look_scenes() -> None:
    rect = ex.scene("r", {"box.Lx": 45.0, "box.Ly": 15.0})
    assert (rect.box.lx, rect.box.ly, rect.N, rect.contact.gn, rect.drive.a) == (45.0, 15.0, 387, 11.0, 5.0)
    assert (rect.run.t_equil, rect.run.t_measure) == (10.0, 60.0)
    noisy = ex.drive_scene(20.0, 2, noise=0.1)
    assert (noisy.name, noisy.contact.gn, noisy.drive.noise, noisy.disks.seed) == ("g20-D0.1-s2", 20.0, 0.1, 2)
    # the plain drive of section 4 is section 3's D_r = 0 scene, under one name
    assert ex.drive_scene(11.0, 1, c_star=None) == ex.drive_scene(11.0, 1, noise=0.0)
    assert ex.drive_name(11.0, 1, 0.0, 0.7) == "g11-Cs0.7-s1"


def test_vortex_fractions_count_only_the_window() -> None:
    frames = pd.DataFrame({"time": np.arange(10.0), "n_vortices": [0, 0, 0, 1, 1, 1, 2, 1, 3, 1]})
    f = ex.vortex_fractions(frames, 3.0)
    assert f["n_frames"] == 7
    assert (f["f0"], f["f1"], f["f2"], f["f3"]) == (0.0, pytest.approx(5 / 7), pytest.approx(1 / 7),
                                                    pytest.approx(1 / 7))
    assert f["n_vortices"] == 1.0
    assert math.isnan(ex.vortex_fractions(frames, 20.0)["f1"])


def test_stream_measures_of_a_uniformly_accelerated_stream() -> None:
    """Every disk with the same velocity, its speed growing at a = 5: polarisation 1, no
    spread, slope a; a frame of random directions first."""
    rng = np.random.default_rng(1)
    frames = [SimpleNamespace(step=0, velocities=rng.normal(size=(50, 2)))]
    for k in range(1, 30):
        t = k * 1.0
        frames.append(SimpleNamespace(step=k * 100, velocities=np.tile([0.6 * 5 * t, 0.8 * 5 * t], (50, 1))))
    m = ex.stream_measures(frames, dt_step=0.01)
    assert m["polarisation_first"] < 0.5 and m["polarisation_last"] == pytest.approx(1.0)
    assert m["t_polarised"] == 1.0
    assert m["speed_spread_last"] == pytest.approx(0.0, abs=1e-12)
    assert m["speed_slope"] == pytest.approx(5.0)


def test_periodic_section_streams_at_the_drive_acceleration(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One seed of section 2: with every disk moving alike nothing dissipates, so the mean
    speed grows at a = 5; the verdict says no steady state and the phase rule does not apply."""
    monkeypatch.setattr(ex, "SEEDS", (1,))
    res = ex.periodic(tmp_path, 1, False, None)
    (row,) = res["rows"]
    assert row["speed_slope"] == pytest.approx(5.0, rel=1e-3)
    assert row["polarisation_last"] > 0.999
    assert row["phase"] == "not applicable" and row["steady"] is False
    assert any(t.startswith("drift:E") for t in row["failed"])
    assert "| 1 |" in res["markdown"] and "periodic" in res["markdown"]


def test_run_scenes_keeps_the_order_and_reuses(tmp_path: Path) -> None:
    scenes = [ex.scene(f"s{k}", {"disks.seed": k}, run={"t_equil": 0.5, "t_measure": 1.0}) for k in (1, 2)]
    jobs = [Job(sc, tmp_path / sc.name) for sc in scenes]
    first = run_scenes(jobs, workers=2)
    assert [s["identity"] for s in first] != [first[0]["identity"]] * 2
    again = run_scenes(list(reversed(jobs)), workers=1)
    assert [s["identity"] for s in again] == [s["identity"] for s in reversed(first)]
    assert [s["wall_time_s"] for s in again] == [s["wall_time_s"] for s in reversed(first)]  # reused, not rerun


def test_cli_refuses_an_unknown_section_and_bad_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["explore", "vortexes", "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "vortexes" in err and "rectangles" in err
    assert cli_main(["explore", "periodic", "-o", str(tmp_path / "x"), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_explore_json_keeps_the_sections_of_earlier_calls(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two calls, one section each: explore.json and explore.md hold both, in the page's
    order, each with its own wall time; a section run again replaces its entry."""
    def fake(table: str) -> ex.Callable[..., dict[str, ex.Any]]:
        return lambda out, workers, force, progress: {"markdown": f"{table}\n", "rows": []}

    monkeypatch.setattr(ex, "RUNNERS", {"rectangles": fake("R1"), "periodic": fake("P1")})
    ex.explore(tmp_path, ["periodic"], workers=1)
    ex.explore(tmp_path, ["rectangles"], workers=1)
    monkeypatch.setitem(ex.RUNNERS, "periodic", fake("P2"))
    rec = ex.explore(tmp_path, ["periodic"], workers=1)
    assert list(rec["sections"]) == ["rectangles", "periodic"]
    assert rec["total_wall_time_s"] == pytest.approx(sum(v["wall_time_s"] for v in rec["sections"].values()))
    md = (tmp_path / "explore.md").read_text()
    assert md.index("## rectangles") < md.index("## periodic") and "R1" in md and "P2" in md and "P1" not in md
    assert (tmp_path / "periodic" / "results.md").read_text() == "P2\n"
