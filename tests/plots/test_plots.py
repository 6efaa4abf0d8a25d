"""Static plots: ellipses come from each pole's own covariance at 3 sigma, spectra have known answers,
the `polewatch plot` commands write real images and fail clearly on bad input."""
from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from typer.testing import CliRunner

from service.ident.poles import fzeta_jacobian, fzeta_to_z
from service.plots.poles import (
    PoleFileError,
    PoleGroup,
    flatten_poles,
    plot_pole_map,
    read_pole_json,
    validate_pole_doc,
)

FS = 512.0


def _pole(f, zeta, cov_fz, harmonic=0):
    z = complex(fzeta_to_z(np.array(f), np.array(zeta), FS))
    gi = np.linalg.inv(fzeta_jacobian(np.array(z), FS))
    cov_fz = np.asarray(cov_fz, float)
    return {"mode": 1, "f_hz": f, "zeta": zeta, "re": z.real, "im": z.imag, "f_sd": float(np.sqrt(cov_fz[0, 0])),
            "zeta_sd": float(np.sqrt(cov_fz[1, 1])), "harmonic": harmonic, "cov_z": (gi @ cov_fz @ gi.T).tolist(),
            "cov_fz": cov_fz.tolist()}


def _doc(rng, n=8, f0=44.0):
    windows = []
    for i in range(n):
        sf, sz, rho = rng.uniform(0.1, 0.6), rng.uniform(0.002, 0.01), rng.uniform(-0.8, 0.8)
        cov = [[sf * sf, rho * sf * sz], [rho * sf * sz, sz * sz]]
        for ch in ("x", "y"):
            windows.append({"t0": i * 2.0, "t1": i * 2.0 + 2, "speed_rpm": 1000.0 + 500 * i, "channel": ch, "quality": [],
                            "poles": [_pole(f0 + rng.normal(0, 0.3), 0.05 + rng.normal(0, 0.003), cov),
                                      _pole(1000.0 / 60 * (1 + i * 0.5), 0.001, np.diag([0.01, 1e-6]), harmonic=1)]})
    return {"fs": FS, "windows": windows}


def _d2(pts, mean, cov):
    d = np.asarray(pts) - np.asarray(mean)
    return np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)


def _ellipse_lines(ax, colour):
    """Closed lines of ``colour`` with more than 10 points: the drawn ellipses, in drawing order."""
    from matplotlib.colors import to_rgba

    return [ln.get_xydata() for ln in ax.get_lines()
            if len(ln.get_xdata()) > 10 and to_rgba(ln.get_color()) == to_rgba(colour)
            and np.allclose(ln.get_xydata()[0], ln.get_xydata()[-1])]


def test_every_ellipse_is_the_poles_own_3_sigma_contour():
    rng = np.random.default_rng(1)
    doc = _doc(rng)
    poles = flatten_poles(doc, channel="x")
    assert len(poles) == 8 and all(p["harmonic"] == 0 for p in poles)  # harmonics left out by default
    fig = plot_pole_map([PoleGroup("x", poles, "#1f77b4")], sigma=3.0)
    az, af = fig.axes[:2]
    for ax, mean_of, cov_key in ((az, lambda p: (p["re"], p["im"]), "cov_z"), (af, lambda p: (p["f_hz"], p["zeta"]), "cov_fz")):
        lines = _ellipse_lines(ax, "#1f77b4")
        assert len(lines) == len(poles)
        for pts, p in zip(lines, poles):
            np.testing.assert_allclose(_d2(pts, mean_of(p), np.asarray(p[cov_key])), 9.0, rtol=1e-9)
    # different covariances give different ellipses: no fixed size
    areas = [abs(np.trapezoid(pts[:, 1], pts[:, 0])) for pts in _ellipse_lines(af, "#1f77b4")]
    assert max(areas) / min(areas) > 2


def test_drawn_3_sigma_ellipse_holds_98_89_percent_monte_carlo():
    rng = np.random.default_rng(7)
    cov = np.array([[0.09, 0.0012], [0.0012, 4e-5]])
    p = _pole(43.0, 0.05, cov)
    fig = plot_pole_map([PoleGroup("a", [p], "#d62728")])
    (pts,) = _ellipse_lines(fig.axes[1], "#d62728")
    n = 200_000
    samples = rng.multivariate_normal([p["f_hz"], p["zeta"]], cov, n)
    # scale both axes alike to keep the polygon test well conditioned
    scale = np.array([1.0, np.sqrt(cov[0, 0] / cov[1, 1])])
    inside = MplPath(pts * scale).contains_points(samples * scale).mean()
    expect = 1 - np.exp(-4.5)  # chi2_2 CDF at 9 = 0.98889
    se = np.sqrt(expect * (1 - expect) / n)
    # the 73-vertex polygon is inscribed: it loses a little area (about 0.1 % of the mass)
    assert expect - 4 * se - 0.002 < inside < expect + 4 * se


def test_bad_pole_documents_are_refused_with_the_reason(tmp_path):
    with pytest.raises(PoleFileError, match="'fs'"):
        validate_pole_doc({"windows": []})
    with pytest.raises(PoleFileError, match="lacks cov_fz"):
        pole = {"f_hz": 1, "zeta": 0.1, "re": 0, "im": 0, "cov_z": [[1, 0], [0, 1]]}
        validate_pole_doc({"fs": 512, "windows": [{"poles": [pole]}]})
    bad = _pole(40, 0.05, np.eye(2) * 1e-3)
    bad["cov_z"] = [1, 2, 3]
    with pytest.raises(PoleFileError, match="2x2"):
        validate_pole_doc({"fs": 512, "windows": [{"poles": [bad]}]})
    (tmp_path / "p.json").write_text("{not json")
    with pytest.raises(PoleFileError, match="not JSON"):
        read_pole_json(tmp_path / "p.json")
    with pytest.raises(ValueError, match="no poles"):
        plot_pole_map([PoleGroup("empty", [])])


def _png_is_nontrivial(path, min_side=300):
    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) >= min_side
    grey = img[..., :3].mean(-1)
    assert grey.std() > 0.02  # not a blank canvas
    assert (grey < 0.5).mean() > 0.002  # something dark (lines, points, text) is drawn
    return img


def test_cli_plot_poles_writes_a_picture(tmp_path):
    from polewatch.cli import app

    rng = np.random.default_rng(3)
    (tmp_path / "ref.json").write_text(json.dumps(_doc(rng)))
    (tmp_path / "loose.json").write_text(json.dumps(_doc(rng, f0=38.0)))
    out = tmp_path / "fig.png"
    r = CliRunner().invoke(app, ["plot", "poles", "--input", str(tmp_path / "ref.json"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    _png_is_nontrivial(out)
    out2 = tmp_path / "cmp.svg"
    r = CliRunner().invoke(app, ["plot", "poles", "-i", str(tmp_path / "ref.json"), "-i", str(tmp_path / "loose.json"),
                                 "--label", "reference", "--label", "looseness", "-o", str(out2)])
    assert r.exit_code == 0, r.output
    assert "looseness (n=16)" in out2.read_text()
    r = CliRunner().invoke(app, ["plot", "poles", "--input", str(tmp_path / "missing.json"), "--out", str(out)])
    assert r.exit_code == 2 and "does not exist" in r.output


def test_cli_plot_campbell_and_waterfall(tmp_path):
    from edge.sources.replay import write_table
    from polewatch.cli import app

    rng = np.random.default_rng(4)
    (tmp_path / "p.json").write_text(json.dumps(_doc(rng)))
    r = CliRunner().invoke(app, ["plot", "campbell", "--input", str(tmp_path / "p.json"), "--out", str(tmp_path / "c.png")])
    assert r.exit_code == 0, r.output
    _png_is_nontrivial(tmp_path / "c.png")

    fs, n = 512.0, 512 * 40
    t = np.arange(n) / fs
    rpm = 600 + 6000 * t / t[-1]
    phi = 2 * np.pi * np.cumsum(rpm / 60) / fs
    x = 1e-5 * np.cos(phi) + 1e-7 * rng.standard_normal(n)
    y = 1e-5 * np.sin(phi) + 1e-7 * rng.standard_normal(n)
    write_table(tmp_path / "run.npz", {"t": t, "x": x, "y": y, "speed_rpm": rpm}, fs)
    run = str(tmp_path / "run.npz")
    r = CliRunner().invoke(app, ["plot", "waterfall", "-i", run, "-o", str(tmp_path / "w.png"), "--complex"])
    assert r.exit_code == 0, r.output
    _png_is_nontrivial(tmp_path / "w.png")
    r = CliRunner().invoke(app, ["plot", "orbit", "-i", str(tmp_path / "run.npz"), "-o", str(tmp_path / "o.png"), "--start", "5"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["plot", "waterfall", "-i", run, "-o", str(tmp_path / "w.png"), "--x", "nope"])
    assert r.exit_code == 2 and "no column 'nope'" in r.output


def test_class_regions_are_drawn_at_3_sigma_of_the_class_covariance(tmp_path):
    from polewatch.cli import app
    from schemas.classes import ReferenceClass
    from service.alarms.classes import dump_classes
    from service.plots.poles import ClassRegion

    cov = [[1e-4, 0.0, 0.0], [0.0, 0.09, 0.0012], [0.0, 0.0012, 4e-5]]
    rc = ReferenceClass(name="healthy", features=["zeta@2", "f_hz", "zeta"], mean=[0.1, 44.0, 0.05], cov=cov, n=30)
    region = ClassRegion.from_reference_class(rc.model_dump(), colour="#2ca02c")
    # the (f, zeta) block is picked by feature name: rows/columns 1 and 2
    assert region.mean == [44.0, 0.05]
    np.testing.assert_allclose(region.cov, [[0.09, 0.0012], [0.0012, 4e-5]])
    fig = plot_pole_map([PoleGroup("x", [_pole(44.0, 0.05, np.diag([0.01, 1e-6]))], "#1f77b4")], classes=[region])
    (pts,) = _ellipse_lines(fig.axes[1], "#2ca02c")
    np.testing.assert_allclose(_d2(pts, region.mean, np.asarray(region.cov)), 9.0, rtol=1e-9)
    with pytest.raises(ValueError, match="no \\(f_hz, zeta\\) feature pair"):
        ClassRegion.from_reference_class({"name": "z", "features": ["re", "im"], "mean": [0, 0], "cov": np.eye(2).tolist()})

    dump_classes([rc], tmp_path / "classes.json")
    (tmp_path / "p.json").write_text(json.dumps(_doc(np.random.default_rng(5))))
    r = CliRunner().invoke(app, ["plot", "poles", "-i", str(tmp_path / "p.json"), "--classes", str(tmp_path / "classes.json"),
                                 "-o", str(tmp_path / "c.svg")])
    assert r.exit_code == 0, r.output
    assert "healthy" in (tmp_path / "c.svg").read_text()


def test_identify_output_conventions_nulls_and_not_ok_windows_are_left_out():
    rng = np.random.default_rng(9)
    doc = _doc(rng, n=3)
    doc["windows"][0]["ok"] = False  # `polewatch identify` marks failed windows
    doc["windows"][1]["poles"][0]["zeta"] = None  # non-finite numbers come as null
    doc["windows"][2]["poles"][0]["cov_fz"] = [[None, None], [None, None]]
    poles = flatten_poles(validate_pole_doc(doc))
    assert len(poles) == 6 - 2  # window 0 dropped, the null pole dropped
    fig = plot_pole_map([PoleGroup("all", poles, "#1f77b4")])
    # the pole with a null covariance is drawn as a point without an ellipse
    assert len(_ellipse_lines(fig.axes[1], "#1f77b4")) == len(poles) - 1
