"""Every command owns its output folder (selfprop.ownership): what it did not write there is
refused without --force and survives with it, byte for byte; a folder of another kind is
refused. Each case is one that main replaced or mixed before."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_faults import BASE as SCENE
from test_rundir import files, one_error

from selfprop import cli
from selfprop.ownership import MANIFEST

SWEEP = """name = "own"
base = "scene.toml"
[continuation]
key = "contact.gamma"
values = [1.0, 2.0]
direction = "up"
"""


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    (tmp_path / "scene.toml").write_text(SCENE)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    return tmp_path / "scene.toml"


def test_run_and_deck_force_keep_a_users_dump_the_scene_does_not_write(scene: Path, tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", str(scene), "-o", str(out)]) == 0
    (out / "dump.lammpstrj").write_text("the user's own dump\n")
    capsys.readouterr()
    assert cli.main(["run", str(scene), "-o", str(out)]) == 2
    assert "holds files selfprop did not write (dump.lammpstrj)" in one_error(capsys)
    for command in ("run", "deck"):
        assert cli.main([command, str(scene), "-o", str(out), "--force"]) == 0
        assert (out / "dump.lammpstrj").read_text() == "the user's own dump\n", command
    # a scene that writes a dump would write over it: refused, --force or not
    dumping = tmp_path / "dumping.toml"
    dumping.write_text(SCENE + "[output]\ndump_every = 100\n")
    capsys.readouterr()
    assert cli.main(["run", str(dumping), "-o", str(out), "--force"]) == 2
    assert "holds dump.lammpstrj, which selfprop did not write and this run would write over" in one_error(capsys)
    assert (out / "dump.lammpstrj").read_text() == "the user's own dump\n"


def test_sweep_keeps_a_users_own_tables_and_refuses_to_write_over_them(scene: Path, tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "sweep.csv").write_text("mine\n")
    (out / "notes.txt").write_text("mine\n")
    mine = files(out)
    for force in ([], ["--force"]):
        assert cli.main(["sweep", str(tmp_path / "sweep.toml"), "-o", str(out), "--workers", "1", *force]) == 2
        assert "holds sweep.csv, which selfprop did not write and this sweep would write over" in one_error(capsys)
        assert files(out) == mine  # nothing written, not even a lock
    (out / "sweep.csv").unlink()
    assert cli.main(["sweep", str(tmp_path / "sweep.toml"), "-o", str(out), "--workers", "1"]) == 2
    assert "holds files selfprop did not write (notes.txt)" in one_error(capsys)
    assert cli.main(["sweep", str(tmp_path / "sweep.toml"), "-o", str(out), "--workers", "1", "--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine\n" and (out / "sweep.parquet").is_file()
    # a rerun is the sweep's own folder: no --force needed, the user's file still kept
    capsys.readouterr()
    assert cli.main(["sweep", str(tmp_path / "sweep.toml"), "-o", str(out), "--workers", "1", "--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine\n"


def test_a_folder_of_another_kind_is_refused_force_or_not(scene: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert cli.main(["run", str(scene), "-o", str(run)]) == 0
    before = files(run)
    capsys.readouterr()
    for force in ([], ["--force"]):
        assert cli.main(["sweep", str(tmp_path / "sweep.toml"), "-o", str(run), "--workers", "1", *force]) == 2
        assert one_error(capsys).endswith("holds a run of selfprop's, not a sweep; give the sweep a directory of "
                                          "its own")
        assert cli.main(["analyze", str(run), "-o", str(run), "--no-figures", *force]) == 2
        assert one_error(capsys).endswith("holds a run of selfprop's, not an analysis; give the analysis a "
                                          "directory of its own")
    assert files(run) == before and not (run / "chains").exists()


def test_analyze_keeps_a_users_summary_csv(scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert cli.main(["run", str(scene), "-o", str(run)]) == 0
    out = tmp_path / "an"
    out.mkdir()
    (out / "summary.csv").write_text("the user's table\n")
    capsys.readouterr()
    for force in ([], ["--force"]):
        assert cli.main(["analyze", str(run), "-o", str(out), "--no-figures", *force]) == 2
        assert "holds summary.csv, which selfprop did not write" in one_error(capsys)
    assert (out / "summary.csv").read_text() == "the user's table\n"
    (out / "summary.csv").rename(out / "mine.csv")
    assert cli.main(["analyze", str(run), "-o", str(out), "--no-figures", "--force"]) == 0
    assert (out / "mine.csv").read_text() == "the user's table\n" and (out / "summary.csv").is_file()
    # its own output, analysed again: no --force needed
    assert cli.main(["analyze", str(run), "-o", str(out), "--no-figures", "--force"]) == 0
    assert (out / MANIFEST).is_file()


def test_a_portable_deck_into_a_finished_run_is_refused(scene: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", str(scene), "-o", str(out)]) == 0
    before = files(out)
    capsys.readouterr()
    assert cli.main(["deck", str(scene), "-o", str(out), "--portable"]) == 2
    assert "whose deck is not the portable one; write the portable deck to another directory" in one_error(capsys)
    assert files(out) == before


def test_a_study_killed_half_way_finds_its_run_folders_its_own(tmp_path: Path) -> None:
    """The folders a study writes its runs into are recorded before it starts: a kill
    (which runs no cleanup) leaves them claimed, so the rerun resumes instead of refusing."""
    import json

    from selfprop.ownership import check_folder, owning
    from selfprop.workflows.studies.reproduce import REPRODUCTION

    out = tmp_path / "repro"
    with owning(out, REPRODUCTION):
        (out / "runs").mkdir()
        # as if killed here: what the manifest says now is all a rerun would find
        claimed = json.loads((out / MANIFEST).read_text())
    assert claimed == {"kind": "reproduction", "files": ["runs"]}
    assert check_folder(out, REPRODUCTION, REPRODUCTION.owns) == {"runs"}
