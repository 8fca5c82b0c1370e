"""cosim's parts without FMUs: signals, stepping order, envelope bounds."""
import numpy as np
import pytest
from scipy import signal as ss

from cosim import checks, graph, presets, signals
from model.tf_forms import TF
from model.validation import Table

EQ25 = presets.ENVELOPES["qft_eq25"]


class _TFs(Table):
    lower: TF
    upper: TF


def _bounds(preset=EQ25):
    """(lower, upper) LTI of a preset, through the same parser as scenario files."""
    tfs = _TFs.model_validate({"lower": preset["lower"], "upper": preset["upper"]})
    return checks.LTI.from_spec(tfs.lower), checks.LTI.from_spec(tfs.upper)


def test_preset_qft_eq25_is_the_articles_eq_25():
    from controllers.designs import T_L, T_U

    for data, ref, lti in ((EQ25["upper"], T_U, _bounds()[1]), (EQ25["lower"], T_L, _bounds()[0])):
        assert data["form"] == "corner"
        assert data["gain"] == ref.gain
        assert tuple(data["zeros"]) == tuple(ref.zeros)
        assert tuple(data["poles"]) == tuple(ref.poles)
        for w in (0.1, 1.0, 10.0, 300.0):
            num = np.prod([1j * w - z for z in lti.zeros]) if lti.zeros else 1.0
            val = lti.k * num / np.prod([1j * w - p for p in lti.poles])
            assert abs(val - ref(1j * w)) < 1e-12 * abs(ref(1j * w))


@pytest.mark.parametrize("num, den", [
    ([1.0], [1 / (0.5 * 1 * 5 * 30 * 200 * 200), 0, 0, 0, 0, 0, 0]),  # placeholder, replaced below
    ([1.0, 2.0, 100.0], [1.0, 0.4, 25.0, 3.0]),  # a resonant pair
    ([80.0, 240.0, 160.0], [1 / 200, 0.15, 1.0, 0.0]),  # G_FTC-like with an integrator
])
def test_zoh_response_equals_the_discrete_state_space(num, den):
    if den[1] == 0:  # the Eq 25 lower bound from its corners
        lti = _bounds()[0]
        A, B, C, D = lti.state_space()
    else:
        lti = checks.LTI.from_tf(num, den)
        A, B, C, D = ss.tf2ss(num, den)
    dt = 1e-3
    t = np.arange(20001) * dt
    u = np.where((t % 8.0) < 4.0, 0.1, 0.0) + 0.01 * np.sin(t)
    Ad, Bd, Cd, Dd, _ = ss.cont2discrete((A, B, C, D), dt, method="zoh")
    _, want, _ = ss.dlsim((Ad, Bd, Cd, Dd, dt), u)
    got = lti.response(u, dt)
    assert np.max(np.abs(got - want[:, 0])) <= 1e-9 * max(1.0, np.max(np.abs(want)))


def test_envelope_of_a_step_contains_the_bounds_final_values():
    dt = 1e-3
    t = np.arange(30001) * dt
    r = np.full_like(t, 0.1)
    lower, upper = _bounds()
    lo, hi = checks.envelope(r, dt, lower, upper)
    assert lo[0] == 0.0 and hi[0] == 0.0
    assert np.all(lo <= hi)
    assert abs(lo[-1] - 0.1) < 1e-6 and abs(hi[-1] - 0.1) < 1e-5
    c = checks.check_envelope(t, 0.5 * (lo + hi), r, dt, lower, upper, 0.0)
    assert c["passed"] and c["max_violation"] == 0.0
    c = checks.check_envelope(t, lo - 2e-3, r, dt, lower, upper, 1e-3)
    assert not c["passed"] and abs(c["max_violation"] - 2e-3) < 1e-15


def test_signals():
    t = np.arange(0, 100.001, 0.001)
    sq = signals.make_signal("square", {"amplitude": 0.1, "period": 40.0}).values(t)
    assert sq[0] == 0.1 and sq[19999] == 0.1 and sq[20000] == 0.0 and sq[39999] == 0.0 and sq[40000] == 0.1
    assert np.sum(sq > 0) == 60000  # 0-20, 40-60, 80-100 (100 itself starts a low half)
    ramp = signals.make_signal("ramp", {"t_end": 60.0, "end_value": 2.4e-11}).values(t)
    assert ramp[0] == 0.0 and ramp[30000] == pytest.approx(1.2e-11, rel=1e-12) and np.all(ramp[60000:] == 2.4e-11)
    st = signals.make_signal("step", {"amplitude": 2.0, "t_start": 1.0, "offset": 1.0}).values(t)
    assert st[999] == 1.0 and st[1000] == 3.0
    sn = signals.make_signal("sine", {"amplitude": 1.0, "frequency": 0.25}).values(t)
    assert sn[1000] == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(signals.SignalError, match="must be > 0"):
        signals.make_signal("square", {"amplitude": 1.0, "period": 0.0})
    with pytest.raises(signals.SignalError, match="missing"):
        signals.make_signal("ramp", {"t_end": 1.0})


def test_gauss_seidel_order():
    # feedback loop: the FMU whose outputs into the loop are discrete goes first
    assert graph.gauss_seidel_order(["plant", "ctrl"], {("plant", "ctrl"), ("ctrl", "plant")},
                                    {("ctrl", "plant")}) == ["ctrl", "plant"]
    # without that information the declaration order breaks the cycle
    assert graph.gauss_seidel_order(["plant", "ctrl"], {("plant", "ctrl"), ("ctrl", "plant")}) == ["plant", "ctrl"]
    # a chain feeding a loop, and an independent FMU kept in place
    order = graph.gauss_seidel_order(["d", "c", "b", "a", "x"], {("a", "b"), ("b", "c"), ("c", "b"), ("c", "d")})
    assert order.index("a") < order.index("b") < order.index("c") < order.index("d")
    assert sorted(order) == ["a", "b", "c", "d", "x"]


# --- transfer-function forms (model.tf_forms), shared by design files and bounds ----------


def _design(tmp_path, g_table, extra=""):
    from fmu_build.design_file import load_design

    path = tmp_path / "d.toml"
    path.write_text(f'name = "D"\n{extra}[G]\n{g_table}\n')
    return load_design(path)


def test_forms_give_the_same_transfer_function(tmp_path):
    # 5 (s + 2) / ((s + 1)(s + 4)) three ways, and the Eq 25 bound as corners
    corner = 'form = "corner"\ngain = 2.5\nzeros = [2.0]\npoles = [1.0, 4.0]'
    zpk = 'form = "zpk"\ngain = 5.0\nzeros = [-2.0]\npoles = [-1.0, -4.0]'
    tf = "num = [5.0, 10.0]\nden = [1.0, 5.0, 4.0]"
    for w in (0.3, 2.0, 50.0):
        vals = []
        for table in (corner, zpk, tf):
            G = _design(tmp_path, table)[1]["G"]
            vals.append(np.polyval(G["num"], 1j * w) / np.polyval(G["den"], 1j * w))
        assert abs(vals[0] - vals[2]) < 1e-12 * abs(vals[2]) and abs(vals[1] - vals[2]) < 1e-12 * abs(vals[2])
    lower, _ = _bounds()
    assert lower == checks.LTI.from_corners(**{k: v for k, v in EQ25["lower"].items() if k != "form"})


def test_a_bound_copied_into_a_design_file_is_refused(tmp_path, capsys):
    from fmu_build.design_file import DesignError

    with pytest.raises(DesignError, match=r'\[G\] form: missing, and a root lies in the right half plane; corner '
                                          r'frequencies\? state form = "corner"'):
        _design(tmp_path, "gain = 1.0\nzeros = [0.55]\npoles = [0.9, 1.0, 1.0]")
    # roots in the left half plane without a form: read as roots (zpk), and said so
    name, d = _design(tmp_path, "gain = 2.0\npoles = [-1.0]")
    assert d["G"]["num"] == [2.0] and d["G"]["den"] == [1.0, 1.0]
    assert 'gain/zeros/poles read as roots (form = "zpk")' in capsys.readouterr().err
    with pytest.raises(DesignError, match=r"\[G\] form: corner frequencies are continuous"):
        _design(tmp_path, 'form = "corner"\npoles = [1.0]', extra="discrete = true\n")
    with pytest.raises(DesignError, match=r"d.toml: \[G\] form: unknown transfer-function form 'poly' "
                                          r"\(one of tf, zpk, corner\)"):
        _design(tmp_path, 'form = "poly"\nnum = [1.0]')
    with pytest.raises(DesignError, match=r"\[G\] poles\[1\]: cannot read root 'x'"):
        _design(tmp_path, 'form = "zpk"\ngain = 1.0\npoles = [-1.0, "x"]')


def test_sum_and_values_before_t_start():
    t = np.array([0.0, 0.5, 1.0, 2.0])
    s = signals.make_signal("sum", {"terms": [{"kind": "step", "amplitude": 1.0, "t_start": 1.0, "offset": 0.5},
                                              {"kind": "ramp", "t_start": 1.0, "t_end": 2.0, "start_value": 2.0,
                                               "end_value": 4.0}]})
    assert s.values(t).tolist() == [2.5, 2.5, 3.5, 5.5]  # before t_start: offset + start_value
    with pytest.raises(signals.SignalError, match=r"terms\[0\].to: an inline term drives nothing"):
        signals.make_signal("sum", {"terms": [{"kind": "constant", "value": 1.0, "to": ["a.b"]}]})
    with pytest.raises(signals.SignalError, match=r"amplitude: expected a number, got boolean True"):
        signals.make_signal("step", {"amplitude": True})
    with pytest.raises(signals.SignalError, match=r"amplitude: must be finite, got inf"):
        signals.make_signal("step", {"amplitude": float("inf")})
