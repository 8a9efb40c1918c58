"""The accuracy-cost study: its pieces on hand-built data, and `selfprop accuracy --quick`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop import mapping
from selfprop.cli import main
from selfprop.initial import make_state
from selfprop.scene import tc_undamped
from selfprop.workflows.studies.accuracy import dt_rule, run_study
from selfprop.workflows.studies.accuracy_config import FULL, QUICK, StatePoint
from selfprop.workflows.studies.collisions import collision_scene
from selfprop.workflows.studies.steady_states import balance_residual, bias_bound, compare_to_reference, paired_bias
from selfprop.workflows.studies.stiffness import QUICK_STIFFNESS, hard_disk_fit, run_stiffness


# ------------------------------------------------------------ hand-built cases
def test_collision_scene_geometry() -> None:
    """Phases spread uniformly over one step; contacts start exactly at t0; nothing touches."""
    scene, collisions = collision_scene("verlet", 20, 5.0, FULL)
    dt = tc_undamped(FULL.Y) / 20
    pos = make_state(scene).positions
    R = FULL.R
    pairs = [c for c in collisions if c.kind == "pair"]
    walls = [c for c in collisions if c.kind == "wall"]
    assert len(pairs) == len(walls) == FULL.n_phases
    phases = np.array(sorted(c.phase for c in pairs))
    assert np.allclose(phases, (np.arange(FULL.n_phases) + 0.5) / FULL.n_phases)
    for c in pairs:
        i, j = c.ids[0] - 1, c.ids[1] - 1
        gap = pos[j, 0] - pos[i, 0] - 2 * R
        # closing speed 2; positions near x = 13 carry 2e-15 of roundoff
        assert math.isclose(gap / 2.0, c.t0, rel_tol=0, abs_tol=1e-13)
        assert math.isclose(c.t0 / dt, 2 + c.phase, rel_tol=1e-12)
    for c in walls:
        assert math.isclose(pos[c.ids[0] - 1, 0] - R, c.t0, rel_tol=0, abs_tol=1e-13)  # speed 1 to x = 0


def _states(values: dict[tuple[str, int], tuple[float, float]]) -> pd.DataFrame:
    return pd.DataFrame([
        {"state": "gas", "integrator": integ, "k": k, "E": e, "E_sig": s, "abs_M": 1.0, "abs_M_sig": 0.1}
        for (integ, k), (e, s) in values.items()
    ])


def test_reference_is_the_inverse_variance_mean_of_the_finest_runs() -> None:
    states = _states({("verlet", 200): (100.0, 1.0), ("gear3", 200): (103.0, 2.0), ("verlet", 5): (110.0, 1.0)})
    out = compare_to_reference(states)
    ref = (100.0 / 1 + 103.0 / 4) / (1 + 1 / 4)
    ref_sig = 1 / math.sqrt(1 + 1 / 4)
    row = out[out["k"] == 5].iloc[0]
    assert math.isclose(row["E_ref"], ref)
    assert math.isclose(row["E_err"], 110.0 / ref - 1)
    assert math.isclose(row["E_err_sig"], math.hypot(1.0, ref_sig) / ref)


def _paired_values(rng: np.random.Generator, n_seeds: int, biases: dict[int, float], common: float,
                   own: float) -> pd.DataFrame:
    """Window averages of paired runs: each seed's level (sd ``common``, shared by all its
    variants, as runs from one restart share it) times 1 + the variant's bias, plus noise
    of sd ``own`` that the variants do not share."""
    rows = []
    for seed in range(n_seeds):
        level = 100.0 * (1.0 + common * rng.standard_normal())
        for k, b in biases.items():
            rows.append({"state": "gas", "integrator": "verlet", "seed": seed, "variant": k,
                         "E": level * (1.0 + b) * (1.0 + own * rng.standard_normal()),
                         "steady": True, "failed": []})
    return pd.DataFrame(rows)


def test_paired_bias_recovers_a_known_bias_far_below_the_common_noise() -> None:
    """A 0.5 % bias under 5 % seed-to-seed noise: unpaired, 16 seeds resolve it to about
    1.8 %; paired, the shared part cancels and the error is the 0.2 % unshared noise / 4."""
    biases = {20: 0.005, 50: 0.001, 200: 0.0}
    rng = np.random.default_rng(2)
    pulls = []
    for _ in range(200):
        out = paired_bias(_paired_values(rng, 16, biases, 0.05, 0.002), ["state", "integrator"], "variant", ["E"])
        out = out.set_index("variant")
        for k in (20, 50):
            pulls.append((out.loc[k, "E_bias"] - biases[k]) / out.loc[k, "E_bias_sig"])
        assert out.loc[200, "E_bias"] == 0.0 and out.loc[200, "E_bias_sig"] == 0.0
    row = out.loc[20]
    assert row["ref"] == 200 and row["n_seeds"] == 16 and bool(row["steady"]) and row["failed"] == ""
    # the error it states: 0.002 * sqrt(2) / sqrt(16) (both runs carry their own noise)
    assert row["E_bias_sig"] == pytest.approx(0.002 * math.sqrt(2) / 4, rel=0.4)
    assert row["E_unpaired_sig"] > 10 * row["E_bias_sig"]
    # recovered within the error it states: pulls of mean 0 and sd 1 (a t-distribution of 15 dof: sd 1.07)
    assert abs(np.mean(pulls)) < 0.15
    assert 0.9 < np.std(pulls) < 1.25


def test_paired_bias_reference_and_verdicts() -> None:
    values = pd.DataFrame([
        {"state": "gas", "integrator": "verlet", "seed": s, "variant": y, "E": e, "steady": ok, "failed": tags}
        for s, y, e, ok, tags in [(1, 1e4, 110.0, True, []), (1, 1e5, 100.0, False, ["sampling:E"]),
                                  (1, 1e6, 90.0, True, []), (2, 1e4, 121.0, True, []),
                                  (2, 1e5, 110.0, True, []), (2, 1e6, 100.0, True, [])]
    ])
    out = paired_bias(values, ["state", "integrator"], "variant", ["E"], ref=1e5).set_index("variant")
    assert out.loc[1e4, "E_bias"] == pytest.approx(0.1)  # 10 % above the reference in both seeds
    assert out.loc[1e4, "E_bias_sig"] == pytest.approx(0.0, abs=1e-15)
    assert out.loc[1e6, "E_bias"] == pytest.approx(np.mean([-0.1, 100 / 110 - 1]))
    assert not out.loc[1e4, "steady"] and "sampling:E 1" in out.loc[1e4, "failed"]
    assert bias_bound(0.0012, 0.0005, 0.003) == "+0.12 ± 0.05"
    assert bias_bound(0.001, 0.004, 0.003) == "< 0.9 (2σ)"
    assert bias_bound(0.05, 0.01, 0.003) == "+5 ± 1"  # resolved, though above the target


def test_hard_disk_fit_recovers_the_limit_and_the_order_in_the_contact_time() -> None:
    """E(Y) = E_hard (1 + 0.4 (1e4/Y)^(q/2)), paired against Y = 1e6: the fit finds q, the
    hard-disk limit and how far Y = 1e5 is from it."""
    Ys = [1e4, 3e4, 1e5, 3e5, 1e6]
    for q in (1.0, 1.4):
        E = {Y: 1.0 + 0.4 * (1e4 / Y) ** (q / 2) for Y in Ys}
        bias = pd.DataFrame([{"state": "gas", "ref": 1e6, "variant": Y, "E_bias": E[Y] / E[1e6] - 1,
                              "E_bias_sig": 0.0 if Y == 1e6 else 1e-3} for Y in Ys])
        fit = hard_disk_fit(bias, quantities=("E",), at=1e5).iloc[0]
        assert fit["q"] == pytest.approx(q)
        assert fit["b0"] == pytest.approx(1.0 / E[1e6] - 1, abs=1e-9)
        assert fit["at_vs_hard"] == pytest.approx(0.4 * 0.1 ** (q / 2), abs=1e-9)
        assert fit["chi2_dof"] == pytest.approx(0.0, abs=1e-12) and fit["n_Y"] == 5
        assert fit["b0_lo"] <= fit["b0"] <= fit["b0_hi"]
        assert 0 < fit["at_vs_hard_sig"] < 5e-3


@pytest.mark.parametrize("Y_new", [1.0e4, 3.0e4, 1.0e6, 1.0e8])
@pytest.mark.parametrize("gamma", [0.1, 2.0, 10.0, 400.0])
def test_gamma_at_fixed_restitution_keeps_e_of_pairs_and_walls(gamma: float, Y_new: float) -> None:
    Y = 1.0e5
    g = mapping.gamma_at_fixed_restitution(gamma, Y, Y_new)
    assert mapping.restitution_pair(Y_new, g) == pytest.approx(mapping.restitution_pair(Y, gamma), rel=1e-12, abs=0)
    assert mapping.restitution_wall(Y_new, g) == pytest.approx(mapping.restitution_wall(Y, gamma), rel=1e-12, abs=0)
    # and the contact times shrink as 1/sqrt(Y): the time step follows them
    scale = math.sqrt(Y / Y_new)
    assert mapping.contact_time_pair(Y_new, g) == pytest.approx(scale * mapping.contact_time_pair(Y, gamma), rel=1e-12)
    assert mapping.contact_time_wall(Y_new, g) == pytest.approx(scale * mapping.contact_time_wall(Y, gamma), rel=1e-12)


def _row(integ: str, k: int, *, e: float = 0.0, tc: float = 0.0, E: float = 0.0, E_sig: float = 0.0,
         bal: float = 0.0) -> dict[str, float | str]:
    return {"integrator": integ, "k": k, "dt": 1.0 / k, "bias_err_e": e, "bias_err_tc": tc,
            "gas_E_err": E, "gas_E_err_sig": E_sig, "gas_balance": bal,
            "gas_abs_M_err": 0.5, "gas_abs_M_err_sig": 0.01, "cost_per_disk_time": k * 1e-6}


def test_dt_rule_takes_the_cheapest_k_that_passes_as_all_finer_ones_do() -> None:
    gas = [StatePoint("gas", 15, 0.45, 5, 2)]  # disordered: its <|M|> (50 % off here) is not gated
    table = pd.DataFrame([
        _row("verlet", 200), _row("verlet", 50, tc=0.005),
        # a 2 % deviation with a 1 % sigma is not significantly above 1 %
        _row("verlet", 20, E=0.02, E_sig=0.01),
        _row("verlet", 10, tc=0.02),  # fails: deterministic error above 1 %
        _row("verlet", 5),  # passes again, but a coarser k after a failure is never chosen
        _row("gear3", 200), _row("gear3", 50, bal=0.011),
    ])
    rule = dt_rule(table, gas, 0.01)
    assert rule["verlet"]["k"] == 20 and rule["verlet"]["coarser_fails"] == ["collision t_c"]
    assert rule["gear3"]["k"] == 200 and rule["gear3"]["coarser_fails"] == ["gas balance"]
    table.loc[table["k"] == 20, "gas_E_err"] = 0.031  # now 3.1 % - 2 sigma > 1 %
    assert dt_rule(table, gas, 0.01)["verlet"]["k"] == 50


def test_balance_residual_of_an_exact_and_a_leaky_bookkeeping() -> None:
    t = np.linspace(0.0, 10.0, 101)
    p_in, p_out = 3.0, 1.0
    exact = pd.DataFrame({"time": t, "P_in_avg": p_in, "P_diss_avg": p_out, "E": 5.0 + (p_in - p_out) * t})
    res, sig = balance_residual(exact)
    assert abs(res) < 1e-12 and sig < 1e-12
    # 1 % of the injected energy missing from E
    leaky = exact.assign(E=5.0 + (p_in - p_out - 0.01 * p_in) * t)
    res, _ = balance_residual(leaky)
    assert math.isclose(res, 0.01, rel_tol=1e-9)


# ---------------------------------------------------------------- the study
@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("accuracy")
    assert main(["accuracy", "--quick", "-o", str(out)]) == 0
    return out


@pytest.mark.slow
def test_quick_study_writes_table_plot_and_rule(quick: Path) -> None:
    table = pd.read_csv(quick / "accuracy.csv")
    assert sorted(table["integrator"].unique()) == ["gear3", "verlet"]
    assert sorted(table["k"].unique()) == list(QUICK.k_values)
    for col in ("bias_err_e", "bias_err_tc", "gas_E_err", "gas_E_err_sig", "vortex_abs_M_err",
                "gas_balance", "vortex_balance_sig", "cost_per_time", "cost_per_disk_time"):
        assert table[col].notna().all(), col
    md = (quick / "accuracy.md").read_text()
    assert md.count("\n| verlet |") == md.count("\n| gear3 |") == len(QUICK.k_values)
    assert "cheapest" in md or "no dt of the study" in md
    png = (quick / "accuracy.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert (quick / "collisions.csv").exists() and (quick / "states.csv").exists()
    assert (quick / "accuracy.json").exists()


@pytest.mark.slow
def test_quick_study_numbers_behave(quick: Path) -> None:
    """What must hold even in short runs: collision errors shrink with dt (t_c at first order
    for Verlet, third for gear3), cost grows in proportion to k, overlaps stay small."""
    table = pd.read_csv(quick / "accuracy.csv").set_index(["integrator", "k"])
    ks = list(QUICK.k_values)
    for integ, order in (("verlet", 1.0), ("gear3", 3.0)):
        tc = [table.loc[(integ, k), "bias_err_tc"] for k in ks]
        for a, b, ka, kb in zip(tc, tc[1:], ks, ks[1:], strict=False):
            assert math.log(a / b) / math.log(kb / ka) > 0.8 * order
    for integ in ("verlet", "gear3"):
        cost = [table.loc[(integ, k), "cost_per_time"] for k in ks]
        # 20x more steps per time unit from k = 5 to 100, each of about the same CPU cost
        # (neighbour rebuilds, paid per time unit, make the coarse steps a little dearer)
        assert 0.5 < (cost[-1] / cost[0]) / (ks[-1] / ks[0]) < 1.5, cost
    assert ((table["cost_per_time_lo"] <= table["cost_per_time"])
            & (table["cost_per_time"] <= table["cost_per_time_hi"])).all()
    assert (table["gas_max_overlap"] < 0.5).all()


@pytest.mark.slow
def test_study_reuses_finished_runs(quick: Path) -> None:
    before = pd.read_csv(quick / "states.csv")
    written = {p: p.stat().st_mtime_ns for p in (quick / "states").rglob("*") if p.is_file()}
    result = run_study(quick, QUICK)
    # the steady-state runs (most of the cost) are reused: not one of their files is written again
    assert written and {p: p.stat().st_mtime_ns for p in (quick / "states").rglob("*") if p.is_file()} == written
    after = result.states.sort_values(["state", "integrator", "k"]).reset_index(drop=True)
    before = before.sort_values(["state", "integrator", "k"]).reset_index(drop=True)
    assert np.allclose(after["E"], before["E"]) and np.allclose(after["loop_s"], before["loop_s"])
    # and so are the timings of the cost axis
    assert np.allclose(after["cost_per_time"], before["cost_per_time"])


def test_accuracy_cli_refuses_bad_jobs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["accuracy", "--jobs", "0", "-o", str(tmp_path)]) == 2
    assert "--jobs" in capsys.readouterr().err


@pytest.mark.slow
def test_quick_stiffness_study_keeps_e_and_writes_its_tables(tmp_path: Path) -> None:
    files = run_stiffness(tmp_path, QUICK, QUICK_STIFFNESS)
    bias = pd.read_csv(files["stiffness"])
    assert sorted(bias["variant"].unique()) == sorted(QUICK_STIFFNESS.Y_values)
    runs = pd.read_csv(files["runs"])
    # dt = t_c(Y)/k: the steps per time unit grow as sqrt(Y)
    steps = runs.groupby("variant")["steps_per_time"].first()
    assert steps[1e5] / steps[1e4] == pytest.approx(math.sqrt(10), rel=1e-9)
    trans = pd.read_csv(files["transition"])
    for _, grp in trans.groupby("gamma_ref"):
        assert grp["e_pair"].max() - grp["e_pair"].min() < 1e-12  # one restitution at every Y
    assert "Hard-disk limit" in files["md"].read_text()
