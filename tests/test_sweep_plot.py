"""``selfprop plot SWEEP`` and ``selfprop.plot``: the figure of a sweep holds every step's
E, |M| and order at its continuation value, per chain and leg, with error bars and the
vortex steps filled."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image
from test_status import BASE  # the tiny sweep scene of the status tests

import selfprop
from selfprop import cli
from selfprop.errors import SceneError
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.sweep import run_sweep, summary_table


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("plot") / "sw"
    spec = {"name": "pl", "base": json.loads(json.dumps(BASE)), "grid": {"drive.a": [1.0, 2.0]},
            "continuation": {"key": "contact.gamma", "values": [1.0, 3.0]}}
    run_sweep(sweep_from_dict(spec), root, workers=1, progress=False)
    return root


def _lines(ax: object) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
            for line in ax.get_lines()]  # type: ignore[attr-defined]


def test_the_figure_holds_every_step(swept: Path) -> None:
    fig = selfprop.plot(swept)
    assert isinstance(fig, Figure)
    table = summary_table(swept)
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["$E$", "$|M|$", r"order $\Phi$"]
    assert axes[-1].get_xlabel() == "contact.gamma"  # the continuation key, from sweep.json
    for ax, col in zip(axes, ("E", "abs_M", "order"), strict=True):
        drawn = {(float(x), float(y)) for xs, ys in _lines(ax) for x, y in zip(xs, ys, strict=True)}
        assert {(float(v), float(y)) for v, y in zip(table["value"], table[col], strict=True)} <= drawn
        # one error bar per step: each errorbar call draws its bars as one LineCollection
        bars = sum(len(c.get_segments()) for c in ax.collections)
        assert bars == table[f"{col}_err"].notna().sum()
    # one legend entry per chain and leg: 2 chains x (up, down)
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert labels == ["a = 1 (up)", "a = 1 (down)", "a = 2 (up)", "a = 2 (down)"]


def test_vortex_steps_are_filled(swept: Path, tmp_path: Path) -> None:
    from selfprop.analysis.figures import sweep_plot

    table = summary_table(swept).copy()
    table["phase"] = ["vortex" if i % 2 else "disordered" for i in range(len(table))]
    fig = sweep_plot(table)
    ax = fig.axes[0]
    filled = {(float(x), float(y)) for line in ax.get_lines() if line.get_marker() == "o"
              and line.get_markerfacecolor() != "white" for x, y in zip(line.get_xdata(), line.get_ydata(),
                                                                         strict=True)}
    vortex = table[table["phase"] == "vortex"]
    assert filled == {(float(v), float(e)) for v, e in zip(vortex["value"], vortex["E"], strict=True)}


def test_selfprop_plot_writes_the_file_and_refuses_what_it_should(swept: Path, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fig.png"
    assert cli.main(["plot", str(swept), "-o", str(out)]) == 0
    with Image.open(out) as im:
        assert im.size[0] > 600
    capsys.readouterr()
    assert cli.main(["plot", str(swept), "-o", str(out)]) == 2
    assert capsys.readouterr().err == (f"selfprop: error: -o = '{out}': exists; choose another name, or pass "
                                       "--force to replace it\n")
    assert cli.main(["plot", str(swept), "-o", str(out), "--force"]) == 0
    with pytest.raises(SceneError, match=r"^SWEEP = '.*': holds no sweep\.parquet \(no finished sweep\); give"):
        selfprop.plot(tmp_path)
    assert cli.main(["plot", str(swept), "-o", str(tmp_path / "fig.gif")]) == 2
    assert capsys.readouterr().err.endswith("fig.gif': is not a .png, .pdf or .svg file; end the name with .png, "
                                            ".pdf or .svg\n")
    assert not (tmp_path / "fig.gif").exists()
