"""``MAiFEnv``: a batched Moving-Agents-in-Formation environment for TorchRL (DESIGN §1, §3).

Batch ``[B]`` of environments, each with a group ``"agents"`` of ``M`` agents (batch
``[B, M]``). Two modes:

* **instance set** — ``MAiFEnv(instances=td_or_dir, batch_size=[B])``: at the first reset env
  ``b`` takes instance ``b``; each later reset of an env takes the next instance not yet used,
  wrapping around. :attr:`MAiFEnv.instance_index` says which instance each env is playing.
* **sampled** — ``MAiFEnv(generator=InstanceGenerator(...), batch_size=[B])``: every reset
  draws fresh instances from the generator.

Partial resets go through ``"_reset"`` (a ``[B, 1]`` mask), as TorchRL's collectors send them.
The environment never reads ``"preference"``; :class:`maif.envs.PreferenceTransform` writes it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from maif.data.instances import load_instances, validate_instances
from maif.envs.dynamics import WAIT, resolve_moves
from maif.envs.generator import InstanceGenerator
from maif.envs.observation import (
    NUM_CHANNELS,
    field_of_view,
    mean_actions,
    occupancy,
    offsets,
    static_layers_and_distance,
)
from maif.metrics import formation_shares

try:  # compiled CPU step (optional dependency numba: the "fast" / "dev" extras)
    from maif.envs._numba_step import observe_kernel, resolve_kernel, reward_kernel, step_kernel
except ImportError:  # pragma: no cover - exercised where numba is missing
    observe_kernel = resolve_kernel = reward_kernel = step_kernel = None

__all__ = ["MAiFEnv", "REWARD_MOVE", "REWARD_COLLISION", "REWARD_GOAL", "REWARD_STAY_ON_GOAL"]

logger = logging.getLogger(__name__)

REWARD_MOVE = -0.075
REWARD_COLLISION = -0.5
REWARD_GOAL = 3.0
REWARD_STAY_ON_GOAL = 0.0
_NO_SWITCH = 0  # switch_step of an env without a switch: never reached, never pending


class MAiFEnv(EnvBase):
    """Batched MAiF environment.

    Args:
        instances: an instance set (``TensorDict [N]``) or a directory written by
            :func:`maif.data.save_instances`. Exclusive with ``generator``.
        generator: an :class:`~maif.envs.InstanceGenerator` with a fixed agent count (or pass
            ``num_agents``).
        batch_size: ``[B]`` (or an int).
        num_agents: agent count in sampled mode when the generator has a range.
        fov: odd field-of-view size ``L >= 3`` (default 9).
        max_steps: truncation horizon (default 256).
        device: where the state and the tensordicts live.
        seed: optional seed (see :meth:`set_seed`).
        backend: ``"torch"`` (vectorised tensor code, any device), ``"numba"`` (compiled CPU
            kernels, several times faster) or ``"auto"`` (numba on CPU when installed). Both
            give identical episodes.

    Example:
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> env = MAiFEnv(generator=InstanceGenerator(16, 4, 5, seed=0), batch_size=[2])
        >>> td = env.rollout(3)
        >>> td["agents", "observation"].shape, td["next", "agents", "reward"].shape
        (torch.Size([2, 3, 5, 6, 9, 9]), torch.Size([2, 3, 5, 2]))
    """

    batch_locked = True

    def __init__(
        self,
        instances: TensorDictBase | str | Path | None = None,
        *,
        generator: InstanceGenerator | None = None,
        batch_size: torch.Size | list[int] | int = (1,),
        num_agents: int | None = None,
        fov: int = 9,
        max_steps: int = 256,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        backend: Literal["auto", "torch", "numba"] = "auto",
    ) -> None:
        if isinstance(batch_size, int):
            batch_size = [batch_size]
        batch_size = torch.Size(batch_size)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"batch_size must be [B] with B >= 1, got {list(batch_size)}")
        if (instances is None) == (generator is None):
            raise ValueError("give exactly one of instances= (a set or directory) or generator=")
        if not isinstance(fov, int) or fov < 3 or fov % 2 == 0:
            raise ValueError(f"field of view must be an odd int >= 3, got {fov!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if backend not in ("auto", "torch", "numba"):
            raise ValueError(f"backend must be 'auto', 'torch' or 'numba', got {backend!r}")
        super().__init__(device=device, batch_size=batch_size)
        cpu = self.device.type == "cpu"
        if backend == "numba" and (not cpu or resolve_kernel is None):
            raise ValueError(
                "backend='numba' needs a CPU env and numba installed (pip install 'maif[fast]')"
            )
        #: whether steps run the compiled kernels (CPU) or the tensor code (any device)
        self._numba = backend == "numba" or (
            backend == "auto" and cpu and resolve_kernel is not None
        )
        self.fov = fov
        self.max_steps = int(max_steps)
        self._pad = fov // 2
        self.generator = generator
        if instances is not None:
            if isinstance(instances, (str, Path)):
                instances = load_instances(instances)
            else:
                validate_instances(instances)
            self.instances = instances.to(self.device)
            self.num_agents = int(self.instances["starts"].shape[1])
            self.H, self.W = self.instances["grid"].shape[-2:]
            self.dynamic = "goals_switch" in self.instances.keys()
            self._cursor: int | None = None
        else:
            M = num_agents if num_agents is not None else generator.num_agents
            if not isinstance(M, int):
                raise ValueError(
                    f"the generator samples agent counts in {generator.num_agents}; a batched "
                    "env needs one: pass num_agents="
                )
            self.instances = None
            self.num_agents = M
            self.H = self.W = generator.max_map_size
            self.dynamic = generator.dynamic
        self._make_specs()
        self._alloc_state()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, M, L, dev = self.batch_size[0], self.num_agents, self.fov, self.device
        bm = (B, M)
        self.observation_spec = Composite(
            agents=Composite(
                observation=Bounded(0, 1, (*bm, NUM_CHANNELS, L, L), dtype=torch.uint8, device=dev),
                relative_position=Unbounded((*bm, M, 4), dtype=torch.float32, device=dev),
                mean_action=Bounded(0.0, 1.0, (*bm, 5), dtype=torch.float32, device=dev),
                position=Unbounded((*bm, 2), dtype=torch.int64, device=dev),
                goal=Unbounded((*bm, 2), dtype=torch.int64, device=dev),
                goal_distance=Unbounded((*bm, 1), dtype=torch.float32, device=dev),
                shape=bm,
                device=dev,
            ),
            formation_deviation=Unbounded((B, 1), dtype=torch.float32, device=dev),
            shape=(B,),
            device=dev,
        )
        self.action_spec = Composite(
            agents=Composite(action=OneHot(5, (*bm, 5), device=dev), shape=bm, device=dev),
            shape=(B,),
            device=dev,
        )
        self.reward_spec = Composite(
            agents=Composite(
                reward=Unbounded((*bm, 2), dtype=torch.float32, device=dev), shape=bm, device=dev
            ),
            shape=(B,),
            device=dev,
        )

        def flag(*shape):
            return Categorical(2, (*shape, 1), dtype=torch.bool, device=dev)

        self.done_spec = Composite(
            done=flag(B),
            terminated=flag(B),
            truncated=flag(B),
            agents=Composite(done=flag(*bm), terminated=flag(*bm), shape=bm, device=dev),
            shape=(B,),
            device=dev,
        )

    def _alloc_state(self) -> None:
        B, M, dev = self.batch_size[0], self.num_agents, self.device
        p = self._pad
        self.grid = torch.ones(B, self.H, self.W, dtype=torch.bool, device=dev)
        self.position = torch.zeros(B, M, 2, dtype=torch.int64, device=dev)
        self.goal = torch.zeros(B, M, 2, dtype=torch.int64, device=dev)
        self.goals_switch = torch.zeros(B, M, 2, dtype=torch.int64, device=dev)
        self.switch_step = torch.full((B,), _NO_SWITCH, dtype=torch.int64, device=dev)
        self.step_count = torch.zeros(B, dtype=torch.int64, device=dev)
        self._static = torch.zeros(
            B, M, self.H + 2 * p, self.W + 2 * p, dtype=torch.uint8, device=dev
        )
        #: actions of the last step, -1 after a reset (no mean action yet)
        self._last_action = torch.full((B, M), -1, dtype=torch.int64, device=dev)
        self._goal_offsets = torch.zeros(B, M, M, 2, dtype=torch.float32, device=dev)
        #: BFS distance maps to the current goals, from the BFS of the direction channels
        self._distance = torch.zeros(B, M, self.H, self.W, dtype=torch.int32, device=dev)
        #: index of the instance each env plays (instance-set mode; -1 when sampled)
        self.instance_index = torch.full((B,), -1, dtype=torch.int64, device=dev)

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        if self.generator is not None:
            self.generator.manual_seed(seed)

    def rewind(self) -> None:
        """Instance-set mode: make the next reset start again from instance 0."""
        self._cursor = None

    # ------------------------------------------------------------------ reset
    def _next_instances(self, envs: torch.Tensor) -> TensorDictBase:
        k = int(envs.numel())
        if self.instances is not None:
            N = self.instances.shape[0]
            if self._cursor is None:
                ids = envs % N
                self._cursor = int(self.batch_size[0])
            else:
                ids = torch.arange(self._cursor, self._cursor + k, device=self.device) % N
                self._cursor += k
            self.instance_index[envs] = ids
            return self.instances[ids]
        td = self.generator.sample(k, num_agents=self.num_agents).to(self.device)
        h, w = td["grid"].shape[-2:]
        if (h, w) != (self.H, self.W):
            grid = torch.ones(k, self.H, self.W, dtype=torch.bool, device=self.device)
            grid[:, :h, :w] = td["grid"]
            td.set("grid", grid)  # padding with obstacles changes nothing
        return td

    def _load(self, envs: torch.Tensor, inst: TensorDictBase) -> None:
        p = self._pad
        self.grid[envs] = inst["grid"]
        # copy on write: earlier observations share these tensors (handed out without a clone)
        self.position = self.position.clone()
        self.position[envs] = inst["starts"]
        self.goal = self.goal.clone()
        self.goal[envs] = inst["goals"]
        if "goals_switch" in inst.keys():
            self.goals_switch[envs] = inst["goals_switch"]
            self.switch_step[envs] = inst["switch_step"]
        else:
            self.switch_step[envs] = _NO_SWITCH
        self.step_count[envs] = 0
        self._last_action[envs] = -1
        self._static[envs], self._distance[envs] = static_layers_and_distance(
            inst["grid"], inst["goals"], p
        )
        self._goal_offsets[envs] = offsets(inst["goals"])

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            if mask is None:
                agent_mask = tensordict.get(("agents", "_reset"), None)
                if agent_mask is not None:
                    mask = agent_mask.reshape(B, -1).any(-1)
        if mask is None:
            envs = torch.arange(B, device=self.device)
        else:
            envs = mask.reshape(B).nonzero().squeeze(-1)
        if envs.numel():
            self._load(envs, self._next_instances(envs))
        zeros = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        flags = torch.zeros(B, self.num_agents, 1, dtype=torch.bool, device=self.device)
        out = self._observe(
            root={"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()},
            agents={"done": flags, "terminated": flags.clone()},
        )
        return out

    # ------------------------------------------------------------------ step
    def _action_index(self, tensordict: TensorDictBase) -> torch.Tensor:
        action = tensordict.get(("agents", "action"), None)
        if action is None:
            raise ValueError("the step tensordict has no ('agents', 'action') entry")
        shape = (self.batch_size[0], self.num_agents, 5)
        if tuple(action.shape) != shape:
            raise ValueError(
                f"('agents', 'action') must be one-hot of shape {list(shape)}, got "
                f"{list(action.shape)}"
            )
        bad = action.to(torch.int64).sum(-1) != 1
        if bool(bad.any()):
            b, i = bad.nonzero()[0].tolist()
            raise ValueError(f"action of agent {i} in env {b} is not one-hot: {action[b, i]}")
        return action.to(torch.int64).argmax(-1)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._numba and not self.dynamic:  # goals cannot change: one fused kernel
            return self._step_fused(tensordict)
        if self._numba:
            a, new, collided = self._resolve_numba(tensordict)
        else:
            a = self._action_index(tensordict)
            new, collided = resolve_moves(self.grid, self.position, a)
        self.position = new
        self._last_action = a
        self.step_count += 1
        if self.dynamic:
            self._maybe_switch()
        if self._numba:
            B, M = self.batch_size[0], self.num_agents
            reward = torch.empty(B, M, 2)
            deviation = torch.empty(B, 1)
            all_on_goal = torch.empty(B, 1, dtype=torch.bool)
            reward_kernel(
                new.numpy(),
                self.goal.numpy(),
                a.numpy(),
                collided.numpy(),
                REWARD_MOVE,
                REWARD_COLLISION,
                REWARD_STAY_ON_GOAL,
                REWARD_GOAL,
                reward.numpy(),
                deviation.numpy(),
                all_on_goal.numpy(),
            )
        else:
            on_goal = (new == self.goal).all(-1)  # [B, M]
            all_on_goal = on_goal.all(-1, keepdim=True)  # [B, 1]
            c = torch.full(on_goal.shape, REWARD_MOVE, device=self.device)
            c = c.masked_fill((a == WAIT) & on_goal, REWARD_STAY_ON_GOAL)
            c = c.masked_fill(collided, REWARD_COLLISION)
            c = torch.where(all_on_goal, torch.full_like(c, REWARD_GOAL), c)
            shares = formation_shares(new, self.goal)
            reward = torch.stack([c, -shares], dim=-1)
            deviation = shares.sum(-1, keepdim=True)

        pending = (self.step_count < self.switch_step)[:, None]
        terminated = all_on_goal & ~pending
        truncated = (self.step_count >= self.max_steps)[:, None] & ~terminated
        done = terminated | truncated
        M = self.num_agents
        return self._observe(
            deviation,
            root={"done": done, "terminated": terminated, "truncated": truncated},
            agents={
                "reward": reward,
                "done": done[:, None].expand(-1, M, 1).clone(),
                "terminated": terminated[:, None].expand(-1, M, 1).clone(),
            },
        )

    def _step_proc_data(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        """``_step`` already writes every reward and done key with its spec's shape, so
        TorchRL's completion pass (reshapes, missing done keys) has nothing to do; it still runs
        when ``run_type_checks`` is on."""
        if self.run_type_checks:
            return super()._step_proc_data(next_tensordict)
        return next_tensordict

    def _maybe_switch(self) -> None:
        now = (self.step_count == self.switch_step).nonzero().squeeze(-1)
        if now.numel() == 0:
            return
        self.goal = self.goal.clone()  # copy on write, as in _load
        self.goal[now] = self.goals_switch[now]
        self._static[now], self._distance[now] = static_layers_and_distance(
            self.grid[now], self.goal[now], self._pad
        )
        self._goal_offsets[now] = offsets(self.goal[now])

    # ------------------------------------------------------------------ observation
    def _onehot(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The step's action and a uint8 view of it, after checking its shape."""
        action = tensordict.get(("agents", "action"), None)
        if action is None:
            raise ValueError("the step tensordict has no ('agents', 'action') entry")
        B, M = self.batch_size[0], self.num_agents
        if tuple(action.shape) != (B, M, 5):
            raise ValueError(
                f"('agents', 'action') must be one-hot of shape {[B, M, 5]}, got "
                f"{list(action.shape)}"
            )
        onehot = action.view(torch.uint8) if action.dtype == torch.bool else action.to(torch.uint8)
        return action, onehot.contiguous()

    @staticmethod
    def _raise_bad(bad: torch.Tensor, action: torch.Tensor) -> None:
        """Raise for the first env of ``bad`` (a kernel's 1 + first bad agent, 0 if none)."""
        b = int(bad.nonzero()[0])
        i = int(bad[b]) - 1
        raise ValueError(f"action of agent {i} in env {b} is not one-hot: {action[b, i]}")

    def _resolve_numba(self, tensordict: TensorDictBase):
        action, onehot = self._onehot(tensordict)
        B, M = self.batch_size[0], self.num_agents
        a = torch.empty(B, M, dtype=torch.int64)
        new = torch.empty_like(self.position)
        collided = torch.empty(B, M, dtype=torch.bool)
        bad = torch.empty(B, dtype=torch.int64)
        resolve_kernel(
            self.grid.numpy(),
            self.position.numpy(),
            onehot.numpy(),
            a.numpy(),
            new.numpy(),
            collided.numpy(),
            bad.numpy(),
        )
        if bad.numpy().any():  # numpy: torch's any() costs ~10x more on this hot path
            self._raise_bad(bad, action)
        return a, new, collided

    def _step_fused(self, tensordict: TensorDictBase):
        action, onehot = self._onehot(tensordict)
        B, M, L = self.batch_size[0], self.num_agents, self.fov
        a = torch.empty(B, M, dtype=torch.int64)
        new = torch.empty_like(self.position)
        collided = torch.empty(B, M, dtype=torch.bool)
        bad = torch.empty(B, dtype=torch.int64)
        reward = torch.empty(B, M, 2)
        deviation = torch.empty(B, 1)
        all_on_goal = torch.empty(B, 1, dtype=torch.bool)
        obs = torch.empty(B, M, NUM_CHANNELS, L, L, dtype=torch.uint8)
        rel = torch.empty(B, M, M, 4)
        mean = torch.empty(B, M, 5)
        flags = torch.empty(3, B, 1, dtype=torch.bool)
        agent_flags = torch.empty(2, B, M, 1, dtype=torch.bool)
        step_kernel(
            self.grid.numpy(),
            self._static.numpy(),
            self.position.numpy(),
            self.goal.numpy(),
            onehot.numpy(),
            L,
            REWARD_MOVE,
            REWARD_COLLISION,
            REWARD_STAY_ON_GOAL,
            REWARD_GOAL,
            a.numpy(),
            new.numpy(),
            collided.numpy(),
            bad.numpy(),
            reward.numpy(),
            deviation.numpy(),
            all_on_goal.numpy(),
            obs.numpy(),
            rel.numpy(),
            mean.numpy(),
            self.step_count.numpy(),
            self.max_steps,
            flags.numpy(),
            agent_flags.numpy(),
        )
        if bad.numpy().any():  # numpy: torch's any() costs ~10x more on this hot path
            self.step_count -= 1  # the kernel counted a step that is not taken
            self._raise_bad(bad, action)
        self.position = new
        self._last_action = a
        done, terminated, truncated = flags
        return self._observe(
            deviation,
            views=(obs, rel, mean),
            root={"done": done, "terminated": terminated, "truncated": truncated},
            agents={"reward": reward, "done": agent_flags[0], "terminated": agent_flags[1]},
        )

    def _observe(
        self,
        deviation: torch.Tensor | None = None,
        root: dict | None = None,
        agents: dict | None = None,
        views: tuple | None = None,
    ) -> TensorDictBase:
        """The observation tensordict, plus the ``root`` / ``agents`` entries of a step.

        ``views`` are ``(observation, relative_position, mean_action)`` already computed by
        the fused kernel.
        """
        B, M = self.batch_size[0], self.num_agents
        if deviation is None:  # at reset
            deviation = formation_shares(self.position, self.goal).sum(-1, keepdim=True)
        if views is not None:
            obs, rel, mean = views
        elif self._numba:
            obs = torch.empty(B, M, NUM_CHANNELS, self.fov, self.fov, dtype=torch.uint8)
            rel = torch.empty(B, M, M, 4, dtype=torch.float32)
            mean = torch.empty(B, M, 5, dtype=torch.float32)
            observe_kernel(
                self._static.numpy(),
                self.position.numpy(),
                self.goal.numpy(),
                self._last_action.numpy(),
                self.fov,
                obs.numpy(),
                rel.numpy(),
                mean.numpy(),
            )
        else:
            occ = occupancy(self.position, (self.H, self.W), self._pad)
            obs = field_of_view(self._static, occ, self.position, self.fov)
            pos_offsets = offsets(self.position)
            rel = torch.cat([pos_offsets, self._goal_offsets], -1)
            acted = (self._last_action >= 0)[..., None]
            onehot = torch.nn.functional.one_hot(self._last_action.clamp(min=0), 5) * acted
            mean = mean_actions(pos_offsets, onehot.to(torch.float32), self.fov)
        cell = (self.position[..., 0] * self.W + self.position[..., 1]).unsqueeze(-1)
        goal_distance = self._distance.view(B, M, -1).gather(2, cell).to(torch.float32)
        # every entry is built here with its spec's shape: skip TensorDict's per-key checks
        group = TensorDict._new_unsafe(
            {
                "observation": obs,
                "relative_position": rel,
                "mean_action": mean,
                "position": self.position,  # never written in place (copy on write)
                "goal": self.goal,
                "goal_distance": goal_distance,  # [B, M, 1] to the current goal
                **(agents or {}),
            },
            batch_size=torch.Size([B, M]),
            device=self.device,
        )
        return TensorDict._new_unsafe(
            {"agents": group, "formation_deviation": deviation, **(root or {})},
            batch_size=torch.Size([B]),
            device=self.device,
        )
