"""`make figures`: the seed's figures regenerated from simulation into docs/figures/.

The fast test checks the committed figures (what the README shows) exist and are real pictures;
the slow one regenerates them all from simulation into a temporary folder (about 70 s here)."""
from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import pytest

from service.plots.figures import DEFAULT_OUT, FIGURES, make_figures


def _check_image(path: Path) -> None:
    assert path.is_file(), f"{path} is missing: run `make figures`"
    assert path.stat().st_size > 20_000, f"{path} is only {path.stat().st_size} bytes"
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 600, img.shape
    grey = img[..., :3].mean(-1)
    assert grey.std() > 0.05, f"{path} is (nearly) blank"
    # more than a few distinct colours: data were drawn, not just axes
    assert len({tuple(px) for px in (img[::7, ::7, :3] * 32).astype(int).reshape(-1, 3)}) > 20


@pytest.mark.parametrize("name", list(FIGURES))
def test_committed_figure_is_a_nontrivial_image(name):
    _check_image(DEFAULT_OUT / f"{name}.png")


def test_committed_summary_lists_every_condition():
    import json

    from service.plots.figures import SETUP_A, SETUP_B

    summary = json.loads((DEFAULT_OUT / "figures.json").read_text())
    for name, setup in (("setup_a_looseness", SETUP_A), ("setup_b_preload", SETUP_B)):
        for cond in setup:
            row = summary[name][cond.label]
            assert row["rig"] == cond.rig
            assert row["x"]["n"] > 10 and row["y"]["n"] > 10
            assert 1.0 < row["x"]["f_median_hz"] < 256.0 and 0 < row["x"]["zeta_median"] < 1


def test_unknown_figure_name_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown figure"):
        make_figures(tmp_path, ["fig99"])


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_make_figures_regenerates_every_figure(tmp_path):
    paths = make_figures(tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"{n}.png" for n in FIGURES)
    for p in paths:
        _check_image(p)


def test_plot_figures_command_refuses_an_unknown_name_and_names_the_known(tmp_path):
    from typer.testing import CliRunner

    from polewatch.cli import app

    r = CliRunner().invoke(app, ["plot", "figures", "--out", str(tmp_path), "--only", "fig99"])
    assert r.exit_code == 2
    assert "unknown figure" in r.output and all(n in r.output for n in FIGURES)
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_plot_figures_command_writes_the_named_figure(tmp_path):
    from typer.testing import CliRunner

    from polewatch.cli import app

    r = CliRunner().invoke(app, ["plot", "figures", "--out", str(tmp_path), "--only", "startup_waterfall"])
    assert r.exit_code == 0, r.output
    assert r.output.split() == [str(tmp_path / "startup_waterfall.png")]
    _check_image(tmp_path / "startup_waterfall.png")
