"""Reservation and deviation look-ups, and the compiled SPP kernel against the Python one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from maif.metrics import formation_deviation, formation_shares
from maif.planners._astar_numba import HAVE_NUMBA
from maif.planners.astar import DeviationTable, ReservationTable
from maif.planners.spp import SPP


@pytest.mark.parametrize("k", [0, 1, 2, 3, 4, 7])
def test_deviation_table_matches_metrics(k):
    rng = np.random.default_rng(k)
    W = 9
    T = 5
    others_pos = rng.integers(0, W, size=(T, k, 2))
    goals = rng.integers(0, W, size=(k + 1, 2))
    diffs = others_pos - goals[1:][None]
    tab = DeviationTable(diffs, tuple(goals[0].tolist()), W)
    for t in range(T):
        for v in rng.integers(0, W * W, size=10).tolist():
            pos = np.concatenate([[divmod(v, W)], others_pos[t]], 0)
            p, g = torch.from_numpy(pos), torch.from_numpy(goals)
            assert tab.share(v, t) == int(formation_shares(p, g)[0])
            assert tab.total(v, t) == int(formation_deviation(p, g))
        if k:
            assert tab.base[t] == int(
                formation_deviation(torch.from_numpy(others_pos[t]), torch.from_numpy(goals[1:]))
            )


def test_reservation_table_dense_copy():
    rt = ReservationTable(6, horizon=4)
    rt.reserve_path([0, 1, 2])
    assert rt.occ[0 * 6 + 0] and rt.occ[1 * 6 + 1] and rt.occ[2 * 6 + 2]
    assert rt.came[2 * 6 + 2] == 1 and rt.goal_arr[2] == 2
    assert rt.blocked(3, 2, 4)  # the goal is held forever
    assert rt.free_after(1) == 2


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("deviation", ["share", "subset"])
def test_numba_kernel_matches_python(make_instances, deviation):
    for inst in make_instances(3, seed=4, map_size=32, formation_size=9, num_agents=16):
        for lam in (0.1, 0.5, 1.0):
            a = SPP(lam=lam, deviation=deviation, backend="python").solve(inst)
            b = SPP(lam=lam, deviation=deviation, backend="numba").solve(inst)
            assert a.status == b.status
            if a.success:
                assert np.array_equal(a.paths, b.paths)


def test_bad_backend():
    with pytest.raises(ValueError, match="backend"):
        SPP(backend="gpu")
