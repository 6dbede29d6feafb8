"""HDF5 round trip of a result."""

import h5py
import numpy as np
import pytest
from conftest import PAPER_CNN, invoke, short

from fjm_cli.io import chunks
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


# --- chunks encoded beside the loop (fjm_cli.io.chunks) ---------------------------------------


def _fletcher32_c(data: bytes) -> int:
    """HDF5's H5_checksum_fletcher32 (H5checksum.c), transcribed loop for loop."""
    length, sum1, sum2, i = len(data) // 2, 0, 0, 0
    while length:
        tlen = min(length, 360)
        length -= tlen
        for _ in range(tlen):
            sum1 += (data[i] << 8) | data[i + 1]
            i += 2
            sum2 += sum1
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    if len(data) % 2:
        sum1 += data[i] << 8
        sum2 += sum1
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
    sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    return (sum2 << 16) | sum1


def test_fletcher32_is_hdf5s():
    rng = np.random.default_rng(7)
    for n in [*range(40), 719, 720, 721, 1439, 1440, 1441, 5001]:  # 360 words = 720 bytes
        for data in (rng.integers(0, 256, n, dtype=np.uint8).tobytes(), b"\xff" * n, b"\0" * n):
            assert chunks.fletcher32(data) == _fletcher32_c(data), (n, data[:4])


LONG = {"duration": 3.0, "steady_state_from": 1.5, "record_every": 1}  # 30,001 rows: 4 chunks


@pytest.mark.parametrize("config", ["configs/paper/cnn.yaml", "configs/chain/2link-neural.yaml"])
def test_a_run_streams_a_trace_that_reads_back_bit_for_bit(tmp_path, config):
    """`fjm run` writes the rows of the run in memory: three whole chunks and a part of one,
    from blocks of rows that do not line up with them, and HDF5 decodes every chunk (its
    checksum included) with the dataset's own filters."""
    sets = [f"simulation.{k}={v}" for k, v in LONG.items()]
    args = [a for s in sets for a in ("--set", s)]
    assert invoke("run", config, "--out", tmp_path / "r", "-q", *args).exit_code == 0
    back = read_trace(tmp_path / "r" / "trace.h5")
    mem = simulate(config, sets=sets)
    assert len(mem.time) == 30001 and set(back.signals) == set(mem.signals)
    for k, v in mem.signals.items():
        np.testing.assert_array_equal(back.signals[k], v)
    with h5py.File(tmp_path / "r" / "trace.h5") as f:
        tau = f["tau"]
        assert chunks.pipeline(tau) == chunks.PIPELINE and tau.compression_opts == 4
        assert tau.id.get_num_chunks() == 4 and tau.shape[0] == 30001


def test_hdf5_checks_the_checksum_of_every_chunk_fjm_writes(tmp_path):
    """A changed checksum (the data itself intact) is an error on reading: HDF5 verified the
    one written here, and a reader never gets a damaged chunk's numbers."""
    p = tmp_path / "t.h5"
    write_trace(p, simulate(short(PAPER_CNN, 1.0, record_every=1)))
    with h5py.File(p) as f:
        good = f["tau"][:]
        info = f["tau"].id.get_chunk_info(0)
    with open(p, "r+b") as fh:
        fh.seek(info.byte_offset + info.size - 1)  # the last byte of the Fletcher-32
        last = fh.read(1)
        fh.seek(-1, 1)
        fh.write(bytes([last[0] ^ 0x01]))
    with h5py.File(p) as f:
        with pytest.raises(OSError):
            f["tau"][:]
        assert f["q_l"].shape == good.shape  # the others still read
        f["q_l"][:]


def test_another_filter_order_falls_back_to_h5pys_writes(tmp_path, monkeypatch):
    monkeypatch.setattr(chunks, "PIPELINE", ())  # as if h5py ordered the filters otherwise
    r = simulate(short(PAPER_CNN, 1.0, record_every=1))
    write_trace(tmp_path / "t.h5", r)
    back = read_trace(tmp_path / "t.h5")
    for k, v in r.signals.items():
        np.testing.assert_array_equal(back.signals[k], v)


def test_the_compiled_loops_release_the_interpreter_lock():
    """So that the trace's chunks are encoded beside the loop (fjm_cli.core.jit.jit_loop)."""
    from fjm_cli.loops import chain, single_link

    assert single_link.run_steps.targetoptions["nogil"]
    assert chain.run_steps.targetoptions["nogil"]
