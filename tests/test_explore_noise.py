"""The stationary noise gamma_c (workflows/studies/explore_noise.py): each step is a run of its
own from the previous step's final state, with a fresh drive angle, its own noise seed and an
equilibration of EQUIL_TIMES / D_r."""

from __future__ import annotations

import copy
import itertools
from pathlib import Path

import numpy as np
import pytest

from selfprop.initial import last_dump_frame
from selfprop.mapping import to_lammps
from selfprop.workflows.studies import explore_noise as en
from selfprop.workflows.studies.explore_density_every import COMMON_SCENE


def test_the_steps_of_a_chain() -> None:
    assert en.sequence((1.0, 3.0, 5.0)) == [("up", 1.0), ("up", 3.0), ("up", 5.0), ("down", 3.0), ("down", 1.0)]
    first = en.step_scene(0.01, 2, 0, "up", 1.0, None)
    assert first.run.t_equil == pytest.approx(300.0) and first.run.t_measure == en.T_MEASURE
    assert first.disks.init != "from_run" and first.disks.seed == 2000 and first.drive.noise == 0.01
    p = to_lammps(first)
    # two frames, the first and the last: the next step starts from the last
    assert first.output.dump_every == p.n_equil + p.n_measure


def _tiny() -> dict[str, object]:
    base = copy.deepcopy(COMMON_SCENE)
    base["box"]["L"] = 8.0
    base["contact"]["Y"] = 5.0e3
    base["run"]["dt"] = "tc/25"
    return base


def test_a_tiny_chain_continues_each_step_from_the_last_frame(tmp_path: Path) -> None:
    table = en.run_all(tmp_path, noises=[1.0], seeds=[1], t_measure=1.0, gammas=(1.0, 5.0), base=_tiny(),
                       workers=1)
    assert list(table["direction"]) == ["up", "up", "down"] and list(table["gamma"]) == [1.0, 5.0, 1.0]
    names = [f"D1-s1-{i:02d}-{d}-{g:g}" for i, (d, g) in enumerate(en.sequence((1.0, 5.0)))]
    for i, (before, after) in enumerate(itertools.pairwise(names), start=1):
        direction, gamma = en.sequence((1.0, 5.0))[i]
        scene = en.step_scene(1.0, 1, i, direction, gamma, tmp_path / "runs" / before, 1.0, _tiny())
        assert scene.disks.from_run == str((tmp_path / "runs" / before).resolve())
        assert scene.disks.seed == en.SEED_STRIDE + i  # a noise of its own
        # the next run's data file holds the previous run's last frame, velocities by id
        _, state = last_dump_frame(tmp_path / "runs" / before / "dump.lammpstrj")
        block = (tmp_path / "runs" / after / "data.lmp").read_text().split("Velocities")[1].strip().splitlines()
        rows = np.array([ln.split() for ln in block[: len(state.velocities)]], dtype=float)
        v = rows[np.argsort(rows[:, 0])][:, 1:3]
        assert np.allclose(v, state.velocities, rtol=1e-9, atol=1e-12)
    legs = en.legs(table)
    assert {r["direction"] for r in legs} <= {"up", "down"} and all(r["noise"] == 1.0 for r in legs)
    means = en.step_means(table)
    assert len(means) == 3 and (means["n"] == 1).all()
    assert "| D_r | t_equil | leg |" in en.markdown(legs, means)
