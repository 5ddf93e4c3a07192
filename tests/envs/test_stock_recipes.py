"""The README's stock TorchRL recipes on MAiFEnv (issue 13, items 5 and 6): ``LineariseRewards``
for stock value estimators, ``DTypeCastTransform`` / ``FlattenObservation`` for stock networks."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import (
    Compose,
    DTypeCastTransform,
    FlattenObservation,
    LineariseRewards,
    ToTensorImage,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs, step_mdp
from torchrl.objectives.value import TD0Estimator

from maif.envs import InstanceGenerator, MAiFEnv

OBS, REWARD = ("agents", "observation"), ("agents", "reward")


def _env(B=2, max_steps=256):
    insts = InstanceGenerator(map_size=12, formation_size=3, num_agents=3, seed=0).sample(4)
    return MAiFEnv(instances=insts, batch_size=[B], max_steps=max_steps)


def _actions(B, T, M=3):
    g = torch.Generator().manual_seed(1)
    a = torch.randint(0, 5, (T, B, M), generator=g)
    return torch.nn.functional.one_hot(a, 5).to(torch.int64)


def _play(env, actions):
    """Step ``env`` through fixed joint actions; returns the stacked ``"next"`` entries."""
    td, out = env.reset(), []
    for a in actions:
        td["agents", "action"] = a.to(env.full_action_spec["agents", "action"].dtype)
        td = env.step(td)
        out.append(td["next"].clone())
        td = step_mdp(td)
    return torch.stack(out, 1)


def _td0(value_key=("agents", "state_value")):
    value = TensorDictModule(
        lambda obs: obs.float().flatten(-3).mean(-1, keepdim=True), in_keys=[OBS],
        out_keys=[value_key],
    )  # fmt: skip
    est = TD0Estimator(gamma=0.9, value_network=value)
    est.set_keys(
        reward=REWARD,
        done=("agents", "done"),
        terminated=("agents", "terminated"),
        value=value_key,
    )
    return est


@pytest.mark.parametrize("lam", [0.0, 0.3, 1.0])
def test_linearise_rewards_scalarises_the_vector_reward(lam):
    def make():
        return TransformedEnv(_env(), LineariseRewards(in_keys=[REWARD], weights=[lam, 1 - lam]))

    check_env_specs(make())
    env = make()
    assert env.full_reward_spec[REWARD].shape == (2, 3, 1)
    actions = _actions(2, 6)
    raw = _play(_env(), actions)[REWARD]  # [B, T, M, 2]
    scalar = _play(env, actions)[REWARD]  # [B, T, M, 1]
    assert scalar.shape == (2, 6, 3, 1)
    torch.testing.assert_close(scalar[..., 0], lam * raw[..., 0] + (1 - lam) * raw[..., 1])


def test_stock_value_estimator_needs_the_scalar_reward():
    td = _env().rollout(4)
    with pytest.raises(RuntimeError, match="must share a unique shape"):
        _td0()(td.clone())  # the [B, T, M, 2] vector reward against a [B, T, M, 1] value
    env = TransformedEnv(_env(), LineariseRewards(in_keys=[REWARD], weights=[0.5, 0.5]))
    out = _td0()(env.rollout(4))
    assert out["advantage"].shape == (2, 4, 3, 1)
    assert torch.isfinite(out["value_target"]).all()


def _observation_recipe(flatten: bool):
    ts = [DTypeCastTransform(torch.uint8, torch.float32, in_keys=[OBS])]
    if flatten:
        ts.append(FlattenObservation(-3, -1, in_keys=[OBS]))
    return Compose(*ts)


@pytest.mark.parametrize("flatten", [False, True])
def test_observation_recipe_gives_float_zero_one_channels(flatten):
    check_env_specs(TransformedEnv(_env(), _observation_recipe(flatten)))
    env = TransformedEnv(_env(), _observation_recipe(flatten))
    shape = (6 * 9 * 9,) if flatten else (6, 9, 9)
    spec = env.full_observation_spec[OBS]
    assert spec.dtype == torch.float32 and spec.shape == (2, 3, *shape)
    actions = _actions(2, 5)
    raw = _play(_env(), actions)[OBS]  # uint8 [B, T, M, 6, 9, 9]
    obs = _play(env, actions)[OBS]
    assert obs.dtype == torch.float32 and obs.shape == (2, 5, 3, *shape)
    assert set(obs.unique().tolist()) == {0.0, 1.0}  # the 0/1 channels stay 0/1
    torch.testing.assert_close(obs, raw.float().reshape(obs.shape))


def test_to_tensor_image_is_not_the_recipe():
    """The README's warning: ``ToTensorImage(from_int=True)`` reads the 0/1 channels as pixel
    intensities (divides them by 255) and moves the last dim to the channels."""
    env = TransformedEnv(_env(), ToTensorImage(from_int=True, in_keys=[OBS]))
    obs = env.rollout(2)[OBS]
    assert obs.max().item() == pytest.approx(1 / 255)
    assert obs.shape[-3:] == (9, 6, 9)
