"""Grow a trained MFQ network into a wider one that computes the same Q-values.

A trained network's capacity is fixed by its widths (``model.obs_channels``, ``obs_features``,
``rel_channels``, ``rel_features``, ``state_features``, ``hidden``). :func:`widen_mfq_network`
copies a trained :class:`~maif.modules.MFQNetwork` into a freshly built wider one so that the
wider network starts where the trained one is (the zero-outgoing-weight variant of Net2Net's
widening, Chen et al. 2016): every layer's old units keep their weights; the new units keep the
fresh network's random incoming weights, and every weight *from* a new unit into an old one is
zero, so the new units change nothing until training moves those weights off zero. Their
gradients are not zero (the new units' activations are not), so they do train.

Every layer's input is a concatenation of segments (the previous layer's units, a flattened
convolution's channels x positions, the fixed scalars, the mean action and the preference): the
old segment is copied into the prefix of the new one, so channel-major flattening keeps old
channels where they were.

Example:
    >>> import torch
    >>> from maif.modules import (
    ...     MFQNetwork, MFQStateEncoder, ObservationEncoder, PreferenceConditionedHead,
    ...     RelativePositionEncoder)
    >>> def net(w):
    ...     enc = MFQStateEncoder(ObservationEncoder(channels=(w, w)),
    ...                           RelativePositionEncoder(channels=(w, w)), out_features=2 * w)
    ...     return MFQNetwork(enc, PreferenceConditionedHead(2 * w, hidden=2 * w))
    >>> small, big = net(8), net(16)
    >>> _ = widen_mfq_network(small, big)
    >>> args = (torch.rand(2, 3, 6, 9, 9), torch.rand(2, 3, 3, 4), torch.rand(2, 3, 5),
    ...         torch.tensor([[0.3, 0.7]] * 2))
    >>> torch.allclose(small(*args), big(*args), atol=1e-5)
    True
"""

from __future__ import annotations

import torch
from torch import nn

from maif.modules.qnet import (
    MFQNetwork,
    MFQStateEncoder,
    ObservationEncoder,
    PreferenceConditionedHead,
    RelativePositionEncoder,
)

__all__ = ["widen_mfq_network"]


def _columns(segments: list[tuple[int, int]]) -> torch.Tensor:
    """Where each old input column lands in the wider layer's input: each ``(old, new)``
    segment's old block goes to the start of its new block."""
    cols, start = [], 0
    for old, new in segments:
        cols.append(torch.arange(start, start + old))
        start += new
    return torch.cat(cols)


def _copy_layer(
    name: str, source: nn.Module, target: nn.Module, segments: list[tuple[int, int]]
) -> None:
    """Copy ``source``'s weights into the old-unit rows of ``target`` (a ``Linear`` or a
    ``Conv2d``), with zero weights from the new input units into the old units."""
    ws, wt = source.weight, target.weight
    out_s, in_s = ws.shape[:2]
    out_t, in_t = wt.shape[:2]
    if ws.shape[2:] != wt.shape[2:]:
        raise ValueError(f"{name}: kernel {tuple(ws.shape[2:])} vs {tuple(wt.shape[2:])}")
    if sum(o for o, _ in segments) != in_s or sum(n for _, n in segments) != in_t:
        raise ValueError(
            f"{name}: inputs {in_s} -> {in_t} do not match the segments {segments} (a "
            "non-width setting differs: fov, model.rel_radius or model.still_steps)"
        )
    if out_t < out_s or any(n < o for o, n in segments):
        raise ValueError(
            f"{name}: the target is narrower ({tuple(ws.shape)} -> {tuple(wt.shape)}); "
            "widening only grows widths"
        )
    cols = _columns(segments)
    with torch.no_grad():
        wt[:out_s] = 0.0
        wt[:out_s, cols] = ws
        target.bias[:out_s] = source.bias


def _flat(conv_out_s: int, conv_out_t: int, linear_in_s: int, extra: int) -> tuple[int, int]:
    """The ``(old, new)`` segment of a flattened convolution output (channels x positions)."""
    positions = (linear_in_s - extra) // conv_out_s
    return conv_out_s * positions, conv_out_t * positions


def _check_types(source: MFQNetwork, target: MFQNetwork) -> None:
    for net, which in ((source, "source"), (target, "target")):
        enc = getattr(net, "encoder", None)
        if not (
            isinstance(net, MFQNetwork)
            and isinstance(enc, MFQStateEncoder)
            and isinstance(enc.observation_encoder, ObservationEncoder)
            and isinstance(enc.relative_position_encoder, RelativePositionEncoder)
            and isinstance(net.head, PreferenceConditionedHead)
        ):
            raise TypeError(
                f"widen_mfq_network: the {which} must be an MFQNetwork with an MFQStateEncoder "
                f"(ObservationEncoder, RelativePositionEncoder) and a PreferenceConditionedHead, "
                f"got {type(net).__name__}"
            )
    s_obs, t_obs = source.encoder.observation_encoder, target.encoder.observation_encoder
    s_rel, t_rel = (
        source.encoder.relative_position_encoder,
        target.encoder.relative_position_encoder,
    )
    for what, a, b in (
        ("observation channels", s_obs.in_channels, t_obs.in_channels),
        ("field of view", s_obs.fov, t_obs.fov),
        ("model.rel_radius", s_rel.radius, t_rel.radius),
        ("model.still_steps", s_rel.still_steps, t_rel.still_steps),
        ("num_actions", source.head.num_actions, target.head.num_actions),
        ("num_objectives", source.head.num_objectives, target.head.num_objectives),
    ):
        if a != b:
            raise ValueError(
                f"widen_mfq_network: {what} differs ({a} vs {b}); only widths may change"
            )


def widen_mfq_network(source: MFQNetwork, target: MFQNetwork) -> MFQNetwork:
    """Copy ``source`` into the wider ``target`` (in place) so that both compute the same
    Q-values (module docstring); ``source`` is not modified.

    Args:
        source: a trained network.
        target: a freshly built network of the same structure, every width at least
            ``source``'s (the same field of view, raster radius and stall input).

    Returns:
        ``target``.

    Raises:
        TypeError: either network is not an ``MFQNetwork`` of the standard encoder and head.
        ValueError: a non-width setting differs, or a width of ``target`` is smaller (the
            message names the layer).
    """
    _check_types(source, target)
    s_enc, t_enc = source.encoder, target.encoder
    so, to = s_enc.observation_encoder, t_enc.observation_encoder
    sr, tr = s_enc.relative_position_encoder, t_enc.relative_position_encoder
    width = {  # (old, new) output widths
        "obs1": (so.conv[0].out_channels, to.conv[0].out_channels),
        "obs2": (so.conv[2].out_channels, to.conv[2].out_channels),
        "obs": (so.out_features, to.out_features),
        "rel1": (sr.conv[0].out_channels, tr.conv[0].out_channels),
        "rel2": (sr.conv[2].out_channels, tr.conv[2].out_channels),
        "rel": (sr.out_features, tr.out_features),
        "state": (s_enc.out_features, t_enc.out_features),
        "hidden": (source.head.net[0].out_features, target.head.net[0].out_features),
    }
    fixed_obs = (so.in_channels, so.in_channels)
    fixed_rel = (sr.num_channels, sr.num_channels)
    scalars = (sr.num_scalars, sr.num_scalars)
    head_extra = source.head.num_actions + source.head.num_objectives
    layers = [
        ("observation_encoder.conv.0", so.conv[0], to.conv[0], [fixed_obs]),
        ("observation_encoder.conv.2", so.conv[2], to.conv[2], [width["obs1"]]),
        (
            "observation_encoder.linear.0",
            so.linear[0],
            to.linear[0],
            [_flat(*width["obs2"], so.linear[0].in_features, 0)],
        ),
        ("relative_position_encoder.conv.0", sr.conv[0], tr.conv[0], [fixed_rel]),
        ("relative_position_encoder.conv.2", sr.conv[2], tr.conv[2], [width["rel1"]]),
        (
            "relative_position_encoder.linear.0",
            sr.linear[0],
            tr.linear[0],
            [_flat(*width["rel2"], sr.linear[0].in_features, sr.num_scalars), scalars],
        ),
        ("encoder.linear.0", s_enc.linear[0], t_enc.linear[0], [width["obs"], width["rel"]]),
        (
            "head.net.0",
            source.head.net[0],
            target.head.net[0],
            [width["state"], (head_extra, head_extra)],
        ),
        ("head.net.2", source.head.net[2], target.head.net[2], [width["hidden"]]),
        ("head.net.4", source.head.net[4], target.head.net[4], [width["hidden"]]),
    ]
    for name, s_layer, t_layer, segments in layers:
        _copy_layer(name, s_layer, t_layer, segments)
    return target
