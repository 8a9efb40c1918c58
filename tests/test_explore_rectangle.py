"""workflows/studies/explore_rectangle.py: the scenes it runs and the times it reads off a run's series."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from selfprop.errors import SceneError
from selfprop.workflows.studies.explore_rectangle import (
    merge_times,
    run_exploration,
    scene_for,
    seed_mean,
    since_last_failure,
    survival,
    window_mean,
)


def test_scene_is_the_common_scene_from_two_vortices() -> None:
    s = scene_for(3, 2, 60.0)
    assert (s.box.lx, s.box.ly, s.N) == (45.0, 15.0, 387)
    assert s.disks.init_velocity == "two_vortices" and s.disks.seed == 2
    assert (s.contact.gn, s.drive.a) == (11.0, 5.0)
    assert s.run.t_equil + s.run.t_measure == pytest.approx(60.0)


def test_since_last_failure() -> None:
    t = np.arange(6.0)
    assert since_last_failure(t, np.array([0, 0, 1, 0, 1, 1], bool)) == 4.0
    assert since_last_failure(t, np.ones(6, bool)) == 0.0
    assert since_last_failure(t, np.array([1, 1, 1, 1, 1, 0], bool)) is None


def _frames(counts: list[int], dt: float = 0.2) -> pd.DataFrame:
    return pd.DataFrame({"time": np.arange(len(counts)) * dt, "n_vortices": counts,
                         "order": np.zeros(len(counts))})


def test_merge_time_ignores_isolated_frames() -> None:
    # two vortices to t = 2, then one; a frame that splits the one vortex into two foci at
    # t = 4 and one that misses it at t = 7 do not restart the count
    counts = [2] * 10 + [1] * 10 + [2] + [1] * 14 + [0] + [1] * 15
    order = np.r_[np.zeros(50), np.linspace(0.0, -0.7, 100), np.full(100, -0.7)]
    thermo = pd.DataFrame({"time": np.arange(250) * 0.04, "order": order})
    t_count, t_order = merge_times(_frames(counts), thermo)
    assert t_count == pytest.approx(2.0)
    # |order| passes the phase rule's threshold 0.25 at sample 50 + 0.25 / 0.7 * 99 = 85.4
    assert t_order == pytest.approx(86 * 0.04)


def test_a_run_that_ends_with_two_vortices_has_no_merge_time() -> None:
    thermo = pd.DataFrame({"time": np.arange(100) * 0.1, "order": np.zeros(100)})
    assert merge_times(_frames([2] * 50), thermo) == (None, None)


def test_seed_mean_counts_what_was_not_reached() -> None:
    m = seed_mean([10.0, 12.0, None])
    assert m["mean"] == 11.0 and m["sem"] == pytest.approx(1.0) and (m["n"], m["censored"]) == (2, 1)
    assert seed_mean([None, None])["mean"] is None


def test_survival_of_a_censored_exponential_sample() -> None:
    """Exponential lifetimes of mean 40, censored at 60: the censored MLE finds the mean
    within its error where the mean of the merged runs alone reads low; Kaplan-Meier's
    median is that of the law (40 ln 2); the Weibull shape is 1 and the exponential kept."""
    rng = np.random.default_rng(3)
    t = rng.exponential(40.0, 4000)
    times = [float(x) if x < 60.0 else None for x in t]
    sv = survival(times, 60.0)
    assert sv["censored"] == sum(x is None for x in times) > 800
    assert abs(sv["mean_life"] - 40.0) < 2 * sv["mean_life_err"] and sv["mean_life_err"] == pytest.approx(
        sv["mean_life"] / math.sqrt(sv["merges"]))
    assert np.mean([x for x in times if x is not None]) < 30.0
    assert sv["median"] == pytest.approx(40.0 * math.log(2), rel=0.06)
    assert sv["weibull_shape"] == pytest.approx(1.0, abs=0.08) and sv["exponential"] is True
    # the curve: S drops by 1/n at each merge and ends at the censored share
    assert sv["km"][0]["S"] == pytest.approx(1 - 1 / 4000) and sv["km"][-1]["S"] == pytest.approx(sv["censored"] / 4000)


def test_survival_refuses_the_exponential_for_an_ageing_lifetime() -> None:
    # a merge that needs time to prepare: Weibull k = 3, nothing censored
    rng = np.random.default_rng(4)
    times = list(30.0 * rng.weibull(3.0, 60))
    sv = survival(times, 1e3)
    assert sv["weibull_shape"] == pytest.approx(3.0, rel=0.35) and sv["exponential"] is False
    assert sv["lr_p_exponential"] < 1e-3 and sv["censored"] == 0
    # no merge at all: no mean life, every run censored
    none = survival([None, None, None], 150.0)
    assert none["mean_life"] is None and none["censored"] == 3 and none["median"] is None


def test_window_mean_uses_the_steady_windows_and_says_what_it_left_out() -> None:
    def w(en: float, failed: list[str]) -> dict[str, object]:
        return {"En": en, "steady": not failed, "failed": failed}

    m = window_mean([w(40.0, []), w(44.0, []), w(90.0, ["drift:E"]), None])
    assert (m["mean"], m["n"], m["censored"], m["steady_only"]) == (42.0, 2, 1, True)
    assert m["excluded"] == "1 of 3 windows not steady (drift:E 1)"
    # none steady: every window, marked
    m = window_mean([w(40.0, ["sampling:E"]), w(50.0, ["drift:E"])])
    assert (m["mean"], m["steady_only"], m["excluded"]) == (45.0, False, "")


@pytest.mark.parametrize(("kwargs", "named"), [
    ({"aspects": [0.0]}, "aspects = 0.0"),
    ({"t_end": math.nan}, "t_end = nan"),
    ({"seeds": [0]}, "disks.seed = 0"),
])
def test_bad_input_is_refused_before_any_run(kwargs: dict[str, Any], named: str, tmp_path: Path) -> None:
    with pytest.raises(SceneError) as exc:
        run_exploration(tmp_path / "out", **kwargs)
    assert str(exc.value).startswith(named) and "\n" not in str(exc.value)
    assert not (tmp_path / "out").exists()


def test_the_vortex_count_figure_is_written(tmp_path: Path) -> None:
    """The figure of the counts and the order over time, from synthetic frames (it once
    imported a saving helper that had been renamed, and only a real run reached it)."""
    from selfprop.workflows.studies.explore_rectangle import _frames_figure

    frames = _frames([2, 2, 2, 1, 1, 1, 1, 1])
    thermo = pd.DataFrame({"time": frames["time"], "order": np.linspace(0.0, 0.7, len(frames))})
    files = _frames_figure({1.0: [(frames, thermo, 1)], 2.0: [(frames, thermo, 2)]}, tmp_path / "counts")
    assert sorted(p.suffix for p in files) == [".pdf", ".png"]
    assert all(p.stat().st_size > 1000 for p in files)
