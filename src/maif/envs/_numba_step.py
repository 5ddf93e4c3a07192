"""Compiled CPU kernels of the MAiF step (numba), used by ``MAiFEnv(backend="numba")``.

They compute exactly what the tensor code of :mod:`maif.envs.dynamics`,
:mod:`maif.envs.observation` and ``MAiFEnv`` computes (a property test checks the two backends
against each other), but in one pass over the agents of each environment, environments in
parallel (``prange``): the eager tensor version pays ~100 separate ops per step, which bounds
it on a CPU. Each per-env body is a plain ``@njit`` function; the kernels run them over the
batch, alone or fused (``step_kernel``: moves, rewards and observation in one launch, for
envs whose goals cannot change during the step).

Move resolution keeps the round-synchronous rule of DESIGN §1: every round decides all losers
from the claims at its start, then reverts them together.

The kernels take validated action indices; ``first_bad_onehot`` / ``first_bad_index`` are the
numba side of the env's one action rule (the torch backend checks the same rule with tensor
ops, and both raise the same error).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "first_bad_index",
    "first_bad_onehot",
    "observe_kernel",
    "resolve_kernel",
    "reward_kernel",
    "step_kernel",
]

_DR = np.array([-1, 1, 0, 0, 0], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, 0], dtype=np.int64)


@njit(cache=True)
def first_bad_onehot(onehot, index):  # pragma: no cover
    """Decode one-hot actions ``[B, M, A]`` (any numeric dtype) into ``index [B, M]`` int64.

    Returns ``b * M + i`` of the first agent (row-major) whose row is not exactly one entry
    equal to 1 with every other entry 0 (NaN and inf are neither), or ``-1`` if all are valid.
    """
    B, M, A = onehot.shape
    for b in range(B):
        for i in range(M):
            k = -1
            ok = True
            for j in range(A):
                v = onehot[b, i, j]
                if v == 1:
                    ok = ok and k < 0
                    k = j
                elif v != 0:
                    ok = False
            if not ok or k < 0:
                return b * M + i
            index[b, i] = k
    return -1


@njit(cache=True)
def first_bad_index(action, n):  # pragma: no cover
    """``b * M + i`` of the first index action ``[B, M]`` outside ``0..n-1``, or ``-1``."""
    B, M = action.shape
    for b in range(B):
        for i in range(M):
            if action[b, i] < 0 or action[b, i] >= n:
                return b * M + i
    return -1


@njit(cache=True)
def _resolve_env(b, grid, pos, action, new, collided, scratch):  # pragma: no cover
    # proposals live in new[b] (the output), ``lose`` is a [B, M] scratch: no allocation here
    H, W = grid.shape[1], grid.shape[2]
    M = pos.shape[1]
    qr = new[b, :, 0]
    qc = new[b, :, 1]
    lose = scratch[b]
    for i in range(M):
        a = action[b, i]
        r = pos[b, i, 0] + _DR[a]
        c = pos[b, i, 1] + _DC[a]
        collided[b, i] = False
        if r < 0 or r >= H or c < 0 or c >= W or grid[b, r, c]:
            r = pos[b, i, 0]
            c = pos[b, i, 1]
            collided[b, i] = True
        qr[i] = r
        qc[i] = c
    # swaps between two movers
    for i in range(M):
        lose[i] = False
        if qr[i] == pos[b, i, 0] and qc[i] == pos[b, i, 1]:
            continue
        for j in range(M):
            if (
                j != i
                and qr[i] == pos[b, j, 0]
                and qc[i] == pos[b, j, 1]
                and qr[j] == pos[b, i, 0]
                and qc[j] == pos[b, i, 1]
            ):
                lose[i] = True
    for i in range(M):
        if lose[i]:
            qr[i] = pos[b, i, 0]
            qc[i] = pos[b, i, 1]
            collided[b, i] = True
    # vertex conflicts, round by round
    for _ in range(M + 1):
        any_lose = False
        for i in range(M):
            lose[i] = False
            if qr[i] == pos[b, i, 0] and qc[i] == pos[b, i, 1]:
                continue  # a stayer never loses
            for j in range(M):
                if j == i or qr[j] != qr[i] or qc[j] != qc[i]:
                    continue
                stays = qr[j] == pos[b, j, 0] and qc[j] == pos[b, j, 1]
                if stays or j < i:
                    lose[i] = True
                    break
            any_lose |= lose[i]
        if not any_lose:
            break
        for i in range(M):
            if lose[i]:
                qr[i] = pos[b, i, 0]
                qc[i] = pos[b, i, 1]
                collided[b, i] = True


@njit(cache=True)
def _reward_env(
    b, pos, goal, action, collided, move, hit, stay, arrive, reward, deviation, all_on, diff
):  # pragma: no cover
    # ``diff`` is a [B, 2, M] int64 scratch sorted in place: no allocation here
    M = pos.shape[1]
    dr = diff[b, 0]
    dc = diff[b, 1]
    done = True
    for i in range(M):
        dr[i] = pos[b, i, 0] - goal[b, i, 0]
        dc[i] = pos[b, i, 1] - goal[b, i, 1]
        if dr[i] != 0 or dc[i] != 0:
            done = False
    dr.sort()
    dc.sort()
    mr = dr[(M - 1) // 2]  # lower median, as torch.median
    mc = dc[(M - 1) // 2]
    total = 0.0
    for i in range(M):
        share = abs(pos[b, i, 0] - goal[b, i, 0] - mr) + abs(pos[b, i, 1] - goal[b, i, 1] - mc)
        total += share
        if done:
            c = arrive
        elif collided[b, i]:
            c = hit
        elif action[b, i] == 4 and pos[b, i, 0] == goal[b, i, 0] and pos[b, i, 1] == goal[b, i, 1]:
            c = stay
        else:
            c = move
        reward[b, i, 0] = c
        reward[b, i, 1] = -share
    deviation[b, 0] = total
    all_on[b, 0] = done


@njit(cache=True)
def _observe_env(b, static, pos, goal, action, fov, obs, rel, mean):  # pragma: no cover
    M = pos.shape[1]
    p = fov // 2
    for i in range(M):
        r0 = pos[b, i, 0]
        c0 = pos[b, i, 1]
        for dr in range(fov):
            for dc in range(fov):
                s = static[b, i, r0 + dr, c0 + dc]  # bit 4 obstacle, bits 0-3 directions
                obs[b, i, 0, dr, dc] = 0
                obs[b, i, 1, dr, dc] = (s >> 4) & 1
                obs[b, i, 2, dr, dc] = s & 1
                obs[b, i, 3, dr, dc] = (s >> 1) & 1
                obs[b, i, 4, dr, dc] = (s >> 2) & 1
                obs[b, i, 5, dr, dc] = (s >> 3) & 1
        for k in range(5):
            mean[b, i, k] = 0.0
        count = 0
        for m in range(M):
            dr = pos[b, m, 0] - r0
            dc = pos[b, m, 1] - c0
            rel[b, i, m, 0] = dr
            rel[b, i, m, 1] = dc
            rel[b, i, m, 2] = goal[b, m, 0] - goal[b, i, 0]
            rel[b, i, m, 3] = goal[b, m, 1] - goal[b, i, 1]
            if m != i and -p <= dr <= p and -p <= dc <= p:
                obs[b, i, 0, dr + p, dc + p] = 1
                if action[b, m] >= 0:
                    mean[b, i, action[b, m]] += 1.0
                    count += 1
        if count > 0:
            for k in range(5):
                mean[b, i, k] /= count


@njit(parallel=True, cache=True)
def resolve_kernel(grid, pos, action, new, collided):  # pragma: no cover
    """Resolve the moves of every env.

    ``grid [B,H,W] bool, pos [B,M,2], action [B,M]`` int64 indices in ``0..4`` (validated by
    the caller) -> ``new [B,M,2]``, ``collided [B,M]``.
    """
    lose = np.empty(action.shape, np.bool_)
    for b in prange(grid.shape[0]):
        _resolve_env(b, grid, pos, action, new, collided, lose)


@njit(parallel=True, cache=True)
def reward_kernel(
    pos, goal, action, collided, move, hit, stay, arrive, reward, deviation, all_on
):  # pragma: no cover
    """Rewards ``(c, -F^i)`` ``[B,M,2]``, ``F(t)`` ``[B,1]`` and the all-on-goal flag ``[B,1]``.

    ``F^i`` uses the lower median of ``p - g`` per coordinate, as ``maif.metrics``;
    ``move`` / ``hit`` / ``stay`` / ``arrive`` are the reward constants.
    """
    diff = np.empty((pos.shape[0], 2, pos.shape[1]), np.int64)
    for b in prange(pos.shape[0]):
        _reward_env(
            b, pos, goal, action, collided, move, hit, stay, arrive, reward, deviation, all_on, diff
        )


@njit(parallel=True, cache=True)
def observe_kernel(static, pos, goal, action, fov, obs, rel, mean):  # pragma: no cover
    """Observation, message and mean action of every agent.

    Args:
        static: ``[B, M, H + 2p, W + 2p]`` uint8 bit map of ``observation.static_layers``.
        pos, goal: ``[B, M, 2]`` int64.
        action: ``[B, M]`` int64 actions just taken, or ``-1`` (reset: mean action zero).
        fov: odd field of view; ``p = fov // 2``.
        obs: out ``[B, M, 6, fov, fov]`` uint8; rel: out ``[B, M, M, 4]`` float32;
        mean: out ``[B, M, 5]`` float32.
    """
    for b in prange(pos.shape[0]):
        _observe_env(b, static, pos, goal, action, fov, obs, rel, mean)


@njit(parallel=True, cache=True)
def step_kernel(
    grid,
    static,
    pos,
    goal,
    action,
    fov,
    move,
    hit,
    stay,
    arrive,
    new,
    collided,
    reward,
    deviation,
    all_on,
    obs,
    rel,
    mean,
    step_count,
    max_steps,
    flags,
    agent_flags,
):  # pragma: no cover
    """``resolve_kernel``, ``reward_kernel`` and ``observe_kernel`` fused, env by env, for envs
    without a formation switch; also advances ``step_count [B]`` and writes the episode flags:
    ``flags [3, B, 1]`` (done, terminated, truncated at ``max_steps``) and their per-agent copies
    ``agent_flags [3, B, M, 1]`` (done, terminated, truncated)."""
    lose = np.empty(action.shape, np.bool_)
    diff = np.empty((pos.shape[0], 2, pos.shape[1]), np.int64)
    for b in prange(pos.shape[0]):
        _resolve_env(b, grid, pos, action, new, collided, lose)
        _reward_env(
            b, new, goal, action, collided, move, hit, stay, arrive, reward, deviation, all_on, diff
        )
        _observe_env(b, static, new, goal, action, fov, obs, rel, mean)
        step_count[b] += 1
        term = all_on[b, 0]
        trunc = step_count[b] >= max_steps and not term
        flags[0, b, 0] = term or trunc
        flags[1, b, 0] = term
        flags[2, b, 0] = trunc
        for i in range(pos.shape[1]):
            agent_flags[0, b, i, 0] = term or trunc
            agent_flags[1, b, i, 0] = term
            agent_flags[2, b, i, 0] = trunc
