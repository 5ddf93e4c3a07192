"""Tests of the Gymnasium view ``maif/MAiF-v0``."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import maif.envs.gym_view as gym_view
from maif.data import make_instance_set
from maif.envs.grid import parse_map
from maif.envs.gym_view import ENV_ID, MAiFGymEnv, register_envs

SMALL = {"map_size": 16, "formation_size": 4, "num_agents": 3}


def _corridor_set():
    inst = parse_map(
        """
        ba...BA
        #######
        """
    )
    return make_instance_set(**inst)


def test_registered_on_import_and_idempotent():
    assert ENV_ID in gym.registry
    register_envs()
    register_envs()
    env = gym.make(ENV_ID, **SMALL)
    assert isinstance(env.unwrapped, MAiFGymEnv)
    # the module:id form that needs no prior import
    env2 = gym.make("maif.envs.gym_view:maif/MAiF-v0", **SMALL)
    assert isinstance(env2.unwrapped, MAiFGymEnv)


def test_check_env_passes():
    env = gym.make(ENV_ID, render_mode="rgb_array", **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # vector reward: expected
        check_env(env.unwrapped)


def test_check_env_instance_set():
    env = gym.make(ENV_ID, instances=_corridor_set(), render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped)


def test_spaces_and_shapes():
    env = MAiFGymEnv(**SMALL, fov=5)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    assert obs["observation"].shape == (3, 6, 5, 5) and obs["observation"].dtype == np.uint8
    assert obs["relative_position"].shape == (3, 3, 4)
    assert obs["mean_action"].shape == (3, 5)
    assert env.action_space == gym.spaces.MultiDiscrete([5, 5, 5])
    assert env.reward_space.shape == (2,) and env.reward_dim == 2
    assert info["positions"].shape == (3, 2) and info["formation_deviation"] == 0.0
    assert info["instance_index"] == -1
    _, reward, terminated, truncated, info = env.step(np.array([4, 4, 4]))
    assert reward.shape == (2,) and reward.dtype == np.float32
    assert reward in env.reward_space
    assert isinstance(terminated, bool) and isinstance(truncated, bool)


def test_reset_reproducible():
    a, b = MAiFGymEnv(**SMALL), MAiFGymEnv(**SMALL)
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    np.testing.assert_array_equal(ia["positions"], ib["positions"])
    np.testing.assert_array_equal(oa["observation"], ob["observation"])
    # unseeded resets continue the seeded stream
    np.testing.assert_array_equal(a.reset()[1]["positions"], b.reset()[1]["positions"])
    other = a.reset(seed=8)[0]["observation"]
    assert not np.array_equal(other, oa["observation"])


def test_scripted_corridor_rewards_and_termination():
    """Agent a leads b along a corridor (POGEMA-style scripted test with exact rewards)."""
    env = MAiFGymEnv(instances=_corridor_set(), max_steps=10)
    _, info = env.reset(seed=0, options={"index": 0})
    np.testing.assert_array_equal(info["positions"], [[0, 1], [0, 0]])
    np.testing.assert_array_equal(info["goals"], [[0, 6], [0, 5]])
    assert info["formation_deviation"] == 0.0
    # b follows into the cell a vacates: legal, no collision, formation kept
    _, r, term, trunc, info = env.step([3, 3])
    np.testing.assert_array_equal(info["positions"], [[0, 2], [0, 1]])
    np.testing.assert_allclose(r, [2 * -0.075, 0.0])
    # a moves, b waits off its goal: p - g cols are -3, -4 -> lower median -4 -> F = 1
    _, r, term, trunc, info = env.step([3, 4])
    np.testing.assert_allclose(r, [2 * -0.075, -1.0])
    assert info["formation_deviation"] == 1.0 and not term and not trunc
    for _ in range(3):
        _, r, term, trunc, info = env.step([3, 3])
    np.testing.assert_array_equal(info["positions"], [[0, 6], [0, 4]])
    assert not term
    _, r, term, trunc, info = env.step([4, 3])  # all on goal: +3 each
    np.testing.assert_array_equal(info["positions"], [[0, 6], [0, 5]])
    assert term and not trunc and info["step"] == 6
    np.testing.assert_allclose(r, [2 * 3.0, 0.0])


def test_truncation_at_max_steps():
    env = MAiFGymEnv(**SMALL, max_steps=3)
    env.reset(seed=0)
    flags = [env.step([4, 4, 4])[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_collision_reward_counts_agent():
    env = MAiFGymEnv(instances=_corridor_set())
    env.reset(seed=0)
    _, r, *_ = env.step([1, 4])  # agent 0 moves into the wall below: collided
    np.testing.assert_allclose(r[0], -0.5 - 0.075)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ([0, 1], r"shape \(3,\)"),
        ([[0, 1, 2]], r"shape \(3,\)"),
        ([0, 5, 1], "agent 1"),
        ([0, 1, -1], "agent 2"),
        ([0.5, 1, 1], "integers"),
    ],
)
def test_bad_actions_raise(action, match):
    env = MAiFGymEnv(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_bad_arguments():
    with pytest.raises(ValueError, match="render_mode"):
        MAiFGymEnv(**SMALL, render_mode="human")
    env = MAiFGymEnv(instances=_corridor_set())
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"index": 3})
    with pytest.raises(RuntimeError, match="reset"):
        MAiFGymEnv(**SMALL).step([4, 4, 4])


def test_render_and_dynamic():
    env = MAiFGymEnv(**SMALL, dynamic=True, switch_step=2, render_mode="rgb_array")
    _, info0 = env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (16 * 16 + 14, 16 * 16, 3) and frame.dtype == np.uint8
    for _ in range(2):
        *_, info = env.step([4, 4, 4])
    assert not np.array_equal(info["goals"], info0["goals"])  # switched at step 2
    with pytest.warns(UserWarning, match="render_mode"):
        assert MAiFGymEnv(**SMALL).render() is None


def test_mo_gymnasium_linear_reward():
    mo = pytest.importorskip("mo_gymnasium")
    env = mo.wrappers.LinearReward(MAiFGymEnv(**SMALL), weight=np.array([0.5, 0.5]))
    env.reset(seed=0)
    _, r, *_, info = env.step([4, 4, 4])
    assert np.isscalar(r) or np.ndim(r) == 0
    np.testing.assert_allclose(info["vector_reward"].dot([0.5, 0.5]), r)


def test_instance_dir(tmp_path):
    from maif.data import save_instances

    save_instances(_corridor_set(), tmp_path / "set")
    env = MAiFGymEnv(instances=str(tmp_path / "set"))
    obs, info = env.reset(seed=0)
    assert info["instance_index"] == 0
    assert torch.equal(torch.as_tensor(info["positions"]), torch.tensor([[0, 1], [0, 0]]))
    assert gym_view.MAiFGymEnv is MAiFGymEnv
