"""Smoke tests of the benchmarks (workflows/bench/): each runs at tiny sizes and
returns well-formed figures; their decks are template variants locked by golden files
(tests/golden/bench_*.lmp; regenerate with SELFPROP_REGEN_GOLDEN=1 as in test_deck.py).
Nothing here asserts a speed."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import pytest

from selfprop.cli import main
from selfprop.deck import render_deck
from selfprop.scene import DEFAULT_DENSITY_EVERY
from selfprop.timing import Timing, paired_ratio, paired_ratios, spread
from selfprop.workflows.bench import common, drivers, mpi, report, rsa, scaling, sweep, tuning
from selfprop.workflows.bench.alternate import alternating_deck

GOLDEN = Path(__file__).resolve().parent / "golden"

def finite_positive(x: Any) -> bool:
    return isinstance(x, float | int) and math.isfinite(x) and x > 0


def positive_or_nan(x: Any) -> bool:
    """CPU-time figures are NaN where LAMMPS's CPU clock cannot resolve a tiny loop."""
    return isinstance(x, float) and (math.isnan(x) or x > 0)


def test_kernel_deck_numbers_each_copy_of_the_drive() -> None:
    scene = common.bench_scene(50, driver="addforce")
    text = drivers.kernel_deck(scene, 10, copies=3)
    assert "fix             drive3 all addforce v_drive3_fx v_drive3_fy 0.0" in text
    assert "v_drive1_on" in text and "P_in" not in text
    assert "drive" not in drivers.kernel_deck(common.bench_scene(50, a=0.0), 10, copies=3).split("\n", 1)[1]


#: the benchmarks' template variants, each rendered for a 50-disk scene
GOLDEN_VARIANTS = {
    "bench_kernel_selfprop_x2": lambda: drivers.kernel_deck(common.bench_scene(50), 10, copies=2, tag="se"),
    "bench_kernel_addforce": lambda: drivers.kernel_deck(common.bench_scene(50, driver="addforce"), 10),
    "bench_kernel_nodrive": lambda: drivers.kernel_deck(common.bench_scene(50, a=0.0), 10, copies=8),
    "bench_tuning": lambda: common.deck_text(common.bench_scene(50), 10, {
        "skin": 0.1, "binning": "nsq", "every": 5, "sort_every": 0, "guards": False}),
}


@pytest.mark.parametrize("name", sorted(GOLDEN_VARIANTS))
def test_golden_variant(name: str) -> None:
    text = GOLDEN_VARIANTS[name]()
    path = GOLDEN / f"{name}.lmp"
    if os.environ.get("SELFPROP_REGEN_GOLDEN") == "1":
        path.write_text(text)
    assert path.exists(), f"{path} missing: run SELFPROP_REGEN_GOLDEN=1 pytest tests/test_bench.py -k golden"
    assert text == path.read_text(), f"rendered deck differs from {path}; regenerate with SELFPROP_REGEN_GOLDEN=1"


def test_bench_template_without_settings_is_the_production_deck() -> None:
    """The full-deck benchmarks time what a user runs: the production deck, plus one
    closing line that reports the memory."""
    for scene in (common.bench_scene(50), common.bench_scene(50, driver="propel_self", a=0.0)):
        production = render_deck(scene, n_steps=10)
        assert common.deck_text(scene, 10) == production + "\n" + (
            "# rank 0's peak resident set, written to the log (the scaling benchmark's memory per disk)\n"
            "info            memory out log\n")


def test_tuning_settings_reach_only_their_lines() -> None:
    scene = common.bench_scene(50)
    base = common.deck_text(scene, 10).splitlines()
    skin = common.deck_text(scene, 10, {"skin": 0.2}).splitlines()
    assert [(a, b) for a, b in zip(base, skin, strict=True) if a != b] == [
        ("neighbor        0.3 bin", "neighbor        0.2 bin")]
    sort = common.deck_text(scene, 10, {"sort_every": 100})
    assert "atom_modify     sort 100 0.0" in sort.splitlines()
    bare = common.deck_text(scene, 10, {"guards": False})
    assert "guard_" not in bare and "v_max_overlap" in bare and "variable        max_overlap" in bare
    with pytest.raises(ValueError, match="replace the deck's own"):
        render_deck(scene, variables={"skin": 1.0})


def test_variant_decks_run_in_lammps(tmp_path: Path) -> None:
    """Every tuning setting and kernel is a deck LAMMPS accepts (a 50-step run each)."""
    data = common.write_state(common.bench_scene(50), tmp_path / "data.lmp", 2.0)
    texts = {"tuning": GOLDEN_VARIANTS["bench_tuning"](), "sort": common.deck_text(common.bench_scene(50), 50,
                                                                                      {"sort_every": 100}),
             **{f"kernel-{v}": drivers.kernel_deck(drivers._drive_scene(50, v), 50, copies=2, tag=v[:2])
                for v in drivers.DRIVE_VARIANTS if v != "python_callback"}}
    for name, text in texts.items():
        t = common.make_case(tmp_path, name, text, data).run()
        assert (t.steps, t.atoms) == (50 if name != "tuning" else 10, 50), name
        assert (tmp_path / name / "data.lmp").is_symlink()


def test_alternating_deck_switches_only_what_differs() -> None:
    common = "units lj\nread_data data.lmp\nfix integrate all nve\n"
    decks = {
        "base": common + "neighbor 0.3 bin\nfix power all ave/time 10 10 100 v_a\ntimestep 0.1\nrun 100\n",
        "skin": common + "neighbor 0.1 bin\nfix power all ave/time 10 10 100 v_a\ntimestep 0.1\nrun 100\n",
        "bare": common + "neighbor 0.3 bin\nvariable b equal 1\natom_modify sort 0 0.0\ntimestep 0.1\nrun 100\n",
    }
    text, sequence = alternating_deck(decks, 50, 2)
    # the second round starts one deck later and runs backwards
    assert sequence == ["base", "skin", "bare", "base", "bare", "skin"]
    lines = text.splitlines()
    head = lines[: lines.index("run             50")]
    # the base deck's head, then the variable only one deck defines
    assert head == [*common.splitlines(), "neighbor 0.3 bin", "fix power all ave/time 10 10 100 v_a",
                    "timestep 0.1", "variable b equal 1"]
    power, sort_default = "fix power all ave/time 10 10 100 v_a", "atom_modify     sort 1000 0.0"
    assert lines[len(head):] == [
        "run             50",  # base
        "neighbor 0.1 bin", "run             50",  # skin
        "neighbor 0.3 bin", "unfix           power", "atom_modify sort 0 0.0", "run             50",  # bare
        power, sort_default, "run             50",  # base
        "unfix           power", "atom_modify sort 0 0.0", "run             50",  # bare
        "neighbor 0.1 bin", power, sort_default, "run             50",  # skin
    ]
    with pytest.raises(ValueError, match="pair_style"):
        alternating_deck({"a": "pair_style zero 1\nrun 1\n", "b": "pair_style zero 2\nrun 1\n"}, 1, 1)


def test_alternating_deck_sets_the_ghost_cutoff_and_variables_of_each_deck() -> None:
    """The density drive's deck raises the ghost cutoff (given back as LAMMPS's default
    for the others) and the no-drive deck defines P_in otherwise: each is set before
    each run of its deck."""
    common = "units lj\ncomm_modify vel yes\nread_data data.lmp\n"
    decks = {
        "plain": common + "fix drive all selfprop 1\nvariable P_in equal f_drive\nrun 10\n",
        "density": common + "comm_modify cutoff 2.3\nfix drive all selfprop 1 density 0.8 rc 2\n"
                            "variable P_in equal f_drive\nrun 10\n",
        "none": common + "variable P_in equal 0.0\nrun 10\n",
    }
    text, sequence = alternating_deck(decks, 10, 1)
    assert sequence == ["plain", "density", "none"]
    lines = text.splitlines()
    assert lines[lines.index("run             10"):] == [
        "run             10",  # plain
        "fix drive all selfprop 1 density 0.8 rc 2", "comm_modify cutoff 2.3", "run             10",  # density
        "unfix           drive", "comm_modify     cutoff 0.0", "variable P_in equal 0.0", "run             10",  # none
    ]


def test_paired_ratio_is_the_median_of_run_by_run_ratios() -> None:
    def t(loop: float) -> Timing:
        return Timing(loop, 1.0, 10, 10, 1, 1, {}, 1.0, 0, 0)

    a = [t(2.0), t(3.0), t(10.0)]
    b = [t(1.0), t(1.0), t(1.0)]
    assert paired_ratio(a, b) == 3.0
    assert spread(paired_ratios(a, b)) == "2-10"


def test_drivers(tmp_path: Path) -> None:
    res = drivers.bench_drivers(tmp_path, sizes=(50,), v_rms=2.0, repeats=1, disk_steps=2e4,
                              kernel_disk_steps=1e5, kernel_copies=2, slow_divisor=4, alt_rounds=2)
    rows = res["rows"]
    assert {(r["deck"], r["driver"]) for r in rows} == {
        *((d, v) for d in ("full", "kernel") for v in drivers.DRIVE_VARIANTS),
        *(("kernel-alt", v) for v in ("none", "selfprop", "propel_self")),
        *(("full-alt", v) for v in ("none", "selfprop", *drivers.SELFPROP_VARIANTS))}
    alt = {r["driver"]: r for r in rows if r["deck"] == "full-alt"}
    assert alt["selfprop"]["ratio_vs_selfprop"] == 1.0 and alt["selfprop_density_every1"]["density_every"] == 1
    assert alt["selfprop_density"]["density_every"] == DEFAULT_DENSITY_EVERY
    assert alt["selfprop"]["density_every"] is None
    assert all(positive_or_nan(r["ratio_vs_selfprop"]) for r in alt.values())
    for r in rows:
        assert positive_or_nan(r["cpu_ns"]) and finite_positive(r["wall_ns"])
        if r["deck"] == "full-alt":
            continue
        assert positive_or_nan(r["ratio_vs_propel_self"])
        if r["driver"] == "propel_self" and not math.isnan(r["cpu_ns"]):
            assert r["ratio_vs_propel_self"] == 1.0
        if r["driver"] != "none":
            # a difference of two tiny timings: present, but may be NaN when a CPU time
            # could not be read (as cpu_ns above)
            assert isinstance(r["drive_cpu_ns"], float)
    text = report.format_result(res)
    assert "selfprop / propel_self" in text and f"density drive (every {DEFAULT_DENSITY_EVERY}) / plain drive" in text


def test_scaling_and_memory(tmp_path: Path) -> None:
    res = scaling.bench_scaling(tmp_path, sizes=(50, 200), v_rms=2.0, repeats=1, disk_steps=5e3, min_steps=20)
    assert [r["N"] for r in res["rows"]] == [50, 200]
    for r in res["rows"]:
        assert positive_or_nan(r["cpu_ns"]) and finite_positive(r["lammps_mb"]) and finite_positive(r["max_rss_mb"])
    assert finite_positive(res["flatness_wall"]) and math.isfinite(res["marginal_rss_bytes_per_disk"])
    assert "max/min cost per disk-step" in report.format_result(res)


@pytest.mark.mpi
def test_mpi(tmp_path: Path) -> None:
    res = mpi.bench_mpi(tmp_path, sizes=(200,), v_rms=2.0, repeats=1, disk_steps=5e3, min_steps=20)
    assert [r["ranks"] for r in res["rows"]] == [1, 2]
    assert res["rows"][0]["speedup"] == 1.0
    assert all(finite_positive(r["speedup"]) and finite_positive(r["loop_s"]) for r in res["rows"])


def test_sweep_throughput_and_overhead(tmp_path: Path) -> None:
    res = sweep.bench_sweep(tmp_path, repeats=1, n_gamma=2, t_equil=0.02, t_measure=0.05,
                            grid={"drive.a": [1.0, 5.0]}, quick_sweeps=("snapshots",), overhead_n=50,
                            overhead_steps=200, overhead_repeats=1)
    rows = res["rows"]
    assert [r["workers"] for r in rows] == [1, 2]
    assert all(r["runs"] == 6 and finite_positive(r["runs_per_min"]) for r in rows)
    # the quick reproduction's two snapshot runs, one chain each
    sample = res["quick_sample"]["rows"]
    assert [(r["workers"], r["chains"], r["runs"]) for r in sample] == [(1, 2, 2), (2, 2, 2)]
    ov = res["overhead"]
    assert ov["steps"] == 200 and finite_positive(ov["loop_s"])
    assert math.isfinite(ov["overhead_fresh_frac"]) and math.isfinite(ov["overhead_continued_frac"])
    assert set(ov["pieces_s"]) >= {"render_deck", "data_file", "instance_start", "instance_clear", "process_start_lmp",
                                   "post_thermo_csv"}
    # figures, not a timing test: only that they exist (each is a difference of two timings, which a
    # loaded machine can make negative at these tiny sizes)
    assert all(math.isfinite(ov[k]) for k in ("startup_fresh_frac", "startup_continued_frac", "output_frac"))
    assert "per-run overhead" in report.format_result(res)


def test_rsa() -> None:
    res = rsa.bench_rsa(sizes=(300,), repeats=1)
    (row,) = res["rows"]
    assert row["N"] == 300 and row["overlaps"] == 0 and row["C"] == pytest.approx(0.45)
    assert finite_positive(row["time_s"])


def test_tuning(tmp_path: Path) -> None:
    variants = [v for v in tuning.tuning_variants() if v.name in ("as rendered", "skin 0.1 d", "every 5")]
    variants.append(tuning.Variant("thermo", "thermo 20 sample 10", scene={"run.thermo_every": 20}))
    variants.append(tuning.Variant("omp", "omp 1 thread", args=("-sf", "omp", "-pk", "omp", "1")))
    res = tuning.bench_tuning(tmp_path, sizes=(60,), v_rms=2.0, repeats=1, disk_steps=6e3, min_steps=50,
                             segment_disk_steps=6e3, rounds=2, variants=variants)
    rows = res["rows"]
    # settings take turns in one process; the omp run is a process of its own, with its own base
    assert [(r["variant"], r["mode"]) for r in rows] == [
        ("as rendered", "one process"), ("skin 0.1 d", "one process"), ("every 5", "one process"),
        ("thermo 20 sample 10", "one process"), ("as rendered", "processes"), ("omp 1 thread", "processes")]
    assert [r["samples"] for r in rows] == [2, 2, 2, 2, 1, 1]
    assert all(positive_or_nan(r["ratio"]) and r["dangerous_builds"] >= 0 for r in rows)
    assert all(finite_positive(r["wall_ns"]) for r in rows)
    assert "| tuning" not in report.format_result(res) and "skin 0.1 d" in report.format_result(res)


def test_steady_speed(tmp_path: Path) -> None:
    assert finite_positive(common.steady_speed(tmp_path, t_equil=0.02, t_measure=0.05))


def test_cli_runs_one_benchmark_and_refuses_bad_repeats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "rsa", "--quick", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "## rsa" in out and "machine:" in out
    assert (tmp_path / "bench.json").exists() and (tmp_path / "bench.md").exists()
    assert main(["bench", "rsa", "--repeats", "0"]) == 2


def test_cli_refuses_a_directory_that_is_not_empty_without_force(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "notes.txt"
    mine.write_text("mine")
    assert main(["bench", "rsa", "--quick", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(tmp_path) in err and "--force" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert main(["bench", "rsa", "--quick", "-o", str(tmp_path), "--force"]) == 0
    assert mine.read_text() == "mine" and (tmp_path / "bench.json").exists()
