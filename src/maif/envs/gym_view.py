"""A Gymnasium (and mo-gymnasium style) view of one ``MAiFEnv``: ``maif/MAiF-v0``.

:class:`MAiFGymEnv` wraps a :class:`~maif.envs.MAiFEnv` with batch ``[1]`` and presents the
whole team as one Gymnasium agent:

* **observation** — a ``Dict`` of the per-agent policy inputs of DESIGN §3, stacked over the
  ``M`` agents: ``"observation"`` ``uint8 [M, 6, L, L]`` (the field of view),
  ``"relative_position"`` ``float32 [M, M, 4]`` (the message) and ``"mean_action"``
  ``float32 [M, 5]``. Positions and goals are in ``info`` (they are not policy inputs).
* **action** — ``MultiDiscrete([5] * M)``: one action index per agent (0 up, 1 down, 2 left,
  3 right, 4 wait).
* **reward** — the vector reward as mo-gymnasium returns it: ``numpy float32 (2,)``, the team
  sum over agents of ``(c, -F^i)``, i.e. ``(sum_i c_i, -F)``. ``reward_space`` is a ``Box`` of
  that shape and ``reward_dim = 2``; scalarise with ``mo_gymnasium.wrappers.LinearReward``.
* **terminated / truncated** — from the env (``truncated`` at ``max_steps``; the view is
  registered without a ``TimeLimit`` wrapper).
* **info** — ``formation_deviation`` (float ``F``), ``positions`` and ``goals``
  (``int64 [M, 2]``), ``step`` and ``instance_index`` (``-1`` in sampled mode).

Seeding: ``reset(seed=s)`` reseeds ``np_random``; every reset then draws its instance from
``np_random`` (the generator seed in sampled mode, the instance index in instance-set mode), so
a seeded reset followed by unseeded ones replays exactly. ``reset(options={"index": i})`` picks
instance ``i`` of an instance set.

Registration: ``import maif`` registers ``maif/MAiF-v0`` (by import path, so without
importing torch or this module), without the passive env checker, as ``mo_gymnasium.make``
does, since that checker warns on vector rewards. Gymnasium >= 1.0 no longer loads
``gymnasium.envs`` entry points, hence the registration on import; :func:`register_envs` is the
same idempotent call.

Example:
    >>> import gymnasium as gym
    >>> import maif  # registers maif/MAiF-v0
    >>> env = gym.make("maif/MAiF-v0", map_size=16, formation_size=4, num_agents=3)
    >>> obs, info = env.reset(seed=0)
    >>> obs["observation"].shape, obs["relative_position"].shape, info["positions"].shape
    ((3, 6, 9, 9), (3, 3, 4), (3, 2))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> reward.shape, reward.dtype.name
    ((2,), 'float32')
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDictBase

from maif import GYM_ENV_ID, _register_gymnasium_envs
from maif.data.instances import load_instances, validate_instances
from maif.envs.generator import InstanceGenerator
from maif.envs.maif_env import REWARD_COLLISION, REWARD_GOAL, MAiFEnv
from maif.envs.observation import NUM_CHANNELS

__all__ = ["ENV_ID", "MAiFGymEnv", "register_envs"]

logger = logging.getLogger(__name__)

#: The Gymnasium id of :class:`MAiFGymEnv`.
ENV_ID = GYM_ENV_ID
_OBS_KEYS = ("observation", "relative_position", "mean_action")


class MAiFGymEnv(gym.Env):
    """One MAiF instance as a ``gymnasium.Env`` with a vector reward (see the module doc).

    Args:
        instances: an instance set (``TensorDict [N]``) or its directory; each reset plays
            one of its instances. Exclusive with the generator arguments.
        map_size: ``L`` of sampled instances (paper protocol, DESIGN §1).
        formation_size: ``f`` of sampled instances.
        num_agents: ``M`` of sampled instances.
        density: obstacle density of sampled instances.
        dynamic: sample dynamic-formation instances.
        switch_step: the formation switch step of sampled dynamic instances.
        fov: odd field-of-view size ``L`` (default 9).
        max_steps: truncation horizon (default 256).
        render_mode: ``"rgb_array"`` or ``None``.
        cell: pixels per cell of the rendered frames.

    Example:
        >>> env = MAiFGymEnv(map_size=16, formation_size=4, num_agents=3, render_mode="rgb_array")
        >>> obs, info = env.reset(seed=1)
        >>> env.action_space, env.reward_space.shape
        (MultiDiscrete([5 5 5]), (2,))
        >>> env.render().shape
        (270, 256, 3)
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self,
        instances: TensorDictBase | str | Path | None = None,
        *,
        map_size: int = 32,
        formation_size: int = 9,
        num_agents: int = 10,
        density: float = 0.1,
        dynamic: bool = False,
        switch_step: int = 30,
        fov: int = 9,
        max_steps: int = 256,
        render_mode: str | None = None,
        cell: int = 16,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.cell = int(cell)
        if instances is not None:
            if isinstance(instances, (str, Path)):
                instances = load_instances(instances)
            else:
                validate_instances(instances)
            self._instances: TensorDictBase | None = instances
            self._generator = None
            first = instances[:1]
        else:
            self._instances = None
            self._generator = InstanceGenerator(
                map_size=map_size,
                formation_size=formation_size,
                num_agents=num_agents,
                density=density,
                dynamic=dynamic,
                switch_step=switch_step,
                seed=0,
            )
            first = self._generator.sample(1)
        # the wrapped env plays a one-instance set that reset() swaps in place
        self._env = MAiFEnv(first.clone(), batch_size=[1], fov=fov, max_steps=max_steps)
        M, H, W = self._env.num_agents, self._env.H, self._env.W
        self.num_agents = M
        span = float(max(H, W) - 1)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(0, 1, (M, NUM_CHANNELS, fov, fov), dtype=np.uint8),
                "relative_position": spaces.Box(-span, span, (M, M, 4), dtype=np.float32),
                "mean_action": spaces.Box(0.0, 1.0, (M, 5), dtype=np.float32),
            }
        )
        self.action_space = spaces.MultiDiscrete([5] * M)
        f_max = float(M * 2 * (H - 1 + W - 1))
        self.reward_space = spaces.Box(
            low=np.array([M * REWARD_COLLISION, -f_max], dtype=np.float32),
            high=np.array([M * REWARD_GOAL, 0.0], dtype=np.float32),
            dtype=np.float32,
        )
        self.reward_dim = 2
        self._td: TensorDictBase | None = None
        self._index = -1

    # ------------------------------------------------------------------ helpers
    @property
    def maif_env(self) -> MAiFEnv:
        """The wrapped batch-1 :class:`~maif.envs.MAiFEnv`."""
        return self._env

    def _draw_instance(self, options: dict | None) -> TensorDictBase:
        options = options or {}
        if self._instances is not None:
            N = self._instances.shape[0]
            if "index" in options:
                i = int(options["index"])
                if not 0 <= i < N:
                    raise ValueError(f"options['index'] {i} out of range for {N} instances")
            else:
                i = int(self.np_random.integers(N))
            self._index = i
            return self._instances[i : i + 1]
        self._generator.manual_seed(int(self.np_random.integers(2**62)))
        self._index = -1
        return self._generator.sample(1)

    def _obs(self, td: TensorDictBase) -> dict[str, np.ndarray]:
        agents = td["agents"]
        return {k: agents[k][0].numpy().copy() for k in _OBS_KEYS}

    def _info(self, td: TensorDictBase) -> dict[str, Any]:
        return {
            "formation_deviation": float(td["formation_deviation"][0, 0]),
            "positions": td["agents", "position"][0].numpy().copy(),
            "goals": td["agents", "goal"][0].numpy().copy(),
            "step": int(self._env.step_count[0]),
            "instance_index": self._index,
        }

    def _action_tensor(self, action) -> torch.Tensor:
        a = np.asarray(action)
        M = self.num_agents
        if a.shape != (M,):
            raise ValueError(f"action must have shape ({M},) (one index per agent), got {a.shape}")
        integral = np.issubdtype(a.dtype, np.integer) or (
            np.issubdtype(a.dtype, np.floating) and bool(np.all(a == np.round(a)))
        )
        if not integral:
            raise ValueError(f"actions must be integers in 0..4, got {a.tolist()}")
        bad = np.flatnonzero((a < 0) | (a > 4))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"action {a[i]!r} of agent {i} is out of range 0..4")
        return torch.as_tensor(a.astype(np.int64))

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode on a new instance (drawn from ``np_random``)."""
        super().reset(seed=seed)
        inst = self._draw_instance(options).clone()
        env = self._env
        if inst["grid"].shape[-2:] != (env.H, env.W):
            raise ValueError(
                f"instance map {tuple(inst['grid'].shape[-2:])} differs from {env.H}x{env.W}"
            )
        env.instances = inst
        env.rewind()
        self._td = env.reset()
        return self._obs(self._td), self._info(self._td)

    def step(self, action) -> tuple[dict[str, np.ndarray], np.ndarray, bool, bool, dict]:
        """Apply one joint action ``[M]`` of indices; returns the 5-tuple with a vector reward."""
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        a = self._action_tensor(action)
        dtype = self._env.action_spec["agents", "action"].dtype
        td = self._td.select()
        td.set(("agents", "action"), torch.nn.functional.one_hot(a, 5).to(dtype)[None])
        nxt = self._env.step(td)["next"]
        self._td = nxt
        reward = nxt["agents", "reward"][0].sum(0).numpy().astype(np.float32)
        return (
            self._obs(nxt),
            reward,
            bool(nxt["terminated"][0, 0]),
            bool(nxt["truncated"][0, 0]),
            self._info(nxt),
        )

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the current state as ``uint8 [H', W', 3]`` (see ``render_frame``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from maif.envs.render import render_env

        return render_env(self._env, 0, cell=self.cell)

    def close(self) -> None:
        """Nothing to release (idempotent)."""
        self._td = None


def register_envs() -> None:
    """Register ``maif/MAiF-v0`` with Gymnasium (idempotent).

    Example:
        >>> import gymnasium as gym
        >>> register_envs(); register_envs()
        >>> "maif/MAiF-v0" in gym.registry
        True
    """
    _register_gymnasium_envs()  # the one registration, also run by ``import maif``


register_envs()
