"""A mock ``MAiFEnv`` with exactly the keys of DESIGN §3 (random dynamics)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase


def agents_td(B: int, M: int) -> TensorDict:
    rel = torch.randint(-6, 7, (B, M, M, 4)).float()
    rel = torch.where(torch.eye(M, dtype=torch.bool)[None, :, :, None], 0.0, rel)
    return TensorDict(
        {
            "observation": torch.randint(0, 2, (B, M, 6, 9, 9), dtype=torch.uint8),
            "relative_position": rel,
            "mean_action": torch.zeros(B, M, 5),
        },
        [B, M],
    )


class MockMAiFEnv(EnvBase):
    """``B`` parallel teams of ``M`` agents; terminates at random, truncates at ``max_steps``."""

    def __init__(self, B: int = 2, M: int = 3, max_steps: int = 5) -> None:
        super().__init__(batch_size=torch.Size([B]))
        self.M, self.max_steps = M, max_steps
        self.observation_spec = Composite(
            agents=Composite(
                observation=Bounded(0, 1, shape=(B, M, 6, 9, 9), dtype=torch.uint8),
                relative_position=Unbounded(shape=(B, M, M, 4)),
                mean_action=Unbounded(shape=(B, M, 5)),
                shape=(B, M),
            ),
            preference=Bounded(0.0, 1.0, shape=(B, 2)),
            shape=(B,),
        )
        self.action_spec = Composite(
            agents=Composite(action=OneHot(5, shape=(B, M, 5)), shape=(B, M)), shape=(B,)
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded(shape=(B, M, 2)), shape=(B, M)), shape=(B,)
        )
        flag = Categorical(2, shape=(B, 1), dtype=torch.bool)
        aflag = Categorical(2, shape=(B, M, 1), dtype=torch.bool)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            agents=Composite(done=aflag.clone(), terminated=aflag.clone(), shape=(B, M)),
            shape=(B,),
        )
        self._t = torch.zeros(B, dtype=torch.long)
        self._pref = torch.zeros(B, 2)

    def _set_seed(self, seed: int | None) -> None:
        torch.manual_seed(seed or 0)

    def _flags(self, terminated: torch.Tensor, truncated: torch.Tensor) -> dict:
        B, M = self.batch_size[0], self.M
        done = terminated | truncated
        return {
            "done": done,
            "terminated": terminated,
            "truncated": truncated,
            ("agents", "done"): done.unsqueeze(-2).expand(B, M, 1).clone(),
            ("agents", "terminated"): terminated.unsqueeze(-2).expand(B, M, 1).clone(),
        }

    def _reset(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        B = self.batch_size[0]
        mask = torch.ones(B, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(B)
        lam = torch.rand(B)
        self._pref = torch.where(mask[:, None], torch.stack([lam, 1 - lam], -1), self._pref)
        self._t = torch.where(mask, 0, self._t)
        out = TensorDict({"agents": agents_td(B, self.M), "preference": self._pref.clone()}, [B])
        zeros = torch.zeros(B, 1, dtype=torch.bool)
        for k, v in self._flags(zeros, zeros).items():
            out[k] = v
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        B, M = self.batch_size[0], self.M
        action = tensordict["agents", "action"]
        assert action.shape == (B, M, 5) and bool((action.sum(-1) == 1).all())
        self._t = self._t + 1
        terminated = torch.rand(B, 1) < 0.1
        truncated = (self._t >= self.max_steps).unsqueeze(-1) & ~terminated
        out = TensorDict({"agents": agents_td(B, M), "preference": self._pref.clone()}, [B])
        out["agents", "mean_action"] = action.float().mean(-2, keepdim=True).expand(B, M, 5)
        out["agents", "reward"] = torch.randn(B, M, 2)
        for k, v in self._flags(terminated, truncated).items():
            out[k] = v
        return out
