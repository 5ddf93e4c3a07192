"""The MFC-EQ Q-network: encoders, the preference-conditioned head and their assembly.

One network is shared by every agent. Each agent's vector Q-values
``Q(s^i, a, abar^i, omega) in R^{A x K}`` are computed from its own inputs only:

* ``("agents", "observation")`` ``[..., M, 6, L, L]`` uint8 -> :class:`ObservationEncoder`
  (stacked convolutions, then a linear layer);
* ``("agents", "relative_position")`` ``[..., M, M', 4]`` -> :class:`RelativePositionEncoder`
  (the others rasterised into an image around the agent, convolutions, plus the best-fit
  offset ``Delta*``). It is a sum over the other agents, so it is invariant to their order
  and has no parameter that depends on ``M``;
* both encodings -> linear layers -> the state ``s^i`` (``("agents", "state_embedding")``);
* :class:`PreferenceConditionedHead`: ``[s^i, abar^i, omega]`` -> linear layers ->
  ``[..., M, A, K]``.

:func:`make_mfq_value_network` wraps the encoder and the head as two
:class:`~tensordict.nn.TensorDictModule` in a :class:`~tensordict.nn.TensorDictSequential`, so
that the envelope loss can encode each state once and evaluate the head under many
preferences.

Precision. :func:`set_precision` (``"fp32"``, ``"bf16"`` or ``"auto"``) makes the state encoder
and the head run their convolutions and linear layers under :func:`torch.autocast` (CPU or CUDA) in
bfloat16, while the parameters stay float32 (the master weights) and every stage returns
float32, so the loss, the TD targets and the policies' argmax see float32. The integer-valued
parts (the relative-position raster, ``best_offset``) always run in float32.
``"auto"`` (:func:`resolve_precision`) is bf16 where the device has bf16 arithmetic units and
fp32 elsewhere.
"""

from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn

from maif.metrics import best_offset
from maif.modules.keys import (
    ACTION_VALUE_KEY,
    MEAN_ACTION_KEY,
    OBSERVATION_KEY,
    PREFERENCE_KEY,
    RELATIVE_POSITION_KEY,
    STATE_KEY,
    STILL_KEY,
)

__all__ = [
    "ObservationEncoder",
    "RelativePositionEncoder",
    "MFQStateEncoder",
    "MLPStateEncoder",
    "PreferenceConditionedHead",
    "MFQNetwork",
    "make_mfq_value_network",
    "check_preference",
    "symlog",
    "PRECISIONS",
    "set_precision",
    "get_precision",
    "has_bf16_units",
    "resolve_precision",
]

#: ``precision`` name -> autocast dtype (``None``: plain float32).
PRECISIONS: dict[str, torch.dtype | None] = {"fp32": None, "bf16": torch.bfloat16}


def _autocast(module: nn.Module, x: torch.Tensor):
    """The autocast context of a stage whose ``compute_dtype`` is set, else a no-op."""
    dtype = getattr(module, "compute_dtype", None)
    if dtype is None or x.device.type not in ("cpu", "cuda"):
        return contextlib.nullcontext()
    return torch.autocast(x.device.type, dtype=dtype)


def _conv_input(x: torch.Tensor) -> torch.Tensor:
    """Channels-last images under bf16 autocast (oneDNN's fast bf16 convolutions), else as is.

    Measured (benchmarks/README.md, "Learner speed"): on 3,072 9x9 observations the two
    convolutions of ``ObservationEncoder`` take 44 ms in float32, 14 ms in bf16 and 9 ms in
    bf16 channels-last; float32 gains nothing from channels-last, so it stays contiguous.
    """
    if torch.is_autocast_enabled(x.device.type):
        return x.contiguous(memory_format=torch.channels_last)
    return x


def has_bf16_units(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` has hardware bf16 arithmetic (what makes ``"bf16"`` pay).

    CPU: AMX tiles or AVX512-BF16 (oneDNN's bf16 kernels; without them bf16 is emulated);
    CUDA: ``torch.cuda.is_bf16_supported()``; any other device: ``False``.

    Example:
        >>> isinstance(has_bf16_units("cpu"), bool)
        True
    """
    kind = torch.device(device).type
    if kind == "cpu":
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    if kind == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    return False


def resolve_precision(precision: str, device: str | torch.device = "cpu") -> str:
    """A key of :data:`PRECISIONS` for ``precision``; ``"auto"`` picks it for ``device``.

    ``"auto"`` is ``"bf16"`` where :func:`has_bf16_units` and ``"fp32"`` elsewhere. Measured
    (benchmarks/README.md, "Learner speed"): on an Intel Xeon with AMX-BF16 the bf16 learner
    step is 1.2x (batch 64 x 5) to 1.76x (192 x 16) faster than fp32; on an AMD EPYC with AVX2
    only, emulated bf16 makes the deep-sea-treasure run 2.6-3.1x slower.

    Raises:
        ValueError: ``precision`` is neither ``"auto"`` nor a key of :data:`PRECISIONS`.

    Example:
        >>> resolve_precision("fp32"), resolve_precision("bf16")
        ('fp32', 'bf16')
        >>> resolve_precision("auto") == ("bf16" if has_bf16_units("cpu") else "fp32")
        True
    """
    if precision == "auto":
        return "bf16" if has_bf16_units(device) else "fp32"
    if precision not in PRECISIONS:
        raise ValueError(
            f"precision must be one of {sorted(PRECISIONS) + ['auto']}, got {precision!r}"
        )
    return precision


def set_precision(module: nn.Module, precision: str) -> nn.Module:
    """Run every stage of ``module`` that supports it in ``precision`` (``"fp32"`` | ``"bf16"``).

    ``"auto"`` is resolved for the device of the module's parameters
    (:func:`resolve_precision`).

    The stages are the modules with a ``compute_dtype`` attribute (:class:`MFQStateEncoder`,
    :class:`MLPStateEncoder`, :class:`PreferenceConditionedHead`); parameters are not touched
    (they stay float32) and the stages return float32. Works on a bare network or on the
    tensordict modules wrapping it, and travels with the module when it is pickled to collector
    workers.

    Args:
        module: a network, or any module containing one.
        precision: a key of :data:`PRECISIONS`, or ``"auto"``.

    Returns:
        ``module`` (changed in place).

    Example:
        >>> net = set_precision(MFQNetwork(), "bf16")
        >>> net.head.compute_dtype
        torch.bfloat16
        >>> q = net(torch.zeros(1, 2, 6, 9, 9), torch.zeros(1, 2, 2, 4), torch.zeros(1, 2, 5),
        ...         torch.tensor([[0.5, 0.5]]))
        >>> q.dtype, get_precision(net)
        (torch.float32, 'bf16')
    """
    param = next(module.parameters(), None)
    precision = resolve_precision(precision, "cpu" if param is None else param.device)
    stages = [m for m in module.modules() if hasattr(m, "compute_dtype")]
    if not stages:
        raise ValueError(
            f"{type(module).__name__} has no stage that supports mixed precision "
            "(no submodule with a compute_dtype attribute)"
        )
    for m in stages:
        m.compute_dtype = PRECISIONS[precision]
    return module


def get_precision(module: nn.Module) -> str:
    """The precision set by :func:`set_precision` (``"fp32"`` when none was set)."""
    dtypes = {m.compute_dtype for m in module.modules() if hasattr(m, "compute_dtype")}
    if len(dtypes) > 1:
        raise ValueError(f"the stages of {type(module).__name__} mix precisions {dtypes}")
    dtype = next(iter(dtypes), None)
    return next(name for name, d in PRECISIONS.items() if d == dtype)


def symlog(x: torch.Tensor) -> torch.Tensor:
    """``sign(x) * log(1 + |x|)``: keeps large offsets in a range a linear layer likes."""
    return torch.sign(x) * torch.log1p(x.abs())


def check_preference(preference: torch.Tensor, num_objectives: int, atol: float = 1e-4) -> None:
    """Raise ``ValueError`` unless ``preference [..., K]`` is a point of the simplex."""
    if preference.shape[-1] != num_objectives:
        raise ValueError(
            f"preference must end in a dim of size {num_objectives}, got {tuple(preference.shape)}"
        )
    if preference.numel() == 0:
        return
    if bool((preference < -atol).any()):
        raise ValueError("preference has negative entries; omega must lie on the simplex")
    if bool(((preference.sum(-1) - 1).abs() > atol).any()):
        raise ValueError("preference does not sum to 1; omega must lie on the simplex")


class ObservationEncoder(nn.Module):
    """Stacked convolutions then a linear layer over the field of view.

    Args:
        in_channels: observation channels (6 in ``MAiFEnv``).
        fov: side ``L`` of the square field of view (9).

    Keyword Args:
        channels: output channels of the two convolutions (the second has stride 2).
        out_features: size of the encoding.

    Example:
        >>> enc = ObservationEncoder(6, 9)
        >>> enc(torch.zeros(3, 4, 6, 9, 9, dtype=torch.uint8)).shape
        torch.Size([3, 4, 128])
    """

    def __init__(
        self,
        in_channels: int = 6,
        fov: int = 9,
        *,
        channels: tuple[int, int] = (16, 32),
        out_features: int = 128,
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.fov = fov
        c1, c2 = channels
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, c1, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        side = (fov + 1) // 2
        self.linear = nn.Sequential(nn.Linear(c2 * side * side, out_features), nn.ReLU())
        self.out_features = out_features

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        expected = (self.in_channels, self.fov, self.fov)
        if observation.ndim < 3 or tuple(observation.shape[-3:]) != expected:
            raise ValueError(
                f"observation must be [..., {self.in_channels}, {self.fov}, {self.fov}], "
                f"got {tuple(observation.shape)}"
            )
        lead = observation.shape[:-3]
        x = _conv_input(observation.reshape(-1, *expected).to(torch.float32))
        return self.linear(self.conv(x)).reshape(*lead, self.out_features)


class RelativePositionEncoder(nn.Module):
    """Permutation-invariant, ``M``-independent encoder of the relative-position message.

    For agent ``i`` the input row is ``[p^{i,m}, g^{i,m}]`` for every listed agent ``m`` (the
    all-zero row of ``m = i`` is recognised and skipped: two agents never share a cell). Three
    channels of a ``(2r+1) x (2r+1)`` image centred on the agent hold the *fraction* of the other
    agents at each relative cell: their current positions ``p^{i,m}``, their desired relative
    positions ``g^{i,m}`` and their formation offsets ``p^{i,m} - g^{i,m}``; coordinates beyond
    ``r`` are clipped onto the border, so far agents still show their direction. The image is
    encoded with convolutions and concatenated with ``symlog(Delta*)`` and ``symlog(|Delta*|_1)``
    where ``Delta* = lower-median_m(p^{i,m} - g^{i,m})`` (``maif.metrics.best_offset``, the move
    that would cancel the agent's share ``F^i = |Delta*|_1`` of the formation deviation).

    Using fractions (a mean over the others) rather than counts keeps the input scale the same
    for 5 or 40 agents.

    With ``still_steps = K > 0`` the encoder also reads every agent's stall counter
    (``("agents", "still")``, :class:`maif.envs.StillCounter`: the steps it has stayed in its
    cell): a fourth channel holds, at each other agent's position, its fraction weight times
    ``min(still, K) / K``, and one more scalar the agent's own ``min(still, K) / K``. A team
    whose agents wait behind each other then looks different from one whose agents just
    arrived, which the positions alone cannot tell (the stalls of the stall escape,
    :mod:`maif.solvers.escape`). :meth:`expand_still_input` turns an encoder without it into
    one that computes the same function until the new weights are trained.

    Args:
        radius: half-width ``r`` of the raster.

    Keyword Args:
        channels: output channels of the two stride-2 convolutions.
        out_features: size of the encoding.
        still_steps: ``K``, where the stall counters saturate; 0 (default) reads none.

    Example:
        >>> enc = RelativePositionEncoder()
        >>> rel = torch.zeros(2, 3, 3, 4)
        >>> rel[:, 0, 1] = torch.tensor([0., 2., 0., 1.])  # agent 1 as seen by agent 0
        >>> enc(rel).shape
        torch.Size([2, 3, 64])
    """

    def __init__(
        self,
        radius: int = 5,
        *,
        channels: tuple[int, int] = (16, 32),
        out_features: int = 64,
        still_steps: int = 0,
    ) -> None:
        super().__init__()
        if isinstance(still_steps, bool) or not isinstance(still_steps, int) or still_steps < 0:
            raise ValueError(f"still_steps must be an integer >= 0, got {still_steps!r}")
        self.radius = radius
        self.still_steps = still_steps
        self.num_channels = 3 + (still_steps > 0)
        side = 2 * radius + 1
        self.side = side
        c1, c2 = channels
        self.conv = nn.Sequential(
            nn.Conv2d(self.num_channels, c1, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        s1 = (side + 1) // 2
        s2 = (s1 + 1) // 2
        self.num_scalars = 3 + (still_steps > 0)
        self.linear = nn.Sequential(
            nn.Linear(c2 * s2 * s2 + self.num_scalars, out_features), nn.ReLU()
        )
        self.out_features = out_features

    def rasterise(
        self, relative_position: torch.Tensor, stalled: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The ``[..., C, 2r+1, 2r+1]`` image of a message ``[..., M', 4]``; ``stalled``
        ``[..., M']`` (each listed agent's ``min(still, K) / K``) adds the fourth channel."""
        r, side = self.radius, self.side
        p, g = relative_position[..., :2], relative_position[..., 2:]
        other = relative_position.abs().sum(-1) > 0  # [..., M']
        n_other = other.sum(-1, keepdim=True).clamp_min(1).to(relative_position.dtype)
        weight = other.to(relative_position.dtype) / n_other  # [..., M']
        planes = [p, g, p - g]
        weights = [weight] * 3
        if stalled is not None:
            planes.append(p)
            weights.append(weight * stalled.to(weight.dtype))
        C = len(planes)
        coords = torch.stack(planes, dim=-3)  # [..., C, M', 2]
        cells = coords.round().clamp(-r, r).long() + r
        flat = cells[..., 0] * side + cells[..., 1]  # [..., C, M']
        lead = flat.shape[:-2]
        flat = flat.reshape(-1, C, flat.shape[-1])
        w = torch.stack(weights, dim=-2).reshape(-1, C, weight.shape[-1])
        img = torch.zeros(flat.shape[0], C, side * side, dtype=w.dtype, device=w.device)
        img.scatter_add_(-1, flat, w)
        return img.reshape(*lead, C, side, side)

    def forward(
        self, relative_position: torch.Tensor, still: torch.Tensor | None = None
    ) -> torch.Tensor:
        if relative_position.ndim < 2 or relative_position.shape[-1] != 4:
            raise ValueError(
                f"relative_position must be [..., M, M', 4], got {tuple(relative_position.shape)}"
            )
        if relative_position.shape[-2] == 0:
            raise ValueError("relative_position lists no agent (M' = 0)")
        rel = relative_position.to(torch.float32)
        lead = rel.shape[:-2]
        stalled = own = None
        if self.still_steps > 0:
            stalled = self._stalled(still, rel.shape)  # [..., M] the agents of the batch
            own = stalled.unsqueeze(-1)  # [..., M, 1]
            stalled = stalled.unsqueeze(-2).expand(rel.shape[:-1])  # [..., M, M']
        elif still is not None:
            raise ValueError("this encoder reads no stall counter (still_steps=0), got one")
        img = self.rasterise(rel, stalled)
        img = _conv_input(img.reshape(-1, self.num_channels, self.side, self.side))
        delta = best_offset(rel[..., :2], rel[..., 2:])  # [..., 2]
        parts = [symlog(delta), symlog(delta.abs().sum(-1, keepdim=True))]
        if own is not None:
            parts.append(own)
        scalars = torch.cat(parts, -1)
        x = torch.cat([self.conv(img), scalars.reshape(-1, self.num_scalars)], -1)
        return self.linear(x).reshape(*lead, self.out_features)

    def _stalled(self, still: torch.Tensor | None, shape: torch.Size) -> torch.Tensor:
        """``min(still, K) / K`` ``[..., M]`` from the counters ``[..., M, 1]``."""
        if still is None:
            raise ValueError(
                f"this encoder reads the stall counters (still_steps={self.still_steps}): pass "
                "('agents', 'still') [..., M, 1] (maif.envs.StillCounter writes it)"
            )
        M = shape[-2]
        if still.shape != (*shape[:-3], M, 1) or M != shape[-3]:
            raise ValueError(
                f"still must be [..., M, 1] for a message [..., M, M, 4] of the same agents, got "
                f"{tuple(still.shape)} and {tuple(shape)}"
            )
        return still[..., 0].to(torch.float32).clamp(0, self.still_steps) / self.still_steps

    @torch.no_grad()
    def expand_still_input(self, still_steps: int) -> RelativePositionEncoder:
        """A copy of this encoder (which reads no stall counter) that reads them with
        ``still_steps``, computing the same function: the new input channel's and scalar's
        weights are zero, every other weight is this encoder's.

        Example:
            >>> enc = RelativePositionEncoder(3, channels=(4, 4), out_features=8)
            >>> big = enc.expand_still_input(3)
            >>> rel = torch.randn(2, 3, 3, 4)
            >>> still = torch.randint(0, 9, (2, 3, 1))
            >>> torch.allclose(enc(rel), big(rel, still))
            True
        """
        if self.still_steps:
            raise ValueError(f"this encoder already reads the stall counters ({self.still_steps})")
        conv0 = self.conv[0]
        out = RelativePositionEncoder(
            self.radius,
            channels=(conv0.out_channels, self.conv[2].out_channels),
            out_features=self.out_features,
            still_steps=still_steps,
        ).to(conv0.weight.device)
        out.load_state_dict(self.expanded_state(self.state_dict()))
        return out

    @staticmethod
    def expanded_state(state: dict, prefix: str = "") -> dict:
        """A ``state_dict`` holding an encoder without stall counters at ``prefix`` (e.g. a
        whole value network's), with the stall input's zero weights added: the first
        convolution gets one more input channel, the first linear layer one more input
        column. A new dict; ``state`` is left as it was."""
        out = dict(state)
        for name in ("conv.0.weight", "linear.0.weight"):
            value = state[prefix + name]
            out[prefix + name] = torch.cat([value, value.new_zeros(value[:, :1].shape)], 1)
        return out


class MFQStateEncoder(nn.Module):
    """State ``s^i``: both encodings concatenated, then a linear layer.

    Args:
        observation_encoder: maps ``[..., 6, L, L]`` to ``[..., D_o]``.
        relative_position_encoder: maps ``[..., M', 4]`` to ``[..., D_r]``.

    Keyword Args:
        out_features: size of the state embedding.

    ``compute_dtype`` (set by :func:`set_precision`) is the autocast dtype of the whole stage;
    the output is float32.

    Example:
        >>> enc = MFQStateEncoder(ObservationEncoder(), RelativePositionEncoder())
        >>> enc(torch.zeros(2, 3, 6, 9, 9), torch.zeros(2, 3, 3, 4)).shape
        torch.Size([2, 3, 128])
    """

    def __init__(
        self,
        observation_encoder: ObservationEncoder,
        relative_position_encoder: RelativePositionEncoder,
        *,
        out_features: int = 128,
    ) -> None:
        super().__init__()
        self.compute_dtype: torch.dtype | None = None
        self.observation_encoder = observation_encoder
        self.relative_position_encoder = relative_position_encoder
        in_features = observation_encoder.out_features + relative_position_encoder.out_features
        self.linear = nn.Sequential(nn.Linear(in_features, out_features), nn.ReLU())
        self.out_features = out_features

    @property
    def reads_still(self) -> bool:
        """Whether the encoder takes the stall counters as a third input
        (``RelativePositionEncoder(still_steps > 0)``)."""
        return self.relative_position_encoder.still_steps > 0

    def forward(
        self,
        observation: torch.Tensor,
        relative_position: torch.Tensor,
        still: torch.Tensor | None = None,
    ) -> torch.Tensor:
        if observation.shape[:-3] != relative_position.shape[:-2]:
            raise ValueError(
                f"observation {tuple(observation.shape)} and relative_position "
                f"{tuple(relative_position.shape)} disagree on the batch/agent dims"
            )
        with _autocast(self, observation):
            o = self.observation_encoder(observation)
            r = self.relative_position_encoder(relative_position, still)
            s = self.linear(torch.cat([o, r], -1))
        return s.float()


class MLPStateEncoder(nn.Module):
    """A small MLP state encoder for flat observations (used on deep-sea-treasure).

    Args:
        in_features: size of the flat observation (cast to float).

    Keyword Args:
        hidden: hidden width.
        out_features: size of the state embedding.

    Example:
        >>> MLPStateEncoder(121)(torch.zeros(4, 1, 121, dtype=torch.uint8)).shape
        torch.Size([4, 1, 64])
    """

    def __init__(self, in_features: int, *, hidden: int = 64, out_features: int = 64) -> None:
        super().__init__()
        self.compute_dtype: torch.dtype | None = None
        self.in_features = in_features
        self.net = nn.Sequential(
            nn.Linear(in_features, hidden), nn.ReLU(), nn.Linear(hidden, out_features), nn.ReLU()
        )
        self.out_features = out_features

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if observation.shape[-1] != self.in_features:
            raise ValueError(
                f"observation must be [..., {self.in_features}], got {tuple(observation.shape)}"
            )
        with _autocast(self, observation):
            s = self.net(observation.to(torch.float32))
        return s.float()


class PreferenceConditionedHead(nn.Module):
    """Vector Q-values from ``[state, mean action, preference]``.

    ``preference`` ``[..., K]`` is broadcast over the agent dim: with a state ``[*B, M, D]`` it may
    be ``[*B, K]`` (one preference per team) or ``[*B, M, K]``.

    Args:
        state_features: size ``D`` of the state embedding.

    Keyword Args:
        num_actions: ``A`` (5 in MAiF).
        num_objectives: ``K`` (2 in MAiF).
        hidden: width of the two hidden layers.
        check_inputs: validate that the preference lies on the simplex (one host sync).

    ``compute_dtype`` (set by :func:`set_precision`) is the autocast dtype of the hidden
    layers; the output layer always runs in float32. A bfloat16 output would round Q-values
    of ~20 to steps of 0.125, which hides the differences the envelope and the greedy policy
    rank.

    Example:
        >>> head = PreferenceConditionedHead(128)
        >>> q = head(torch.zeros(2, 3, 128), torch.zeros(2, 3, 5), torch.tensor([[.3, .7]] * 2))
        >>> q.shape
        torch.Size([2, 3, 5, 2])
    """

    def __init__(
        self,
        state_features: int,
        *,
        num_actions: int = 5,
        num_objectives: int = 2,
        hidden: int = 128,
        check_inputs: bool = True,
    ) -> None:
        super().__init__()
        self.compute_dtype: torch.dtype | None = None
        self.num_actions = num_actions
        self.num_objectives = num_objectives
        self.check_inputs = check_inputs
        self.net = nn.Sequential(
            nn.Linear(state_features + num_actions + num_objectives, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, num_actions * num_objectives),
        )

    def _first_layer(
        self, state: torch.Tensor, mean_action: torch.Tensor, preference: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The first linear layer split by input: ``(W_s s + W_a abar, W_w omega + b)``.

        ``W [s, abar, omega] + b`` equals the sum of the two parts, so the state part is
        computed once per agent and the preference part once per preference (instead of
        concatenating and multiplying ``[s, abar, omega]`` for every agent x preference).
        """
        lin = self.net[0]
        D, A = state.shape[-1], self.num_actions
        w = lin.weight
        h_s = F.linear(state, w[:, :D]) + F.linear(mean_action.to(state.dtype), w[:, D : D + A])
        h_w = F.linear(preference.to(state.dtype), w[:, D + A :], lin.bias)
        return h_s, h_w

    def _check_mean_action(self, state: torch.Tensor, mean_action: torch.Tensor) -> None:
        if mean_action.shape != (*state.shape[:-1], self.num_actions):
            raise ValueError(
                f"mean_action must be {(*state.shape[:-1], self.num_actions)}, "
                f"got {tuple(mean_action.shape)}"
            )

    def forward(
        self, state: torch.Tensor, mean_action: torch.Tensor, preference: torch.Tensor
    ) -> torch.Tensor:
        self._check_mean_action(state, mean_action)
        if self.check_inputs:
            check_preference(preference, self.num_objectives)
        if preference.ndim == state.ndim - 1:
            preference = preference.unsqueeze(-2)
        if preference.ndim != state.ndim:
            raise ValueError(
                f"preference must be [*B, K] or [*B, M, K] for a state {tuple(state.shape)}, "
                f"got {tuple(preference.shape)}"
            )
        torch.broadcast_shapes(preference.shape[:-1], state.shape[:-1])  # raises on mismatch
        with _autocast(self, state):
            h_s, h_w = self._first_layer(state, mean_action, preference)
            h = self.net[1:-1](h_s + h_w)
        q = self.net[-1](h.float())  # the output layer in float32: see the class docstring
        return q.reshape(*state.shape[:-1], self.num_actions, self.num_objectives)

    def forward_preferences(
        self, state: torch.Tensor, mean_action: torch.Tensor, preferences: torch.Tensor
    ) -> torch.Tensor:
        """Q under ``P`` preferences in one call: ``[*B, P, K]`` -> ``[*B, P, M, A, K]``.

        Equals ``forward`` of the state expanded over ``P`` (what the envelope loss needs), but
        the state part of the first layer runs once instead of ``P`` times.

        Example:
            >>> head = PreferenceConditionedHead(8)
            >>> s, abar = torch.randn(2, 3, 8), torch.rand(2, 3, 5)
            >>> w = torch.tensor([[0.2, 0.8], [1.0, 0.0]]).expand(2, 2, 2)
            >>> q = head.forward_preferences(s, abar, w)
            >>> q.shape, torch.allclose(q[:, 1], head(s, abar, w[:, 1]), atol=1e-6)
            (torch.Size([2, 2, 3, 5, 2]), True)
        """
        self._check_mean_action(state, mean_action)
        if preferences.ndim != state.ndim or preferences.shape[:-2] != state.shape[:-2]:
            raise ValueError(
                f"preferences must be [*B, P, K] with *B = {tuple(state.shape[:-2])}, "
                f"got {tuple(preferences.shape)}"
            )
        if self.check_inputs:
            check_preference(preferences, self.num_objectives)
        with _autocast(self, state):
            h_s, h_w = self._first_layer(state, mean_action, preferences)
            h = self.net[1:-1](h_s.unsqueeze(-3) + h_w.unsqueeze(-2))  # [*B, P, M, H]
        q = self.net[-1](h.float())
        return q.reshape(*q.shape[:-1], self.num_actions, self.num_objectives)


class MFQNetwork(nn.Module):
    """The MFC-EQ Q-network: state encoder + preference-conditioned head.

    Args:
        encoder: the state encoder (default: :class:`MFQStateEncoder` with default sizes).
        head: the head (default: :class:`PreferenceConditionedHead` over the encoder's output).

    Keyword Args:
        num_actions: ``A`` used to build the default head.
        num_objectives: ``K`` used to build the default head.

    Example:
        >>> net = MFQNetwork()
        >>> B, M = 2, 4
        >>> q = net(torch.zeros(B, M, 6, 9, 9, dtype=torch.uint8), torch.zeros(B, M, M, 4),
        ...         torch.zeros(B, M, 5), torch.tensor([[0.5, 0.5]] * B))
        >>> q.shape
        torch.Size([2, 4, 5, 2])
    """

    def __init__(
        self,
        encoder: nn.Module | None = None,
        head: PreferenceConditionedHead | None = None,
        *,
        num_actions: int = 5,
        num_objectives: int = 2,
    ) -> None:
        super().__init__()
        if encoder is None:
            encoder = MFQStateEncoder(ObservationEncoder(), RelativePositionEncoder())
        if head is None:
            head = PreferenceConditionedHead(
                encoder.out_features, num_actions=num_actions, num_objectives=num_objectives
            )
        self.encoder = encoder
        self.head = head

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """``forward(*encoder_inputs, mean_action, preference) -> [..., M, A, K]``."""
        *enc_in, mean_action, preference = inputs
        return self.head(self.encoder(*enc_in), mean_action, preference)


def make_mfq_value_network(
    network: MFQNetwork | None = None,
    *,
    encoder_in_keys: list[NestedKey] | None = None,
    mean_action_key: NestedKey = MEAN_ACTION_KEY,
    preference_key: NestedKey = PREFERENCE_KEY,
    state_key: NestedKey = STATE_KEY,
    action_value_key: NestedKey = ACTION_VALUE_KEY,
) -> TensorDictSequential:
    """Wrap an :class:`MFQNetwork` as ``encoder -> head`` tensordict modules.

    The encoder does not read the preference; the envelope loss relies on that to run it once
    per state.

    Args:
        network: the network (default: ``MFQNetwork()``).

    Keyword Args:
        encoder_in_keys: keys fed to ``network.encoder`` (default: observation and relative
            position of ``MAiFEnv``, and ``("agents", "still")`` when the encoder reads the
            stall counters).
        mean_action_key, preference_key, state_key, action_value_key: the other keys.

    Example:
        >>> from tensordict import TensorDict
        >>> value_net = make_mfq_value_network()
        >>> td = TensorDict({"preference": torch.tensor([[0.2, 0.8]]),
        ...     "agents": TensorDict({"observation": torch.zeros(1, 3, 6, 9, 9, dtype=torch.uint8),
        ...         "relative_position": torch.zeros(1, 3, 3, 4),
        ...         "mean_action": torch.zeros(1, 3, 5)}, [1, 3])}, [1])
        >>> value_net(td)["agents", "action_value"].shape
        torch.Size([1, 3, 5, 2])
    """
    if network is None:
        network = MFQNetwork()
    if encoder_in_keys is None:
        encoder_in_keys = [OBSERVATION_KEY, RELATIVE_POSITION_KEY]
        if getattr(network.encoder, "reads_still", False):
            encoder_in_keys.append(STILL_KEY)
    encoder = TensorDictModule(network.encoder, in_keys=encoder_in_keys, out_keys=[state_key])
    head = TensorDictModule(
        network.head,
        in_keys=[state_key, mean_action_key, preference_key],
        out_keys=[action_value_key],
    )
    return TensorDictSequential(encoder, head)
