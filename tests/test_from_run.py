"""``[disks] init = "from_run"``: a scene starts from another run's final state (the last
frame of its dump), validated against that run, and is identified by that run's identity,
not by its path."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from simhelpers import SHORT_SCENE

from selfprop import cli
from selfprop.errors import SceneError
from selfprop.initial import last_dump_frame, make_state
from selfprop.provenance import scene_identity
from selfprop.scene import load_scene, scene_from_dict

#: the short scene of the other tests, with a dump: its last frame is the state to start from
SOURCE = SHORT_SCENE.replace('name = "short"', 'name = "source"') + "[output]\ndump_every = 61\n"

FOLLOW = """\
name = "follow"
[box]
L = 10.0
[disks]
init = "from_run"
from_run = "{src}"
[drive]
a = 2.0
[run]
t_equil = 0.05
t_measure = 0.1
"""


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("from_run")
    (d / "source.toml").write_text(SOURCE)
    assert cli.main(["run", str(d / "source.toml"), "-o", str(d / "src")]) == 0
    return d / "src"


def _follow(tmp: Path, src: str, **replace: str) -> Path:
    text = FOLLOW.format(src=src)
    for old, new in replace.items():
        text = text.replace(old, new)
    p = tmp / "follow.toml"
    p.write_text(text)
    return p


def test_the_scene_starts_from_the_last_frame_of_the_run(source: Path, tmp_path: Path) -> None:
    shutil.copytree(source, tmp_path / "src")
    scene = load_scene(_follow(tmp_path, "src"))  # relative to the scene file
    assert scene.disks.from_run == str((tmp_path / "src").resolve())
    step, last = last_dump_frame(source / "dump.lammpstrj")
    assert step == 427 // 61 * 61 and scene.N == len(last.positions) == 51
    state = make_state(scene)
    np.testing.assert_array_equal(state.positions, last.positions)
    np.testing.assert_array_equal(state.velocities, last.velocities)
    out = tmp_path / "follow"
    assert cli.main(["run", str(tmp_path / "follow.toml"), "-o", str(out)]) == 0
    data = (out / "data.lmp").read_text().split("Atoms # sphere")[1].split("Velocities")[0].split()
    xy = np.array(data, dtype=float).reshape(-1, 7)[:, 4:6]
    np.testing.assert_array_equal(xy, last.positions)


def test_the_identity_is_the_source_runs_not_its_path(source: Path, tmp_path: Path) -> None:
    here = load_scene(_follow(tmp_path, str(source)))
    shutil.copytree(source, tmp_path / "moved")
    moved = load_scene(_follow(tmp_path, str(tmp_path / "moved")))
    assert here.disks.from_run != moved.disks.from_run
    assert scene_identity(here, None) == scene_identity(moved, None)
    # another run's state (another seed) is another run
    other = tmp_path / "other"
    (tmp_path / "other.toml").write_text(SOURCE.replace("seed = 3", "seed = 4"))
    assert cli.main(["run", str(tmp_path / "other.toml"), "-o", str(other)]) == 0
    assert scene_identity(load_scene(_follow(tmp_path, str(other))), None) != scene_identity(here, None)


def test_what_is_refused(source: Path, tmp_path: Path) -> None:
    def refused(src: str, match: str, **replace: str) -> None:
        with pytest.raises(SceneError, match=match):
            load_scene(_follow(tmp_path, src, **replace))

    refused(str(tmp_path / "nowhere"), r"^disks\.from_run = '.*nowhere': is not a directory; give the directory of a "
                                       r"finished selfprop run with a dump")
    deck_only = tmp_path / "deck"
    (tmp_path / "s.toml").write_text(SOURCE)
    assert cli.main(["deck", str(tmp_path / "s.toml"), "-o", str(deck_only)]) == 0
    refused(str(deck_only), r"^disks\.from_run = '.*deck': is not a finished selfprop run \(no run\.json, "
                            r"dump\.lammpstrj\)")
    refused(str(source), r"^box\.L = 12\.0: differs from the box of .*src \(10 x 10\), whose final state this scene "
                         r"starts from; give the same box as that run \(L = 10\)", **{"L = 10.0": "L = 12.0"})
    refused(str(source), r"^disks\.N = 40: differs from the 51 disks of .*src",
            **{'init = "from_run"': 'init = "from_run"\nN = 40'})
    refused(str(source), r'^disks\.init = \'from_run\': needs from_run; give \[disks\] from_run = "DIR"',
            **{f'from_run = "{source}"': ""})
    with pytest.raises(SceneError, match=r"^disks\.from_run = '.*': is ignored with init = 'rsa'; set init"):
        scene_from_dict({"box": {"L": 10.0}, "disks": {"C": 0.4, "init": "rsa", "from_run": str(source)}})
