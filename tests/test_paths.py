"""The path study (workflows/studies/paths.py): its refined protocol is the reproduction's
own chains, its ramp ends its legs as far past a transition as the reproduction does, the
comparison's arithmetic, and a tiny run writes paths.json and the figure."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from selfprop import cli
from selfprop.errors import SceneError
from selfprop.workflows.chain import build_chains
from selfprop.workflows.studies import paths
from selfprop.workflows.studies.reproduce import COARSE_STEP, SETTLE, make_plan


def test_refined_protocol_is_the_reproductions_own_chains(tmp_path: Path) -> None:
    # the same scenes, values, refinement and settling: the same identities, so the same runs
    spec = paths.make_spec({"L": 15.0, "C": 0.45, "a": 1.0}, "refined", seeds=[1, 2, 3])
    ours = {c.identity for c in build_chains(spec, tmp_path)}
    hyst = make_plan("quick").sweeps["hysteresis"]
    theirs = {c.identity for c in build_chains(hyst, tmp_path) if c.point["drive.a"] == 1.0}
    assert ours == theirs and len(ours) == 3


def test_ramp_is_fine_and_settles_at_the_same_distance_in_gamma() -> None:
    spec = paths.make_spec({"L": 20.0, "C": 0.3, "a": 1.0}, "ramp")
    assert spec.values == [1.0 + 0.5 * i for i in range(21)] and spec.refine == []
    assert spec.settle * paths.RAMP_STEP == SETTLE * COARSE_STEP == 4.0
    assert spec.base["run"]["t_equil"] + spec.base["run"]["t_measure"] == paths.T_STEP
    # a dense point starts from the lattice, as the reproduction's do
    assert paths.make_spec({"L": 15.0, "C": 0.6, "a": 1.0}, "ramp").base["disks"]["init"] == "triangular"
    assert sorted(paths.make_plan()) == sorted(f"{paths.point_name(p)}-{pr}" for p in paths.POINTS
                                               for pr in paths.PROTOCOLS)
    with pytest.raises(ValueError, match="protocol 'zigzag'"):
        paths.make_spec(paths.POINTS[0], "zigzag")


def _leg(gc: float, err: float, found: bool = True) -> dict[str, object]:
    return {"gamma_c": gc, "gamma_c_err": err, "found": found, "bound": "" if found else "above"}


def _rec(up: dict[str, object], down: dict[str, object], width: float, werr: float) -> dict[str, object]:
    return {"up": up, "down": down, "width": {"width": width, "width_err": werr, "found": True}}


def test_compare_is_the_difference_with_errors_in_quadrature() -> None:
    ramp = _rec(_leg(6.0, 0.3), _leg(5.0, 0.4), 1.0, 0.5)
    refined = _rec(_leg(5.2, 0.4), _leg(11.0, math.nan, found=False), 0.5, 0.5)
    c = paths.compare(ramp, refined)
    assert c["up"]["difference"] == pytest.approx(-0.8) and c["up"]["error"] == pytest.approx(0.5)
    assert c["up"]["z"] == pytest.approx(-1.6) and c["up"]["agree"] is True
    # a leg with no transition in range is not compared, never "agrees"
    assert c["down"]["agree"] is None and math.isnan(c["down"]["difference"])
    far = paths.compare(ramp, _rec(_leg(7.2, 0.3), _leg(5.0, 0.4), 1.0, 0.5))
    assert far["up"]["agree"] is False and far["up"]["z"] == pytest.approx(1.2 / math.hypot(0.3, 0.3))


def test_output_dir_with_foreign_files_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SceneError, match=r"notes\.txt"):
        paths.check_output(tmp_path, force=False)
    assert cli.main(["paths", "-o", str(tmp_path)]) == 2
    assert cli.main(["paths", "-o", str(tmp_path / "new"), "--seeds", "0"]) == 2
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_tiny_run_writes_the_json_and_the_figure(tmp_path: Path) -> None:
    tiny = {"box": {"L": 8.0}, "contact": {"Y": 5.0e3}, "run": {"t_equil": 0.5, "t_measure": 1.0, "dt": "tc/25"}}
    point = {"L": 8.0, "C": 0.45, "a": 1.0}
    plan = paths.make_plan([point], [1, 2], **tiny)
    res = paths.run(tmp_path, plan, progress=False)
    data = json.loads((tmp_path / "paths.json").read_text())
    assert [r["point"]["L"] for r in data["points"]] == [8.0]
    rec = res["points"][0]
    assert rec["refined"]["n_refined_runs"] >= 0 and rec["ramp"]["n_refined_runs"] == 0
    for d in ("up", "down"):
        c = rec["refined_minus_ramp"][d]
        if c["agree"] is not None:
            assert c["difference"] == pytest.approx(rec["refined"][d]["gamma_c"] - rec["ramp"][d]["gamma_c"])
    assert data["n_legs_agree"] <= data["n_legs_compared"] <= 2
    assert (tmp_path / "paths.png").stat().st_size > 0
    # the analysis again, from the tables alone
    again = paths.analyse(tmp_path, plan)
    assert json.dumps(again["points"]) == json.dumps(res["points"])
