"""Bad MAiFEnv arguments and masks give one-paragraph ValueErrors that name the argument, the
value and what is accepted (issue 10, item 11, env parts)."""

from __future__ import annotations

import pytest
import torch

from maif.envs import InstanceGenerator, MAiFEnv, instances_from_maps


def gen():
    return InstanceGenerator(12, 3, 4, seed=0)


@pytest.mark.parametrize("value", [-3, 0, 2.5, True, "4"])
def test_bad_num_agents(value):
    with pytest.raises(ValueError) as info:
        MAiFEnv(generator=gen(), batch_size=[2], num_agents=value)
    msg = str(info.value)
    assert f"num_agents={value!r}" in msg and "int >= 1" in msg and "\n" not in msg


def test_num_agents_must_fit_the_generator_and_the_instance_set():
    with pytest.raises(
        ValueError, match=r"num_agents=6 is outside the generator's agent counts 4\.\.4"
    ):
        MAiFEnv(generator=gen(), num_agents=6)
    ranged = InstanceGenerator(12, 3, (2, 5), seed=0)
    with pytest.raises(ValueError, match=r"agent counts 2\.\.5"):
        MAiFEnv(generator=ranged, num_agents=9)
    assert MAiFEnv(generator=ranged, num_agents=5).n_agents == 5
    with pytest.raises(ValueError, match="num_agents=3 disagrees with the instance set"):
        MAiFEnv(instances=instances_from_maps("ab.\nAB."), num_agents=3)


@pytest.mark.parametrize("value", [99, 25])
def test_field_of_view_larger_than_the_map(value):
    with pytest.raises(ValueError) as info:
        MAiFEnv(generator=gen(), fov=value)
    msg = str(info.value)
    assert f"fov={value}" in msg and "odd int in 3..23" in msg and "12x12" in msg
    assert MAiFEnv(generator=gen(), fov=23).fov == 23  # the whole map from every cell
    assert MAiFEnv(instances=instances_from_maps("aA"), fov=9).fov == 9  # the default always


@pytest.mark.parametrize("value", [8, 1, 9.0, True])
def test_field_of_view_must_be_an_odd_int(value):
    with pytest.raises(ValueError, match=rf"fov={value!r} is not a valid field of view.*odd int"):
        MAiFEnv(generator=gen(), fov=value)


@pytest.mark.parametrize("value", [2.5, 0, -1, "256", True])
def test_bad_max_steps(value):
    with pytest.raises(ValueError) as info:
        MAiFEnv(generator=gen(), max_steps=value)
    msg = str(info.value)
    assert f"max_steps={value!r}" in msg and "int >= 1" in msg


def test_bad_categorical_actions_flag():
    with pytest.raises(ValueError, match="categorical_actions='yes' must be a bool"):
        MAiFEnv(generator=gen(), categorical_actions="yes")


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("key", ["_reset", "_step"])
def test_masks_must_be_bool_env_masks(backend, key):
    env = MAiFEnv(generator=gen(), batch_size=[3], backend=backend, seed=0)
    td = env.reset()
    td.set(("agents", "action"), env.full_action_spec.rand()["agents", "action"])
    position = env.position.clone()
    act = env.reset if key == "_reset" else env.step
    for mask, what in [
        (torch.tensor([[1], [0], [1]]), "torch.int64 of shape [3, 1]"),  # read as env indices
        (torch.tensor([[-6], [0], [1]]), "torch.int64 of shape [3, 1]"),
        (torch.ones(3, 2, dtype=torch.bool), "torch.bool of shape [3, 2]"),
    ]:
        with pytest.raises(ValueError) as info:
            act(td.clone().set(key, mask))
        msg = str(info.value)
        assert f"'{key}' must be a bool mask of shape [3, 1]" in msg and what in msg
    assert (env.position == position).all() and env.step_count.tolist() == [0, 0, 0]
