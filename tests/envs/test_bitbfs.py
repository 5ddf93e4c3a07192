"""The goal BFS: the compiled CPU kernels and the bit-packed tensor code give the same maps."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from maif.envs import bitbfs
from maif.envs._numba_bfs import HAVE_NUMBA
from maif.envs.bfs import distance_maps

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="the compiled BFS needs numba")


def _case(seed: int, B: int, M: int, H: int, W: int, density: float):
    g = torch.Generator().manual_seed(seed)
    grid = torch.rand(B, H, W, generator=g) < density
    cells = [
        torch.stack(
            [torch.randint(H, (B, M), generator=g), torch.randint(W, (B, M), generator=g)], -1
        )
        for _ in range(2)
    ]
    return grid, cells[0], cells[1]  # cells may lie on obstacles: both paths must agree there


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    H=st.integers(1, 12),
    W=st.integers(1, 140),
    density=st.floats(0.0, 0.5),
)
def test_bit_bfs_distances_equal_the_plain_bfs(seed, H, W, density):
    g = torch.Generator().manual_seed(seed)
    grid = torch.rand(2, H, W, generator=g) < density
    grid[:, 0, 0] = False
    goals = torch.zeros(2, 3, 2, dtype=torch.int64)
    for b in range(2):
        free = (~grid[b]).nonzero()
        goals[b] = free[torch.randint(len(free), (3,), generator=g)]
    bits, dist = bitbfs.direction_bits_and_distance(grid, goals)
    assert torch.equal(dist, distance_maps(grid, goals))
    assert torch.equal(bits, bitbfs.direction_bits(grid, goals))


@needs_numba
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    B=st.integers(1, 3),
    M=st.integers(1, 4),
    H=st.integers(1, 14),
    W=st.integers(1, 140),  # > 64: several bit words per row
    density=st.floats(0.0, 0.6),
)
def test_compiled_bfs_equals_the_bit_packed_bfs(seed, B, M, H, W, density):
    grid, goals, targets = _case(seed, B, M, H, W, density)
    bits, dist = bitbfs.direction_bits_and_distance(grid, goals)
    ref_bits, ref_dist = bitbfs._tensor_bits_and_distance(grid, goals)
    assert bits.dtype == ref_bits.dtype and dist.dtype == ref_dist.dtype
    assert torch.equal(bits, ref_bits) and torch.equal(dist, ref_dist)
    assert torch.equal(bitbfs.direction_bits(grid, goals), ref_bits)
    on_free = ~grid[torch.arange(B)[:, None], goals[..., 0], goals[..., 1]]
    assert torch.equal(dist[on_free], distance_maps(grid, goals)[on_free])
    assert torch.equal(
        bitbfs.reachable(grid, goals, targets), bitbfs._tensor_reachable(grid, goals, targets)
    )


def test_golden_distance_and_direction_bits():
    # . # .      distances from the goal g = (0, 2); the cell right of the wall
    # . . g      lowers its distance by moving up (bit 0) or right (bit 3)
    grid = torch.tensor([[[0, 1, 0], [0, 0, 0]]], dtype=torch.bool)
    bits, dist = bitbfs.direction_bits_and_distance(grid, torch.tensor([[[1, 2]]]))
    assert dist[0, 0].tolist() == [[3, -1, 1], [2, 1, 0]]
    assert bits[0, 0].tolist() == [[0b0010, 0, 0b0010], [0b1000, 0b1000, 0]]


@needs_numba
def test_compiled_bfs_refuses_cells_off_the_map():
    grid = torch.zeros(2, 3, 4, dtype=torch.bool)
    goals = torch.tensor([[[0, 0]], [[3, 1]]])
    with pytest.raises(IndexError, match=r"goals\[1, 0\] = \(3, 1\) is off the 3 x 4 map"):
        bitbfs.direction_bits_and_distance(grid, goals)
    with pytest.raises(IndexError, match=r"targets\[0, 0\] = \(0, -1\)"):
        bitbfs.reachable(
            grid, torch.zeros(2, 1, 2, dtype=torch.int64), torch.tensor([[[0, -1]], [[0, 0]]])
        )
