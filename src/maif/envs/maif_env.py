"""``MAiFEnv``: a batched Moving-Agents-in-Formation environment for TorchRL (DESIGN §1, §3).

Batch ``[B]`` of environments, each with a group ``"agents"`` of ``M`` agents (batch
``[B, M]``). Two modes:

* **instance set** — ``MAiFEnv(instances=td_or_dir, batch_size=[B])``: at the first reset env
  ``b`` takes instance ``b``; each later reset of an env takes the next instance not yet used,
  wrapping around. :attr:`MAiFEnv.instance_index` says which instance each env is playing.
* **sampled** — ``MAiFEnv(generator=InstanceGenerator(...), batch_size=[B])``: every reset
  draws fresh instances from the generator (or from an :class:`~maif.envs.InstanceMixture` of
  generators: maps of several sizes, layouts, static and dynamic formations in one batch).

Partial resets go through ``"_reset"`` (a ``[B, 1]`` bool mask), as TorchRL's collectors send
them; partial steps through ``"_step"`` (a ``[B, 1]`` bool mask, TorchRL's partial-step entry):
envs left out keep their state, and their entries describe it (zero reward). An env whose
episode ended must be reset before it is stepped again (``step_and_maybe_reset`` and the
collectors do this). The environment never reads ``"preference"``;
:class:`maif.envs.PreferenceTransform` writes it.

TorchRL conventions (as its VMAS and PettingZoo wrappers): one group ``"agents"`` listed by
:attr:`MAiFEnv.group_map` (``MarlGroupMapType.ALL_IN_ONE_GROUP``), :attr:`MAiFEnv.n_agents`,
:attr:`MAiFEnv.agent_names`; one-hot ``int64`` actions by default or index actions with
``categorical_actions=True``; the group carries ``done``, ``terminated`` and ``truncated``; every
returned tensor is a copy, so editing it never changes the env's state.
"""

from __future__ import annotations

import logging
import numbers
from pathlib import Path
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from maif.data.instances import load_instances, validate_instances
from maif.envs.dynamics import WAIT, resolve_moves
from maif.envs.generator import InstanceGenerator, pad_grids
from maif.envs.mixture import InstanceMixture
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
    from maif.envs._numba_step import (
        first_bad_index,
        first_bad_onehot,
        observe_kernel,
        resolve_kernel,
        reward_kernel,
        step_kernel,
    )
except ImportError:  # pragma: no cover - exercised where numba is missing
    observe_kernel = resolve_kernel = reward_kernel = step_kernel = None
    first_bad_index = first_bad_onehot = None

__all__ = ["MAiFEnv", "REWARD_MOVE", "REWARD_COLLISION", "REWARD_GOAL", "REWARD_STAY_ON_GOAL"]

logger = logging.getLogger(__name__)

REWARD_MOVE = -0.075
REWARD_COLLISION = -0.5
REWARD_GOAL = 3.0
REWARD_STAY_ON_GOAL = 0.0
_NO_SWITCH = 0  # switch_step of an env without a switch: never reached, never pending
NUM_ACTIONS = 5
_DEFAULT_FOV = 9
_ACTION_NAMES = "0 up, 1 down, 2 left, 3 right, 4 wait"
#: per-env state that a partial step (``"_step"`` mask) keeps for the envs it leaves out ...
_STEP_STATE = ("position", "step_count", "_last_action")
#: ... and what a goal switch changes besides (only envs whose switch the step reaches)
_SWITCH_STATE = ("goal", "_static", "_goal_offsets", "_distance")
#: every per-env state tensor with the batch as its first dim (what :meth:`MAiFEnv.subset`
#: copies; ``_flags`` has it second)
_ENV_STATE = ("grid", "goals_switch", "switch_step", *_STEP_STATE, *_SWITCH_STATE)


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


class MAiFEnv(EnvBase):
    """Batched MAiF environment.

    Args:
        instances: an instance set (``TensorDict [N]``) or a directory written by
            :func:`maif.data.save_instances`. Exclusive with ``generator``.
        generator: an :class:`~maif.envs.InstanceGenerator` or
            :class:`~maif.envs.InstanceMixture` with a fixed agent count (or pass
            ``num_agents``). The env's map is its largest (``max_map_size``); smaller grids are
            padded with obstacles.
        batch_size: ``[B]`` (or an int).
        num_agents: agent count in sampled mode when the generator has a range (an int in
            that range); in instance-set mode it must equal the set's agent count.
        fov: odd field-of-view size ``L``, ``3 <= L <= max(9, 2 * max(H, W) - 1)`` (default
            9; a window wider than ``2 * max(H, W) - 1`` would only add cells outside the map).
        max_steps: truncation horizon, an int ``>= 1`` (default 256).
        device: where the state and the tensordicts live.
        seed: optional seed (see :meth:`set_seed`).
        backend: ``"torch"`` (vectorised tensor code, any device), ``"numba"`` (compiled CPU
            kernels, several times faster) or ``"auto"`` (numba on CPU when installed). Both
            give identical episodes and raise identical errors.
        categorical_actions: ``False`` (default): ``("agents", "action")`` is one-hot
            ``[B, M, 5]`` int64 (``OneHot`` spec; any dtype is accepted whose rows hold exactly
            one 1 and zeros). ``True``: index actions ``[B, M]`` int64 in ``0..4``
            (``Categorical`` spec), as TorchRL's VMAS wrapper offers. Invalid actions raise a
            ``ValueError`` naming the env, the agent and the value, before any state changes.

    Attributes:
        group_map: ``{"agents": ["agent_0", ..., "agent_{M-1}"]}``, TorchRL's
            ``MarlGroupMapType.ALL_IN_ONE_GROUP`` layout (the name is the group key of every
            per-agent entry).
        agent_names: ``["agent_0", ...]``, in the order of the group dim.
        n_agents: ``M`` (also ``num_agents``).

    Example:
        >>> from maif.envs import InstanceGenerator, MAiFEnv
        >>> env = MAiFEnv(generator=InstanceGenerator(16, 4, 5, seed=0), batch_size=[2])
        >>> td = env.rollout(3)
        >>> td["agents", "observation"].shape, td["next", "agents", "reward"].shape
        (torch.Size([2, 3, 5, 6, 9, 9]), torch.Size([2, 3, 5, 2]))
        >>> env.group_map["agents"][:2], env.n_agents
        (['agent_0', 'agent_1'], 5)
        >>> env = MAiFEnv(generator=InstanceGenerator(16, 4, 5, seed=0), categorical_actions=True)
        >>> env.rand_action(env.reset())["agents", "action"].shape
        torch.Size([1, 5])
    """

    batch_locked = True

    def __init__(
        self,
        instances: TensorDictBase | str | Path | None = None,
        *,
        generator: InstanceGenerator | InstanceMixture | None = None,
        batch_size: torch.Size | list[int] | int = (1,),
        num_agents: int | None = None,
        fov: int = _DEFAULT_FOV,
        max_steps: int = 256,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        backend: Literal["auto", "torch", "numba"] = "auto",
        categorical_actions: bool = False,
    ) -> None:
        if isinstance(batch_size, int):
            batch_size = [batch_size]
        batch_size = torch.Size(batch_size)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"batch_size must be [B] with B >= 1, got {list(batch_size)}")
        if (instances is None) == (generator is None):
            raise ValueError("give exactly one of instances= (a set or directory) or generator=")
        if not _is_int(fov) or fov < 3 or fov % 2 == 0:
            raise ValueError(
                f"fov={fov!r} is not a valid field of view: fov must be an odd int >= 3 (the "
                "side of the square window around each agent, e.g. 9)"
            )
        if not _is_int(max_steps) or max_steps < 1:
            raise ValueError(
                f"max_steps={max_steps!r} is not a valid horizon: max_steps must be an int >= 1 "
                "(the step at which an episode is truncated, e.g. 256)"
            )
        if num_agents is not None and (not _is_int(num_agents) or num_agents < 1):
            raise ValueError(
                f"num_agents={num_agents!r} is not a valid agent count: num_agents must be an "
                "int >= 1 (or None: the instance set's or the generator's count)"
            )
        if backend not in ("auto", "torch", "numba"):
            raise ValueError(f"backend must be 'auto', 'torch' or 'numba', got {backend!r}")
        if not isinstance(categorical_actions, bool):
            raise ValueError(
                f"categorical_actions={categorical_actions!r} must be a bool: False for one-hot "
                "actions [B, M, 5], True for index actions [B, M]"
            )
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
        self.fov = fov = int(fov)
        self.max_steps = int(max_steps)
        self.categorical_actions = categorical_actions
        self._pad = fov // 2
        self.generator = generator
        if instances is not None:
            if isinstance(instances, (str, Path)):
                instances = load_instances(instances)
            else:
                validate_instances(instances)
            self.instances = instances.to(self.device)
            self.num_agents = int(self.instances["starts"].shape[1])
            if num_agents is not None and num_agents != self.num_agents:
                raise ValueError(
                    f"num_agents={num_agents} disagrees with the instance set, whose instances "
                    f"have {self.num_agents} agents: leave num_agents out in instance-set mode"
                )
            self.H, self.W = self.instances["grid"].shape[-2:]
            self.dynamic = "goals_switch" in self.instances.keys()
            self._cursor: int | None = None
        else:
            M = num_agents if num_agents is not None else generator.num_agents
            if not _is_int(M):
                raise ValueError(
                    f"the generator samples agent counts in {generator.num_agents}; a batched "
                    "env needs one: pass num_agents="
                )
            counts = generator.num_agents
            lo, hi = (counts, counts) if _is_int(counts) else counts
            if not lo <= M <= hi:
                raise ValueError(
                    f"num_agents={M} is outside the generator's agent counts {lo}..{hi}: pass "
                    "a num_agents in that range (the generator checks that it fits the corner)"
                )
            self.instances = None
            self.num_agents = int(M)
            self.H = self.W = generator.max_map_size
            self.dynamic = generator.dynamic
        largest = max(_DEFAULT_FOV, 2 * max(self.H, self.W) - 1)
        if fov > largest:
            raise ValueError(
                f"fov={fov} is larger than the {self.H}x{self.W} map needs: fov must be an odd "
                f"int in 3..{largest} (a window of 2 * max(H, W) - 1 already sees the whole map "
                f"from every cell, more only adds cells outside it; {_DEFAULT_FOV} always works)"
            )
        self._make_specs()
        self._alloc_state()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ group metadata
    @property
    def n_agents(self) -> int:
        """``M``, the agent count of every env (TorchRL's multi-agent wrappers' name)."""
        return self.num_agents

    @property
    def agent_names(self) -> list[str]:
        """``["agent_0", ..., "agent_{M-1}"]`` in the order of the group dim (a new list)."""
        return [f"agent_{i}" for i in range(self.num_agents)]

    @property
    def group_map(self) -> dict[str, list[str]]:
        """``{"agents": agent_names}``: every agent in one group, as TorchRL's
        ``MarlGroupMapType.ALL_IN_ONE_GROUP.get_group_map(agent_names)`` (a new dict)."""
        return {"agents": self.agent_names}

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
        if self.categorical_actions:
            action = Categorical(NUM_ACTIONS, bm, dtype=torch.int64, device=dev)
        else:  # int64 as TorchRL's VMAS wrapper and what QValueModule / EGreedyModule write
            action = OneHot(NUM_ACTIONS, (*bm, NUM_ACTIONS), dtype=torch.int64, device=dev)
        self.action_spec = Composite(
            agents=Composite(action=action, shape=bm, device=dev), shape=(B,), device=dev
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
            agents=Composite(
                done=flag(*bm), terminated=flag(*bm), truncated=flag(*bm), shape=bm, device=dev
            ),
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
        #: (done, terminated, truncated) ``[3, B, 1]`` of each env's last step; False at reset
        self._flags = torch.zeros(3, B, 1, dtype=torch.bool, device=dev)

    # ------------------------------------------------------------------ subset
    def subset(self, envs: torch.Tensor | list[int]) -> MAiFEnv:
        """A new env that carries on with only ``envs`` of this one, each in its current state.

        Env ``k`` of the new env (batch ``[len(envs)]``) is env ``envs[k]`` of this one in
        mid-episode: positions, goals (a formation switch made or still pending), step counts,
        last actions and done flags are copied, so stepping it gives what stepping those envs
        here would. This env is not changed. In instance-set mode the new env's set is the
        instances those envs play (its :attr:`instance_index` counts in that set, and resets
        play them again from the first); in sampled mode it draws from the same generator
        object. A batched rollout uses it to step only its unfinished envs: a ``"_step"`` mask
        leaves envs out but still costs a step of the whole batch.

        Args:
            envs: distinct env indices in ``0..B-1`` (a list or an int tensor), or a ``[B]``
                bool mask; at least one env.

        Raises:
            ValueError: no env, an index off the batch or repeated, or a mask of another shape.
            RuntimeError: instance-set mode, and an env not reset yet (it plays no instance).

        Example:
            >>> from maif.envs import InstanceGenerator, MAiFEnv
            >>> env = MAiFEnv(instances=InstanceGenerator(12, 3, 3, seed=0).sample(3),
            ...               batch_size=[3])
            >>> td = env.step(env.rand_action(env.reset()))
            >>> sub = env.subset([2, 0])
            >>> sub.batch_size, sub.step_count.tolist()
            (torch.Size([2]), [1, 1])
            >>> bool((sub.position == env.position[[2, 0]]).all())
            True
        """
        B = self.batch_size[0]
        index = torch.as_tensor(envs, device=self.device)
        if index.numel() == 0:
            raise ValueError("subset needs at least one env, got none")
        if index.dtype == torch.bool:
            if tuple(index.shape) not in ((B,), (B, 1)):
                raise ValueError(
                    f"a bool mask of envs must have shape [{B}] (one entry per env), got "
                    f"{list(index.shape)}"
                )
            index = index.reshape(B).nonzero().squeeze(-1)
        elif index.dtype.is_floating_point or index.dtype.is_complex or index.dim() > 1:
            raise ValueError(
                f"envs must be env indices or a [{B}] bool mask, got {index.dtype} of shape "
                f"{list(index.shape)}"
            )
        index = index.reshape(-1).to(torch.int64)
        if index.numel() == 0:
            raise ValueError("subset needs at least one env, got a mask with none")
        off = ((index < 0) | (index >= B)).nonzero().flatten()
        if off.numel():
            raise ValueError(
                f"env index {int(index[off[0]])} is off the batch: indices are in 0..{B - 1}"
            )
        if torch.unique(index).numel() != index.numel():
            raise ValueError(f"env indices must be distinct, got {index.tolist()}")
        backend = "numba" if self._numba else "torch"
        common = {
            "batch_size": [index.numel()],
            "fov": self.fov,
            "max_steps": self.max_steps,
            "device": self.device,
            "backend": backend,
            "categorical_actions": self.categorical_actions,
        }
        if self.instances is not None:
            played = self.instance_index[index]
            if bool((played < 0).any()):
                raise RuntimeError(
                    f"env {int(index[played < 0][0])} plays no instance yet: reset the env "
                    "before taking a subset of it"
                )
            new = MAiFEnv(instances=self.instances[played], **common)
            new.instance_index = torch.arange(index.numel(), device=self.device)
        else:
            new = MAiFEnv(generator=self.generator, num_agents=self.num_agents, **common)
            new.instance_index = self.instance_index[index].clone()
        for name in _ENV_STATE:
            setattr(new, name, getattr(self, name)[index].clone())
        new._flags = self._flags[:, index].clone()
        return new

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
        return pad_grids(td, (self.H, self.W))  # padding with obstacles changes nothing

    def _load(self, envs: torch.Tensor, inst: TensorDictBase) -> None:
        p = self._pad
        self.grid[envs] = inst["grid"]
        self.position[envs] = inst["starts"]
        self.goal[envs] = inst["goals"]
        if "goals_switch" in inst.keys():
            self.goals_switch[envs] = inst["goals_switch"]
            self.switch_step[envs] = inst["switch_step"]
        else:
            self.switch_step[envs] = _NO_SWITCH
        self.step_count[envs] = 0
        self._flags[:, envs] = False
        self._last_action[envs] = -1
        self._static[envs], self._distance[envs] = static_layers_and_distance(
            inst["grid"], inst["goals"], p
        )
        self._goal_offsets[envs] = offsets(inst["goals"])

    def _mask(self, tensordict: TensorDictBase, key: str) -> torch.Tensor | None:
        """The env mask ``[B]`` of a ``"_reset"`` / ``"_step"`` entry (None if absent)."""
        mask = tensordict.get(key, None)
        B = self.batch_size[0]
        if mask is None:
            agent_mask = tensordict.get(("agents", key), None)
            if agent_mask is None:
                return None
            if agent_mask.dtype != torch.bool or agent_mask.numel() != B * self.num_agents:
                raise ValueError(
                    f"('agents', {key!r}) must be a bool mask of shape {[B, self.num_agents, 1]}"
                    f", got {agent_mask.dtype} of shape {list(agent_mask.shape)}"
                )
            return agent_mask.reshape(B, -1).any(-1)
        if mask.dtype != torch.bool or mask.numel() != B:
            raise ValueError(
                f"{key!r} must be a bool mask of shape {[B, 1]} (True: the env to "
                f"{key[1:]}), got {mask.dtype} of shape {list(mask.shape)}: an integer mask "
                "would be read as env indices"
            )
        return mask.reshape(B)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None if tensordict is None else self._mask(tensordict, "_reset")
        envs = torch.arange(B, device=self.device) if mask is None else mask.nonzero().squeeze(-1)
        if envs.numel():
            self._load(envs, self._next_instances(envs))
        zeros = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        flags = torch.zeros(B, self.num_agents, 1, dtype=torch.bool, device=self.device)
        return self._observe(
            root={"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()},
            agents={"done": flags, "terminated": flags.clone(), "truncated": flags.clone()},
        )

    # ------------------------------------------------------------------ actions
    def _bad_action(self, b: int, i: int, action: torch.Tensor) -> ValueError:
        value = action[b, i].tolist()
        if self.categorical_actions:
            what = f"not an action index in 0..{NUM_ACTIONS - 1} ({_ACTION_NAMES})"
        else:
            what = (
                "not one-hot (exactly one entry equal to 1, the others 0, no NaN/inf; entry k "
                f"is action k: {_ACTION_NAMES})"
            )
        return ValueError(f"action of agent {i} in env {b} is {what}: got {value}")

    def _action_index(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The step's actions as a new int64 index tensor ``[B, M]``, after checking them.

        One rule for both backends, checked before anything changes: one-hot rows hold exactly
        one entry equal to 1 and zeros elsewhere (any dtype; NaN / inf are invalid); index
        actions are integers in ``0..4``. The error names the first bad (env, agent) in
        row-major order and its value.
        """
        action = tensordict.get(("agents", "action"), None)
        if action is None:
            raise ValueError("the step tensordict has no ('agents', 'action') entry")
        B, M = self.batch_size[0], self.num_agents
        if self.categorical_actions:
            shape, other, kind = (B, M), (B, M, NUM_ACTIONS), "index actions"
            hint = "one-hot actions? this env has categorical_actions=True"
        else:
            shape, other, kind = (B, M, NUM_ACTIONS), (B, M), "one-hot"
            hint = "index actions? build the env with categorical_actions=True"
        if tuple(action.shape) != shape:
            raise ValueError(
                f"('agents', 'action') must be {kind} of shape {list(shape)}, got "
                f"{list(action.shape)}" + (f" ({hint})" if tuple(action.shape) == other else "")
            )
        action = action.detach()
        if self.categorical_actions:
            dt = action.dtype
            if dt.is_floating_point or dt.is_complex or dt == torch.bool:
                raise ValueError(
                    f"('agents', 'action') index actions must be an integer tensor, got "
                    f"{action.dtype} (use .long())"
                )
            index = action.to(torch.int64, copy=True)  # the env's own copy
            if self._numba:
                flat = first_bad_index(index.numpy(), NUM_ACTIONS)
            else:
                bad = ((index < 0) | (index >= NUM_ACTIONS)).flatten()
                flat = int(bad.to(torch.uint8).argmax()) if bool(bad.any()) else -1
        elif self._numba:
            index = torch.empty(B, M, dtype=torch.int64)
            onehot = action
            if onehot.dtype in (torch.float16, torch.bfloat16):  # exact in float32
                onehot = onehot.to(torch.float32)
            flat = first_bad_onehot(onehot.numpy(), index.numpy())
        else:
            ones = action == 1
            bad = (ones.sum(-1) != 1) | ((action != 0) & ~ones).any(-1)
            flat = int(bad.flatten().to(torch.uint8).argmax()) if bool(bad.any()) else -1
            index = ones.to(torch.uint8).argmax(-1)
        if flat >= 0:
            raise self._bad_action(flat // M, flat % M, action)
        return index

    def _check_not_finished(self, stepped: torch.Tensor | None) -> None:
        done = self._flags[0, :, 0]
        if stepped is not None:
            done = done & stepped
        if not (done.numpy().any() if self._numba else bool(done.any())):
            return
        envs = done.nonzero().squeeze(-1).tolist()
        shown = f"{envs[:20]}" + (f" (and {len(envs) - 20} more)" if len(envs) > 20 else "")
        raise RuntimeError(
            f"envs {shown} finished their episode (done) and were stepped again without a "
            "reset: reset them first (env.reset(td) with a '_reset' mask, or "
            "env.step_and_maybe_reset(td) as TorchRL's collectors do), or leave them out of "
            "the step with a '_step' mask ([B, 1] bool, False for the envs that sit out)"
        )

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = self._action_index(tensordict)
        stepped = self._mask(tensordict, "_step")
        if stepped is not None and bool(stepped.all()):
            stepped = None
        self._check_not_finished(stepped)
        if stepped is None:
            return self._step_all(a)
        # a partial step: step every env, then put back the state of the envs left out; their
        # entries describe their unchanged state (zero reward, their last flags)
        skip = ~stepped
        kept = {name: getattr(self, name)[skip].clone() for name in _STEP_STATE}
        switched, switching = {}, None  # the goal layers (large) change only at a switch
        if self.dynamic:
            switching = (skip & (self.step_count + 1 == self.switch_step)).nonzero().squeeze(-1)
            switched = {name: getattr(self, name)[switching].clone() for name in _SWITCH_STATE}
        kept_flags = self._flags[:, skip].clone()
        out = self._step_all(a)
        for name, value in kept.items():
            getattr(self, name)[skip] = value
        for name, value in switched.items():
            getattr(self, name)[switching] = value
        self._flags[:, skip] = kept_flags
        M = self.num_agents
        done, terminated, truncated = self._flags
        flags = self._flags[:, :, None].expand(-1, -1, M, -1)
        still = self._observe(
            root={"done": done, "terminated": terminated, "truncated": truncated},
            agents={
                "reward": torch.zeros_like(out["agents", "reward"]),
                "done": flags[0],
                "terminated": flags[1],
                "truncated": flags[2],
            },
        )
        out[skip] = still[skip]
        return out

    def _step_all(self, a: torch.Tensor) -> TensorDictBase:
        if self._numba and not self.dynamic:  # goals cannot change: one fused kernel
            return self._step_fused(a)
        if self._numba:
            new = torch.empty_like(self.position)
            collided = torch.empty(a.shape, dtype=torch.bool)
            resolve_kernel(
                self.grid.numpy(), self.position.numpy(), a.numpy(), new.numpy(), collided.numpy()
            )
        else:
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
        self._flags = torch.stack([done, terminated, truncated])
        M = self.num_agents
        return self._observe(
            deviation,
            root={"done": done, "terminated": terminated, "truncated": truncated},
            agents={
                "reward": reward,
                "done": done[:, None].expand(-1, M, 1).clone(),
                "terminated": terminated[:, None].expand(-1, M, 1).clone(),
                "truncated": truncated[:, None].expand(-1, M, 1).clone(),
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
        self.goal[now] = self.goals_switch[now]
        self._static[now], self._distance[now] = static_layers_and_distance(
            self.grid[now], self.goal[now], self._pad
        )
        self._goal_offsets[now] = offsets(self.goal[now])

    def _step_fused(self, a: torch.Tensor):
        B, M, L = self.batch_size[0], self.num_agents, self.fov
        new = torch.empty_like(self.position)
        collided = torch.empty(B, M, dtype=torch.bool)
        reward = torch.empty(B, M, 2)
        deviation = torch.empty(B, 1)
        all_on_goal = torch.empty(B, 1, dtype=torch.bool)
        obs = torch.empty(B, M, NUM_CHANNELS, L, L, dtype=torch.uint8)
        rel = torch.empty(B, M, M, 4)
        mean = torch.empty(B, M, 5)
        flags = torch.empty(3, B, 1, dtype=torch.bool)
        agent_flags = torch.empty(3, B, M, 1, dtype=torch.bool)
        step_kernel(
            self.grid.numpy(),
            self._static.numpy(),
            self.position.numpy(),
            self.goal.numpy(),
            a.numpy(),
            L,
            REWARD_MOVE,
            REWARD_COLLISION,
            REWARD_STAY_ON_GOAL,
            REWARD_GOAL,
            new.numpy(),
            collided.numpy(),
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
        self.position = new
        self._last_action = a
        self._flags = flags.clone()  # the returned flags are views of ``flags``: the user's
        done, terminated, truncated = flags
        return self._observe(
            deviation,
            views=(obs, rel, mean),
            root={"done": done, "terminated": terminated, "truncated": truncated},
            agents={
                "reward": reward,
                "done": agent_flags[0],
                "terminated": agent_flags[1],
                "truncated": agent_flags[2],
            },
        )

    # ------------------------------------------------------------------ observation
    def _observe(
        self,
        deviation: torch.Tensor | None = None,
        root: dict | None = None,
        agents: dict | None = None,
        views: tuple | None = None,
    ) -> TensorDictBase:
        """The observation tensordict, plus the ``root`` / ``agents`` entries of a step.

        ``views`` are ``(observation, relative_position, mean_action)`` already computed by
        the fused kernel. Every tensor it returns is new (none is a view of the env's state).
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
                # copies: the caller may edit what it gets, the env's state stays its own
                "position": self.position.clone(),
                "goal": self.goal.clone(),
                "goal_distance": goal_distance,  # [B, M, 1] to the current goal (a gather)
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
