"""Decoding in a second process: the same scans as in this one (intensities and rings included),
and a reader that dies is an error."""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import sim_drive

from replay.decode_worker import scans_in_worker
from replay.reader import ReplayInputError, iter_scans


@pytest.mark.slow
def test_scans_from_the_second_process_equal_the_ones_decoded_here(sim_cache: Path) -> None:
    drive = sim_drive(sim_cache, "site1")
    here = list(iter_scans(drive))
    there = list(scans_in_worker(drive))
    assert len(there) == len(here) >= 40
    for a, b in zip(here, there, strict=True):
        assert (a.index, a.stamp_ns, a.t0_s, a.n_packets) == (b.index, b.stamp_ns, b.t0_s, b.n_packets)
        assert np.array_equal(a.points, b.points) and np.array_equal(a.dt_s, b.dt_s)
        # intensities and rings too: a raw scan decoded there is drawn in the same colours
        assert a.intensity is not None and b.intensity is not None and a.ring is not None
        assert np.array_equal(a.intensity, b.intensity) and np.array_equal(a.ring, b.ring)


@pytest.mark.slow
def test_a_reader_that_dies_is_an_error_not_a_hang(sim_cache: Path) -> None:
    drive = sim_drive(sim_cache, "site1")
    others = set(mp.active_children())  # processes other tests of this session may still hold
    scans = scans_in_worker(drive)
    next(scans)
    (reader,) = set(mp.active_children()) - others
    reader.kill()
    with pytest.raises(ReplayInputError, match=r"decoding process exited with code -9 before the end"):
        for _ in scans:  # what it had handed over comes first, then the error
            pass
