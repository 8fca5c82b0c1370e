"""One corner-form transfer-function type: model.tf_forms.CornerTF, for the designs and the files."""
from __future__ import annotations

from controllers import designs
from model.tf_forms import Corner, CornerTF


def test_the_designs_and_the_file_form_are_one_type():
    assert designs.CornerTF is CornerTF
    table = Corner(form="corner", gain=80.0, zeros=[1.0, 2.0], poles=[10.0, 20.0], n_int=1)
    assert table.tf() == designs.G_FTC
    assert table.num_den() == (designs.G_FTC.num(), designs.G_FTC.den())


def test_zpk_of_the_corner_form():
    z, p, k = CornerTF(2.0, (4.0,), (8.0,), n_int=1).zpk()
    assert (z, p) == ((-4.0,), (-8.0, 0.0)) and k == 4.0
    s = 3j
    assert abs(CornerTF(2.0, (4.0,), (8.0,), n_int=1)(s) - k * (s + 4.0) / ((s + 8.0) * s)) < 1e-12
