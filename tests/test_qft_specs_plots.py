"""The spec and design registries, controllers.verify.run and its CLI, the figures
(read back from the figure objects) and the loop-shaping optimizer, in small, fast
configurations."""
import io
import subprocess
import sys

import numpy as np
import pytest

from controllers import bounds as bd
from controllers import designs as d
from controllers import loopshape as ls
from controllers import plots
from controllers import specs as sp
from controllers import templates as tp
from controllers import uncertainty as u
from controllers import verify as v

W = np.array([0.1, 1.0, 10.0, 85.0])
#: Sensitivity again, as a scanned bound: a spec the code has never seen by name.
S_SCAN = sp.Spec("sensitivity_scan", "max abs S", "test", "peak", lambda L, P, G, F: 1 / (1 + L),
                 limit=d.SENSITIVITY_SPEC, bound="scan", symbol="S")


@pytest.fixture(scope="module")
def leaky_bounds():
    tmpl, nom = tp.compute(u.design_set("FTC", 2), W), tp.compute(u.nominal(), W)
    return tmpl, nom, bd.compute(tmpl, nom, specs=sp.SPECS + (S_SCAN,))


def test_spec_definitions_are_checked():
    with pytest.raises(ValueError, match="needs mobius"):
        sp.Spec("x", "x", "-", "peak", lambda L, P, G, F: L, limit=1.0, bound="quadratic")
    with pytest.raises(ValueError, match="closed bound"):
        sp.Spec("x", "x", "-", "peak", lambda L, P, G, F: L, limit=1.0, bound="quadratic",
                mobius=(0.0, 1.0))
    with pytest.raises(ValueError, match="limit > 0"):
        sp.Spec("x", "x", "-", "peak", lambda L, P, G, F: L, bound="scan")
    with pytest.raises(ValueError, match="bound of a spread spec"):
        sp.Spec("x", "x", "-", "spread", lambda L, P, G, F: L, bound="quadratic",
                upper=d.T_U, lower=d.T_L)
    with pytest.raises(ValueError, match="kind must be"):
        sp.Spec("x", "x", "-", "valley", lambda L, P, G, F: L)
    # a spec without a closed form never gets another spec's formula
    with pytest.raises(ValueError, match="no closed-form bound"):
        bd._closed_interval(np.zeros(3), np.ones(3), sp.get("tracking"))
    assert sp.get("STABILITY").name == "stability"
    with pytest.raises(ValueError, match="valid: stability, sensitivity"):
        sp.get("nope")


def test_a_new_spec_reaches_bounds_verification_and_report(leaky_bounds):
    tmpl, nom, b = leaky_bounds
    assert list(b.pieces) == ["stability", "sensitivity", "tracking", "sensitivity_scan"]
    # where the template points violate |S| <= 1.8 (checked directly), the scanned
    # bound forbids L0; at 1 rad/s (a compact template) it matches the closed form
    g = (10 ** ((tmpl.mag - nom.mag[0]) / 20)) * np.exp(1j * np.radians(tmpl.phase - nom.phase[0]))
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(300):
        j, phi, mag = rng.integers(W.size), rng.uniform(-360, 0), rng.uniform(-30, 30)
        L = 10 ** (mag / 20) * np.exp(1j * np.radians(phi)) * g[:, j]
        if 20 * np.log10(np.abs(1 / (1 + L)).max() / d.SENSITIVITY_SPEC) > 0.5:
            assert b.margin(j, phi, mag)["sensitivity_scan"][0] < 0.0
            hits += 1
    assert hits > 10
    q, s_ = b.pieces["sensitivity"][1], b.pieces["sensitivity_scan"][1]
    has = np.isfinite(q[:, 0, 0])
    assert has.sum() > 20 and np.array_equal(has, np.isfinite(s_[:, 0, 0]))
    np.testing.assert_allclose(np.nanmin(s_[has, :, 0], axis=1), q[has, 0, 0], atol=0.3)
    np.testing.assert_allclose(np.nanmax(s_[has, :, 1], axis=1), q[has, 0, 1], atol=0.3)
    r = v.verify_frequency(u.design_set("FTC", 1), d.G_FTC, d.F_FTC, specs=sp.SPECS + (S_SCAN,))
    assert r.worst["sensitivity_scan"].value == r.worst["sensitivity"].value
    assert "max abs S (test, spec 1.8)" in v.table([r])


def test_design_registry_case_insensitive_with_did_you_mean():
    assert d.design("ftc") is d.REGISTRY["FTC"] and d.design("Ls").G == d.G_LS
    assert d.DESIGNS["LS"] == (d.G_LS, d.F_LS) and ls.G_LS is d.G_LS
    with pytest.raises(ValueError, match="did you mean 'FTC'"):
        d.design("fct")
    with pytest.raises(ValueError, match="valid designs are N, FTC, LS$"):
        d.design("xyz")


def test_run_writes_report_and_figures_for_LS(tmp_path):
    """--design LS needs no earlier loopshape run: G_LS/F_LS are constants."""
    text = v.run("ls", levels=1, out=tmp_path)
    assert text == (tmp_path / "report.md").read_text()
    assert text.startswith("# QFT verification: design LS")
    for title, _, _ in v.check_rows():
        assert f"| {title} |" in text
    assert "step outside T_L/T_U envelope" in text
    for name in ("templates_ftc", "bounds_ftc", "closed_loop_ftc", "steps_ftc", "gain_ratio",
                 "gain_ratio_ls"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000, name
        assert f"![{name}]({name}.png)" in text


def test_cli_quiet_off_terminal_and_bad_design(tmp_path, capsys, monkeypatch):
    assert v.main(["--design", "fct", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--design" in err[0] and "did you mean 'FTC'" in err[0]
    assert v.main(["--design", "n", "--grid", "1", "--no-figures", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert out.err == ""  # not a terminal: no progress bar
    assert out.out.startswith("# QFT verification: design N")
    seen = {}
    monkeypatch.setattr(v, "run", lambda *a, **k: seen.update(k) or "# report\n")
    assert v.main(["--design", "N", "--grid", "1", "--no-figures", "--quiet",
                   "--out", str(tmp_path)]) == 0
    assert seen["quiet"] is True
    out = capsys.readouterr()
    assert out.err == "" and out.out.startswith("wrote ") and len(out.out.splitlines()) == 1


def test_help_lists_options_and_examples(capsys):
    for main, opts in ((v.main, ("--design", "--ts", "--grid", "--out", "--no-figures", "--quiet")),
                       (ls.main, ("--out", "--quiet"))):
        with pytest.raises(SystemExit):
            main(["--help"])
        text = capsys.readouterr().out
        assert "examples:" in text
        for o in opts:
            assert o in text


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_only_on_a_terminal(monkeypatch):
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert v.progress_bar(3).disable
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert v.progress_bar(3, quiet=True).disable
    bar = v.progress_bar(4, desc="work")
    assert not bar.disable
    bar.update(2)
    bar.refresh()  # tqdm redraws at most every 0.1 s by itself
    bar.close()
    shown = term.getvalue()
    assert "work" in shown and "50%" in shown and "<" in shown  # elapsed<remaining (ETA)


def test_bounds_figure_draws_one_composite_bound_per_frequency(leaky_bounds):
    tmpl, nom, _ = leaky_bounds
    b = bd.compute(tmpl, nom)
    ph, mg = tp.nichols(*v.as_tf(d.G_FTC), W)
    wf = np.logspace(-1, np.log10(300), 300)
    nf, gf = tp.compute(u.nominal(), wf), tp.nichols(*v.as_tf(d.G_FTC), wf)
    fig = plots.bounds_figure(b, (nom.phase[0] + ph, nom.mag[0] + mg), "t",
                              loop=(nf.phase[0] + gf[0], nf.mag[0] + gf[1]))
    ax = fig.axes[0]
    assert ax.get_xlabel() == "phase of L0 [deg]" and ax.get_ylabel() == "abs(L0) [dB]"
    assert ax.get_xlim() == (-360.0, 0.0)
    # one contour set (the composite bound) per frequency that has a bound, not one per spec
    contours = [c for c in ax.collections if c.__class__.__name__ in ("QuadContourSet", "ContourSet")]
    with_bound = [j for j in range(W.size) if (b.composite(j, np.arange(-60, 60.1, 0.1)) < 0).any()]
    assert len(contours) == len(with_bound) == W.size
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == [f"{w:g} rad/s" for w in W] + ["L0 = G P0"]
    assert "composite bound" in ax.get_legend().get_title().get_text()
    (loop,) = [ln for ln in ax.get_lines() if ln.get_label() == "L0 = G P0"]
    x = loop.get_xdata()
    assert np.max(np.abs(np.diff(x))) < 180.0  # unwrapped: no 360-deg jump across the chart
    markers = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
    assert len(markers) == W.size
    # the composite bound is the union: forbidden where any spec forbids
    j, mags = 1, np.array([-20.0, 0.0, 20.0])
    comp = b.composite(j, mags)
    for k in (0, 40, 72):
        m = b.margin(j, np.full(mags.size, b.phase[k]), mags)
        assert np.array_equal(comp[:, k] < 0, np.min([m[s] for s in m], axis=0) < 0)


def test_importing_plots_leaves_the_backend_alone():
    code = ("import matplotlib; matplotlib.use('svg'); import controllers.plots; "
            "print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "svg"


def test_closed_loop_and_steps_figures(tmp_path):
    pset = u.design_set("N", 1)
    r = v.verify_frequency(pset, d.G_N, d.F_N, label="N")
    r.time = v.verify_time(u.vertices((0.0,), quadrants=(1,)), d.G_N, d.F_N)
    assert plots.closed_loop(r, tmp_path / "cl.png", "N").stat().st_size > 10_000
    assert plots.steps(r.time, tmp_path / "st.png", "N").stat().st_size > 10_000


def test_controller_optimizer_small_set():
    """COBYLA on 128 plants: the result meets the constrained specs on its set, with
    less high-frequency gain than its start G_FTC."""
    pset = u.vertices((0.0, 2.4e-11), quadrants=(1,))
    margins = {"stability": 0.05, "sensitivity": 0.05, "tracking": 0.0}
    G = ls.shape_controller_on_set(pset, margins=margins, pole_max=-0.3, maxiter=60)
    assert (len(G.zeros), len(G.poles), G.n_int) == (2, 2, 1)
    assert ls.hf_gain_db(G) < ls.hf_gain_db(d.G_FTC) - 1.0
    r = v.verify_frequency(pset, G, d.F_FTC, w=np.logspace(-2, np.log10(300.0), 160))
    assert r.stable and r.worst_pole.value < -0.3 + 1e-3
    assert r.T.value <= d.STABILITY_SPEC - 0.05 + 1e-3
    assert r.S.value <= d.SENSITIVITY_SPEC - 0.05 + 1e-3


def test_prefilter_optimizer_small_set():
    pset = u.grid(1, u.leakage_levels(2))
    steps = u.vertices((0.0, 2.4e-11), quadrants=(1,))[::8]
    limits = ls.TrackingLimits(3.0, 3.0, 3.0)
    F, gamma = ls.shape_prefilter(d.G_FTC, pset, steps, limits, maxiter=15)
    assert (len(F.zeros), len(F.poles), F.gain) == (3, 3, 1.0)
    exact = v.verify_time(steps, d.G_FTC, F)
    assert abs(exact.worst.value - gamma) < 0.01
    start = v.verify_time(steps, d.G_FTC, d.F_FTC)
    assert gamma <= start.worst.value + 1e-6
