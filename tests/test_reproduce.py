"""The reproduction pipeline on tiny inputs: the data behind each figure, the figures, the
report, and resuming."""

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from grainpipe import figures as F
from grainpipe.reproduce import (
    FIG1_PAIRS,
    Mode,
    claims,
    compute_conclusion,
    compute_fig1,
    compute_fig2,
    compute_fig3,
    compute_fig4,
    estimate_cost,
    reproduce,
)

TINY = Mode("tiny", fig1_window=5.0, fig1_measure=50.0, fig2_N=(20, 40), fig2_t_run=50.0,
            fig3_grid=(0.3, 0.7), fig3_N=40, fig3_t_run=50.0, fig4_samples=8000,
            conclusion_N=50, conclusion_t_run=100.0, conclusion_seeds=(1, 2))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    store = tmp_path_factory.mktemp("points")
    return {
        "fig1": compute_fig1(TINY),
        "fig2": compute_fig2(TINY, store / "fig2", workers=1),
        "fig3": compute_fig3(TINY, store / "fig3", workers=1),
        "fig4": compute_fig4(TINY),
        "conclusion": compute_conclusion(TINY, store / "c", workers=1),
    }


def test_fig1_data(data):
    ds = data["fig1"]
    assert ds.sizes == {"panel": 6, "time": 100, "grain": 100}
    assert list(zip(ds["mu"].values, ds["nu"].values, strict=True)) == FIG1_PAIRS
    x = ds["position"].values
    assert x.min() >= 0 and x.max() < 1
    assert np.all(ds["population_overlap"].values >= 0)


def test_fig2_and_fig3_data(data):
    f2 = data["fig2"]
    assert f2["grains_per_wave"].dims == ("pair", "N") and f2.attrs["failed"] == 0
    assert np.all(f2["mean_velocity"].values < 0)
    f3 = data["fig3"]
    assert f3["flow_rate"].shape == (2, 2) and f3.attrs["failed"] == 0
    assert np.all(f3["flow_rate"].values > 0)
    assert set(np.unique(f3["regime"].values)) <= {"flocculent", "gaseous"}


def test_fig4_data(data):
    ds = data["fig4"]
    f = ds["frequency"].values
    assert f.size == 8000 // 200 // 2 and f[-1] == pytest.approx(5.0)
    assert np.all(ds["power"].values >= 0)
    assert math.isfinite(ds.attrs["exponent"]) and ds.attrs["mean_count"] > 0


def test_conclusion_data(data):
    q = data["conclusion"]["flow_rate"]
    assert q.dims == ("nu", "seed") and np.all(q.values > 0)


def test_plot_functions_return_their_axes(data):
    import matplotlib.pyplot as plt

    panel = data["fig1"].isel(panel=3)
    ax = F.plot_trajectories(panel)
    assert ax.get_xlabel() == "$t$" and len(ax.lines) > 0
    _, own = plt.subplots()
    assert F.plot_spectrum(data["fig4"], ax=own) is own
    assert F.plot_map(data["fig3"], "flow_rate") is not None
    assert F.plot_nw_vs_n(data["fig2"]) is not None
    plt.close("all")


def test_the_claims_table_is_well_formed(data):
    # (the figures' files: test_report_html_is_self_contained_and_every_figure_renders)
    rows = claims(data["fig1"], data["fig2"], data["fig3"], data["fig4"], data["conclusion"])
    assert len(rows) >= 10
    for claim, paper, measured, holds in rows:
        assert claim and paper and measured and "|" not in measured
        assert holds in ("yes", "no", "partly", "see Fig. 2b", "yes (where asymptotic)") \
            or holds.startswith("undecided")


def _fig3(flow_noise, steady_all=True):
    """A 6 x 6 Fig. 3 dataset: waves above the diagonal, flow rate = log10 N_w plus noise."""
    import xarray as xr

    grid = [0.1, 0.25, 0.4, 0.55, 0.7, 0.85]
    rng = np.random.default_rng(0)
    mu, nu = np.meshgrid(grid, grid, indexing="ij")
    floc = nu > mu
    nw = np.where(floc, 10 ** rng.uniform(1.5, 2.5, mu.shape), np.inf)
    q = np.log10(np.where(floc, nw, 10.0)) + flow_noise * rng.normal(size=mu.shape)
    steady = np.ones(mu.shape) if steady_all else (rng.random(mu.shape) > 0.3) * 1.0
    ds = xr.Dataset({"grains_per_wave": (("mu", "nu"), nw), "flow_rate": (("mu", "nu"), q),
                     "N_used": (("mu", "nu"), np.full(mu.shape, 400.0)),
                     "steady": (("mu", "nu"), steady),
                     "wave_velocity": (("mu", "nu"), np.where(floc, -0.01, np.nan)),
                     "mean_velocity": (("mu", "nu"), -0.05 * np.ones(mu.shape))},
                    coords={"mu": grid, "nu": grid})
    ds["regime"] = (("mu", "nu"), np.where(floc, "flocculent", "gaseous"))
    return ds


def _row(rows, start):
    return next(r for r in rows if r[0].startswith(start))


@pytest.mark.parametrize("noise,mode,expected", [
    (0.0, "quick", "yes"), (0.0, "full", "yes"), (100.0, "full", "no"),
    (0.33, "quick", "undecided (quick): the interval of r straddles 0.5"),
    (0.33, "full", "undecided: the interval of r straddles 0.5")])
def test_a_verdict_the_resolution_cannot_decide_says_so(data, noise, mode, expected):
    rows = claims(data["fig1"], data["fig2"], _fig3(noise), data["fig4"],
                  data["conclusion"], mode)
    _, _, measured, holds = _row(rows, "Flow rate highest where waves are large")
    assert holds.startswith(expected), (measured, holds)
    if noise == 100.0:  # (the noise then swamps the trend: no, but not undecided)
        assert "95 % interval" in measured


def test_fig3_claims_leave_out_points_that_are_not_steady(data):
    rows = claims(data["fig1"], data["fig2"], _fig3(0.0, steady_all=False), data["fig4"],
                  data["conclusion"], "full")
    measured = _row(rows, "Flow rate highest")[2]
    assert "not steady" in measured and "left out" in measured


def test_fig3_claims_name_failed_points_instead_of_counting_them_as_without_waves(data):
    # the full reproduction's five CollapseErrors above the diagonal had read "97 % above
    # it" (failed points counted as points without waves)
    f3 = _fig3(0.0)
    for m, n in ((0.1, 0.7), (0.25, 0.4)):
        f3["flow_rate"].loc[{"mu": m, "nu": n}] = np.nan
        f3["grains_per_wave"].loc[{"mu": m, "nu": n}] = np.nan
        f3["regime"].loc[{"mu": m, "nu": n}] = ""
    rows = claims(data["fig1"], data["fig2"], f3, data["fig4"], data["conclusion"], "full")
    _, _, measured, holds = _row(rows, "Regimes split at mu = nu")
    assert "100% of the 13 above it" in measured and holds == "yes"
    assert "2 points failed and are left out: (0.1, 0.7), (0.25, 0.4)" in measured
    assert "2 failed" in _row(rows, "Flow rate highest")[2]
def test_waves_faster_than_the_grains_only_at_unconverged_points_is_said(data):
    f3 = _fig3(0.0)
    floc = f3["grains_per_wave"].values < np.inf
    f3["converged"] = (("mu", "nu"), np.where(floc, 1.0, 0.0))
    m, n = 0.1, 0.85  # one flocculent point left at the N cap, its waves faster
    f3["converged"].loc[{"mu": m, "nu": n}] = 0.0
    f3["wave_velocity"].loc[{"mu": m, "nu": n}] = -0.06
    rows = claims(data["fig1"], data["fig2"], f3, data["fig4"], data["conclusion"], "full")
    _, _, measured, holds = _row(rows, "Waves slower than the grains")
    assert "at 93% of the 15 points with waves" in measured
    assert "none of the 14 asymptotic ones is an exception" in measured
    assert holds == "yes (where asymptotic)"
    f3["converged"].loc[{"mu": m, "nu": n}] = 1.0  # an asymptotic exception: partly
    rows = claims(data["fig1"], data["fig2"], f3, data["fig4"], data["conclusion"], "full")
    _, _, measured, holds = _row(rows, "Waves slower than the grains")
    assert "1 of the 1 exceptions are among the 15 asymptotic points" in measured
    assert holds == "partly"


def test_reproduce_resumes(tmp_path, monkeypatch):
    import grainpipe.reproduce as R

    monkeypatch.setitem(R.MODES, "quick", TINY)
    out = tmp_path / "out"
    first = reproduce(out, "quick", only=("fig4",), workers=1, log=lambda m: None)
    assert (out / "fig4.png").exists() and (out / "fig4.nc").exists()
    import xarray as xr

    with xr.open_dataset(out / "fig4.nc") as ds:  # the report of a resumed run quotes it
        assert ds.attrs["wall_s"] > 0
    mtime = (out / "fig4.nc").stat().st_mtime
    messages = []
    reproduce(out, "quick", only=("fig4",), workers=1, log=messages.append)
    assert (out / "fig4.nc").stat().st_mtime == mtime
    assert any("reusing" in m for m in messages)
    assert first["fig4"][0].endswith("fig4.png")
    assert "expected about" in estimate_cost("full")


def test_animate_writes_a_gif(tmp_path):
    from PIL import Image

    from grainpipe import Params
    from grainpipe.animate import animate

    path = animate(Params(N=30, mu=0.3, nu=0.85, seed=1, t_c=1e-9), tmp_path / "a.gif",
                   duration=4.0, frames=5, fps=5, thermalize_first=False)
    with Image.open(path) as im:
        assert im.n_frames == 5


def test_cli_reproduce_and_animate_bad_input(capsys, tmp_path):
    from grainpipe.cli import main

    for argv, match in ((["reproduce", "--out", str(tmp_path), "--workers", "0"],
                         "--workers must be >= 1"),
                        (["figure", "fig9", "--out", str(tmp_path)], "invalid choice"),
                        (["animate", "--mu", "0.3", "--nu", "0.8", "--out", "x.avi"],
                         ".gif or .mp4")):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err


def test_figure_data_of_another_version_is_recomputed(tmp_path, monkeypatch):
    import xarray as xr

    import grainpipe.reproduce as R

    monkeypatch.setitem(R.MODES, "quick", TINY)
    out = tmp_path / "out"
    reproduce(out, "quick", only=("fig4",), workers=1, log=lambda m: None)
    with xr.open_dataset(out / "fig4.nc") as ds:
        old = ds.load()
    old.attrs["grainpipe_version"] = "0.0.1"
    old.to_netcdf(out / "fig4.nc", engine="h5netcdf")
    messages = []
    reproduce(out, "quick", only=("fig4",), workers=1, log=messages.append,
              accept_old=True)
    assert any("reusing" in m for m in messages)
    messages.clear()
    reproduce(out, "quick", only=("fig4",), workers=1, log=messages.append)
    assert any("computed by grainpipe 0.0.1; recomputing" in m for m in messages)
    with xr.open_dataset(out / "fig4.nc") as ds:
        assert ds.attrs["grainpipe_version"] == R.__version__


def _check_html_offline(path):
    """The page parses, references nothing on the network, and every embedded image
    decodes."""
    import base64
    import io
    import re
    from html.parser import HTMLParser

    from PIL import Image

    text = path.read_text(encoding="utf-8")
    HTMLParser().feed(text)  # raises on nothing, but exercises the whole document
    assert "http://" not in text and "https://" not in text
    images = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", text)
    for data in images:
        with Image.open(io.BytesIO(base64.b64decode(data))) as im:
            im.load()
            assert im.size[0] > 100 and im.size[1] > 100
    return text, len(images)


def _browser():
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


def test_report_html_is_self_contained_and_every_figure_renders(tmp_path, monkeypatch):
    import re
    import subprocess

    import grainpipe.reproduce as R

    monkeypatch.setitem(R.MODES, "quick", TINY)
    out = tmp_path / "out"
    written = reproduce(out, "quick", workers=1, log=lambda m: None)
    for fig in ("fig1", "fig2", "fig3", "fig4"):  # each figure drawn and saved
        for ext in ("png", "pdf"):
            assert str(out / f"{fig}.{ext}") in written[fig]
            assert (out / f"{fig}.{ext}").stat().st_size > 1000
    page = out / "REPORT.html"
    assert str(page) in written["report"]
    text, n = _check_html_offline(page)
    assert n == 4  # Figs. 1-4 (the conclusion has data, no figure)
    for fig in ("fig1", "fig2", "fig3", "fig4"):
        assert f"href='{fig}.nc'" in text and f"href='{fig}.pdf'" in text
    assert "Rough pipe flows faster" in text and "href='conclusion.nc'" in text
    browser = _browser()
    if browser is None:
        pytest.skip("no chromium here: the page was validated offline only")
    profile = tmp_path / "profile"
    dom = subprocess.run([browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                          "--virtual-time-budget=5000", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    assert re.search(r'data-images="4/4"', dom), dom[-500:]
    shot = tmp_path / "report.png"
    subprocess.run([browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                    "--window-size=1200,3000", f"--screenshot={shot}", page.as_uri()],
                   capture_output=True, timeout=120)
    from PIL import Image

    with Image.open(shot) as im:
        assert im.size == (1200, 3000)
        colours = im.convert("L").getextrema()
        assert colours[0] < 60 and colours[1] > 200  # drawn, not a blank page
