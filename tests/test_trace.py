"""HDF5 round trip of a result."""

import numpy as np
from conftest import PAPER_CNN, short

from fjm_cli.io.trace import provenance, read_trace, write_trace
from fjm_cli.sim.simulation import simulate


def test_round_trip(tmp_path):
    r = simulate(short(PAPER_CNN, 0.5))
    p = tmp_path / "t.h5"
    write_trace(p, r)
    back = read_trace(p)
    assert back.name == r.name and back.status == r.status and back.t_end == r.t_end
    assert back.metrics == r.metrics
    assert back.experiment == r.experiment
    assert set(back.signals) == set(r.signals)
    for k, v in r.signals.items():
        np.testing.assert_array_equal(back.signals[k], v)
        assert back.units[k] == r.units[k]
    assert provenance(p)["fjm_version"]


def test_round_trip_of_a_diverged_run(tmp_path):
    r = simulate(short(PAPER_CNN, 2.0, dt=1e-2))
    p = tmp_path / "d.h5"
    write_trace(p, r)
    back = read_trace(p)
    assert back.status == "diverged" and back.diverged_at == r.diverged_at
    assert back.metrics["itae"] is None
    assert list(tmp_path.iterdir()) == [p]  # no temporary files left
