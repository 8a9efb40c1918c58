"""The step-duration experiment (workflows/studies/waiting.py): its plan is the one its docstring
states, the hysteresis width and its error come from each seed's own pair of legs, and a
tiny run writes waiting.json and the figure."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import pytest

from selfprop import cli
from selfprop.analysis.phase import Transition
from selfprop.errors import SceneError
from selfprop.workflows.studies import waiting
from selfprop.workflows.studies.reproduce import base_scene


def tr(direction: str, seed: int, gc: float, err: float, found: bool = True) -> Transition:
    return Transition(15.0, 0.45, 1.0, 1e5, direction, gc, err, (gc - 0.25, gc + 0.25), found,
                      bound="" if found else "below", seed=seed)


def test_plan_is_what_the_docstring_says() -> None:
    plan = waiting.make_plan()
    assert sorted(plan) == [10.0, 30.0, 100.0, 300.0]
    for t, spec in plan.items():
        run = spec.base["run"]
        assert run["t_equil"] == pytest.approx(t / 3)
        assert run["t_equil"] + run["t_measure"] == pytest.approx(t)
        assert spec.grid == {"disks.seed": [1, 2, 3]}
        assert spec.key == "contact.gamma" and spec.direction == "up_down"
        assert spec.values == [3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
        assert spec.refine == [0.5, 0.25]
        assert (spec.base["box"]["L"], spec.base["disks"]["C"], spec.base["drive"]["a"],
                spec.base["contact"]["Y"]) == (15.0, 0.45, 1.0, 1e5)
        # each step goes up 3..9 and back down to 3
        assert [v for d, v in spec.sequence()] == [3, 4, 5, 6, 7, 8, 9, 8, 7, 6, 5, 4, 3]
    # t_step = 30 is the reproduction's own step, 10 + 20
    r30, r = plan[30.0].base["run"], base_scene()["run"]
    assert (r30["t_equil"], r30["t_measure"]) == (r["t_equil"], r["t_measure"])


def test_width_is_the_mean_of_each_seeds_width_with_the_ensemble_error() -> None:
    up = [tr("up", 1, 5.8, 0.2), tr("up", 2, 5.5, 0.2), tr("up", 3, 6.1, 0.2)]
    down = [tr("down", 1, 4.9, 0.1), tr("down", 2, 5.0, 0.1), tr("down", 3, 4.6, 0.1)]
    w = waiting.hysteresis_width(up, down)
    widths = [0.9, 0.5, 1.5]
    assert w["widths"] == pytest.approx(widths)
    assert w["width"] == pytest.approx(statistics.mean(widths))
    seed_err = statistics.stdev(widths) / math.sqrt(3)
    fit = math.hypot(0.2, 0.1)
    assert w["width_seed_err"] == pytest.approx(seed_err)
    assert w["width_fit_err"] == pytest.approx(fit)
    assert w["width_err"] == pytest.approx(max(seed_err, fit / math.sqrt(3)))
    assert w["found"] and w["n_found"] == 3
    # pairing by seed: the down legs in another order give the same widths
    assert waiting.hysteresis_width(up, down[::-1])["widths"] == pytest.approx(widths)


def test_width_floors_agreeing_seeds_and_skips_a_seed_without_a_transition() -> None:
    up = [tr("up", 1, 6.0, 0.3), tr("up", 2, 6.0, 0.3), tr("up", 3, 6.0, 0.3)]
    down = [tr("down", 1, 5.0, 0.4), tr("down", 2, 5.0, 0.4), tr("down", 3, 3.0, math.nan, found=False)]
    w = waiting.hysteresis_width(up, down)
    assert (w["n_seeds"], w["n_found"], w["found"]) == (3, 2, False)
    assert w["seeds"] == [1, 2]
    assert w["width"] == pytest.approx(1.0)
    # two equal widths have no spread: the error is the per-seed error / sqrt(2)
    assert w["width_err"] == pytest.approx(0.5 / math.sqrt(2))


def _record(t: float, up: float, down: float, err: float) -> dict[str, object]:
    return {"t_step": t, "up": {"gamma_c": up, "gamma_c_err": err, "found": True},
            "down": {"gamma_c": down, "gamma_c_err": err, "found": True},
            "width": {"width": up - down, "width_err": err * math.sqrt(2), "found": True}}


def test_convergence_against_the_longest_duration() -> None:
    recs = [_record(10, 7.0, 4.0, 0.1), _record(30, 6.0, 5.0, 0.1), _record(100, 5.55, 5.3, 0.1),
            _record(300, 5.5, 5.4, 0.1)]
    c = waiting.convergence(recs)
    assert c["reference_t_step"] == 300
    assert [a["up"] for a in c["agrees"]] == [False, False, True, True]
    assert c["shortest_converged"] == 100
    # 0.1 +- 0.14 is no width
    assert c["hysteresis_survives"] is False


def test_output_dir_with_foreign_files_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SceneError, match=r"notes\.txt"):
        waiting.check_output(tmp_path, force=False)
    waiting.check_output(tmp_path, force=True)
    with pytest.raises(SceneError, match=r"--durations = '10,-1': must be step durations > 0"):
        waiting.parse_durations("10,-1")
    assert cli.main(["waiting", "-o", str(tmp_path), "--durations", "10,-1"]) == 2


def test_tiny_run_writes_the_json_and_the_figure(tmp_path: Path) -> None:
    tiny = {"box": {"L": 8.0}, "contact": {"Y": 5.0e3}}
    plan = waiting.make_plan([1.5, 3.0], [1, 2], gammas=[1.0, 3.0, 5.0, 7.0], refine=[1.0], **tiny)
    for spec in plan.values():
        spec.base["run"]["dt"] = "tc/25"
    res = waiting.run(tmp_path, plan, progress=False)
    data = json.loads((tmp_path / "waiting.json").read_text())
    found = 0
    assert [r["t_step"] for r in data["durations"]] == [1.5, 3.0]
    for r in data["durations"]:
        assert r["t_equil"] == pytest.approx(r["t_step"] / 3)
        assert r["width"]["n_seeds"] == 2
        assert isinstance(r["steady"], bool) and r["disk_steps"] > 0
        # each seed's width is its own up leg's gamma_c less its own down leg's
        up = dict(zip(r["up"]["seeds"], r["up"]["gamma_c_seeds"], strict=True))
        down = dict(zip(r["down"]["seeds"], r["down"]["gamma_c_seeds"], strict=True))
        for seed, w in zip(r["width"]["seeds"], r["width"]["widths"], strict=True):
            assert w == pytest.approx(up[seed] - down[seed])
        found += r["width"]["n_found"]
    assert found >= 1  # the plan's tiny box has a transition on both legs of some seed
    assert (tmp_path / "waiting.png").stat().st_size > 0
    assert res["convergence"]["reference_t_step"] == 3.0
