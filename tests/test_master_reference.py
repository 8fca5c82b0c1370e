"""The master's results are bit-identical to the recorded ones: every case of
``tests.master_reference`` against the stored digests."""
import json

import pytest

from cosim.master import simulate
from tests.cosim_fmus.build import cached
from tests.master_reference import CASES, REFERENCE, digest, load_case

STORED = json.loads(REFERENCE.read_text())


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return cached(tmp_path_factory)


def test_every_case_has_a_reference():
    assert sorted(STORED) == sorted(CASES)


@pytest.mark.parametrize("name", list(CASES))
def test_trajectory_is_bit_identical(tmp_path, fmus, name):
    got = digest(simulate(load_case(name, fmus, tmp_path)))
    want = STORED[name]
    # the readable parts first, so a failure shows where the runs part
    for key in ("names", "types", "units", "status", "error", "steps", "order", "shape"):
        assert got[key] == want[key], key
    assert got["rows"] == want["rows"]
    assert got["sha256_time"] == want["sha256_time"]
    assert got["sha256_values"] == want["sha256_values"]
