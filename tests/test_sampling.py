"""One sampler (model.sampling) for the QFT uncertainty sets and the sweeps."""
from __future__ import annotations

import textwrap

import numpy as np
import pytest
import tomllib

from controllers import uncertainty
from cosim.sweep.spec import SweepError, parse_sweep
from model.params import RANGES
from model.sampling import METHODS, unit_design


@pytest.mark.parametrize("method", METHODS)
def test_the_qft_set_and_a_sweep_draw_the_same_points_from_the_same_seed(method, tmp_path):
    n, seed = 16, 11
    plants = uncertainty.random(n, seed=seed, leak=False, method=method)
    base = tmp_path / "base.toml"
    base.write_text("")
    spec = parse_sweep(tomllib.loads(textwrap.dedent(f"""
        base = "base.toml"
        [sample]
        method = "{method}"
        n = {n}
        seed = {seed}
        """) + "".join(f'[dimension.{name}]\ntarget = "fmu.plant.parameters.{name}"\n'
                       f'range = [{RANGES[name][0]!r}, {RANGES[name][1]!r}]\nsample = true\n'
                       for name in list(uncertainty.COMMON) + ["K_a", "K_b"])), tmp_path / "s.toml")
    unit = spec.design(n)
    for j, name in enumerate(list(uncertainty.COMMON) + ["K_a", "K_b"]):
        lo, hi = RANGES[name]
        np.testing.assert_allclose(plants.values[name], lo + (hi - lo) * unit[:, j], rtol=1e-14)


def test_one_seed_convention():
    a = unit_design("lhs", 8, 3, 5)
    b = unit_design("lhs", 8, 3, np.random.default_rng(5))
    assert np.array_equal(a, b) and a.shape == (8, 3) and np.all((a >= 0) & (a < 1))


def test_the_old_word_gets_a_one_line_error_naming_it():
    with pytest.raises(ValueError, match=r"'uniform'.*'random'") as e:
        uncertainty.random(4, method="uniform")
    assert "\n" not in str(e.value)


def test_a_sweep_with_an_unknown_method_names_it(tmp_path):
    (tmp_path / "base.toml").write_text("")
    with pytest.raises(SweepError, match="method"):
        parse_sweep(tomllib.loads('base = "base.toml"\n[sample]\nmethod = "sobol"\nn = 4\nseed = 1\n'
                                  '[dimension.m_L]\ntarget = "fmu.plant.parameters.m_L"\n'
                                  'range = [0.0, 1.0]\nsample = true\n'), tmp_path / "s.toml")
