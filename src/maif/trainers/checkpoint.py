"""Checkpoints of ``maif train``: safe to load, durable to write, read with clear errors.

A checkpoint is one ``torch.save`` file holding the config, the loss (online and target
parameters, ``zeta``), the policy network, the optimizer, the schedules, the curriculum, the
counters and the learner's RNG states, all as tensors and plain Python values, so it is read
with ``torch.load(weights_only=True)``: a file that would run code when unpickled (or holds any
object other than tensors and plain containers) is refused, never executed. The replay buffer,
when asked for, is dumped next to it (``<file>.buffer/``).

Writing is durable: the file is serialised in memory, written to ``<file>.tmp``, ``fsync``'d
and renamed over ``<file>``; the checkpoint it replaces is kept as ``previous.pt`` beside it.
A failed write (a full disk) removes the ``.tmp`` and raises one :class:`CheckpointWriteError`
line naming the path; the checkpoints already on disk are untouched. :func:`read_resumable`
falls back from a corrupt ``last.pt`` to ``previous.pt``.

Example:
    >>> import tempfile, pathlib
    >>> from maif.trainers.checkpoint import read_checkpoint, write_checkpoint
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = pathlib.Path(d) / "last.pt"
    ...     _ = write_checkpoint({"config": {}, "counters": {"iteration": 3}}, path)
    ...     _ = write_checkpoint({"config": {}, "counters": {"iteration": 4}}, path)
    ...     print(read_checkpoint(path)["counters"], sorted(p.name for p in path.parent.iterdir()))
    {'iteration': 4} ['last.pt', 'previous.pt']
"""

from __future__ import annotations

import copy
import errno
import io
import logging
import os
import pickle
import random
import warnings
from pathlib import Path

import numpy as np
import torch

from maif.data.output import fsync_dir

__all__ = [
    "FORMAT_VERSION",
    "CheckpointWriteError",
    "CorruptCheckpointError",
    "UnsafeCheckpointError",
    "check_state_dict",
    "read_checkpoint",
    "read_resumable",
    "resolve_checkpoint",
    "rng_state",
    "set_rng_state",
    "with_still_input",
    "with_widened_network",
    "write_checkpoint",
]

log = logging.getLogger(__name__)

#: 2: RNG states as tensors / plain Python (1 held NumPy arrays; still read).
FORMAT_VERSION = 2
_READABLE = (1, 2)
_REQUIRED = ("config", "counters")
#: Format 1 stored ``np.random.get_state()`` as a NumPy array: exactly these globals rebuild
#: it (an ``ndarray`` of a plain dtype), nothing else is allowed.
_LEGACY_NUMPY_GLOBALS = [
    np._core.multiarray._reconstruct,
    np.ndarray,
    np.dtype,
    type(np.dtype(np.uint32)),  # numpy.dtypes.UInt32DType
]


class UnsafeCheckpointError(ValueError):
    """The file holds objects other than tensors and plain Python values (e.g. code)."""


class CorruptCheckpointError(ValueError):
    """The file is truncated, corrupt or not a checkpoint at all."""


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (e.g. a full disk); nothing was left behind."""


def _write_durably(data: bytes, tmp: Path) -> None:
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    finally:
        os.close(fd)


def write_checkpoint(state: dict, path: str | Path) -> Path:
    """Write ``state`` (plus the format version) to ``path`` durably and atomically.

    The file it replaces is kept beside it: ``previous.pt`` for a ``last.pt`` (the trainer's
    checkpoints), ``<stem>.previous<suffix>`` for any other name.

    Raises:
        CheckpointWriteError: the directory or the file could not be written (one line naming
            the path and the reason); no ``.tmp`` is left and the old checkpoints are kept.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    buf = io.BytesIO()
    torch.save({"maif_checkpoint": FORMAT_VERSION, **state}, buf)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_durably(buf.getbuffer(), tmp)
        if path.is_file():
            os.replace(path, _previous(path))
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        reason = err.strerror or str(err)
        if err.errno == errno.ENOSPC:
            reason = "no space left on device"
        raise CheckpointWriteError(
            err.errno, f"could not write checkpoint {str(path)!r}: {reason}"
        ) from None
    return path


def _previous(path: Path) -> Path:
    name = "previous.pt" if path.name == "last.pt" else f"{path.stem}.previous{path.suffix}"
    return path.with_name(name)


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or the ``checkpoints/last.pt`` of a run directory.

    A run directory whose ``last.pt`` is missing (a crash between the two renames of
    :func:`write_checkpoint`) resolves to its ``previous.pt``.
    """
    path = Path(path)
    if path.is_dir():
        for sub in (path / "checkpoints", path):
            for name in ("last.pt", "previous.pt"):
                if (sub / name).is_file():
                    return sub / name
        raise ValueError(f"run directory {str(path)!r} holds no checkpoints/last.pt")
    if not path.is_file():
        raise ValueError(f"checkpoint {str(path)!r} does not exist")
    return path


_TORCH_BOILERPLATE = ("Weights only load failed", "Please file an issue", "Check the documentation")


def _first_line(err: BaseException) -> str:
    """The informative line of an error (for ``weights_only`` refusals: the refused global)."""
    for line in str(err).splitlines():
        line = line.split("WeightsUnpickler error:", 1)[-1].strip()
        if line and not line.startswith(_TORCH_BOILERPLATE):
            return line
    return type(err).__name__


def read_checkpoint(path: str | Path) -> dict:
    """Load a checkpoint written by :func:`write_checkpoint`, with ``weights_only=True``.

    Raises:
        UnsafeCheckpointError: the file holds objects other than tensors and plain Python
            values (e.g. a pickle that would run code); nothing of it was executed.
        CorruptCheckpointError: a truncated or corrupt file.
        ValueError: a missing file, not a maif checkpoint, or an unknown format.
    """
    path = resolve_checkpoint(path)
    try:
        with torch.serialization.safe_globals(_LEGACY_NUMPY_GLOBALS), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        reason = _first_line(err)
        # a refused GLOBAL: the file names code or a class to run; anything else the
        # restricted unpickler refuses (an unknown opcode, garbage bytes) is a corrupt file
        safe_note = (
            "maif loads checkpoints with torch.load(weights_only=True), which accepts only "
            "tensors and plain Python values, and ran nothing of this file"
        )
        if "global" in reason.lower():
            raise UnsafeCheckpointError(
                f"{str(path)!r} is not a maif checkpoint or unsafe content: {reason} ({safe_note})"
            ) from None
        raise CorruptCheckpointError(
            f"checkpoint {str(path)!r} is corrupt or unreadable (not a maif checkpoint or unsafe "
            f"content: {reason}; {safe_note})"
        ) from None
    except Exception as err:  # noqa: BLE001 - any other failure means an unreadable file
        raise CorruptCheckpointError(
            f"checkpoint {str(path)!r} is corrupt or unreadable: {_first_line(err)}"
        ) from None
    if not isinstance(state, dict) or "maif_checkpoint" not in state:
        raise ValueError(
            f"{str(path)!r} is not a maif checkpoint or unsafe content: it holds "
            f"{type(state).__name__} without the 'maif_checkpoint' marker"
        )
    if state["maif_checkpoint"] not in _READABLE:
        raise ValueError(
            f"checkpoint {str(path)!r} has format {state['maif_checkpoint']}, this maif reads "
            f"{list(_READABLE)}"
        )
    missing = [k for k in _REQUIRED if k not in state]
    if missing:
        raise ValueError(f"checkpoint {str(path)!r} lacks {missing}")
    return state


def read_resumable(path: str | Path) -> tuple[Path, dict]:
    """``(file, state)`` to resume from: :func:`read_checkpoint`, except that a corrupt
    ``last.pt`` falls back to the ``previous.pt`` beside it (with one warning line).

    Example:
        >>> import tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as d:
        ...     last = pathlib.Path(d) / "last.pt"
        ...     _ = write_checkpoint({"config": {}, "counters": {"iteration": 1}}, last)
        ...     _ = write_checkpoint({"config": {}, "counters": {"iteration": 2}}, last)
        ...     _ = last.write_bytes(b"garbage")
        ...     used, state = read_resumable(d)
        ...     print(used.name, state["counters"]["iteration"])
        previous.pt 1
    """
    path = resolve_checkpoint(path)
    try:
        return path, read_checkpoint(path)
    except CorruptCheckpointError as err:
        previous = _previous(path)
        if path.name != "last.pt" or not previous.is_file():
            raise
        log.warning("%s; resuming from the previous checkpoint %s", err, previous)
        return previous, read_checkpoint(previous)


def check_state_dict(expected: dict, saved: dict, what: str, accepted: str) -> None:
    """Raise one ``ValueError`` paragraph when ``saved`` does not fit ``expected``.

    It names ``what`` was loaded, how many entries are missing, unexpected or of another shape,
    the first few of each, and ``accepted`` (what would load).
    """
    missing = [k for k in expected if k not in saved]
    extra = [k for k in saved if k not in expected]
    shapes = [
        (k, tuple(saved[k].shape), tuple(expected[k].shape))
        for k in expected
        if k in saved
        and isinstance(saved[k], torch.Tensor)
        and tuple(saved[k].shape) != tuple(expected[k].shape)
    ]
    if not (missing or extra or shapes):
        return

    def few(items: list[str]) -> str:
        return ", ".join(items[:3]) + (f", ... ({len(items) - 3} more)" if len(items) > 3 else "")

    parts = []
    if shapes:
        parts.append(
            f"{len(shapes)} parameter(s) of another shape ("
            + few([f"{k}: saved {list(s)} vs model {list(e)}" for k, s, e in shapes])
            + ")"
        )
    if missing:
        parts.append(f"{len(missing)} missing ({few(missing)})")
    if extra:
        parts.append(f"{len(extra)} unexpected ({few(extra)})")
    raise ValueError(f"{what} does not match the model: {'; '.join(parts)}. {accepted}")


def rng_state() -> dict:
    """The learner process's RNG states (torch, numpy, random) as tensors and plain Python."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "bit_generator": str(kind),
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "random": random.getstate(),
    }


def set_rng_state(state: dict) -> None:
    """Restore :func:`rng_state` (also the NumPy tuple of format-1 checkpoints)."""
    torch.set_rng_state(state["torch"])
    npst = state["numpy"]
    if isinstance(npst, dict):
        npst = (
            npst["bit_generator"],
            npst["keys"].numpy().astype(np.uint32),
            npst["pos"],
            npst["has_gauss"],
            npst["cached_gaussian"],
        )
    np.random.set_state(npst)
    version, internal, gauss = state["random"]
    random.setstate((version, tuple(internal), gauss))


#: where a value network's relative-position encoder sits in its ``state_dict``
_REL_ENCODER = "module.0.module.relative_position_encoder."


def with_still_input(state: dict) -> dict:
    """A ``maif train`` checkpoint's state for a network without the stall input, with the
    stall input's zero weights added to its online and target networks
    (:meth:`maif.modules.RelativePositionEncoder.expanded_state`), so that a network with
    ``model.still_steps > 0`` can start from it (``init_from=``) and compute the same Q-values
    until trained. A new dict; ``state`` is left as it was.

    Raises:
        ValueError: ``state`` has no ``policy_network`` / ``loss`` of a network without the
            stall input.
    """
    from maif.modules import RelativePositionEncoder

    grow = RelativePositionEncoder.expanded_state
    try:
        out = dict(state, policy_network=grow(state["policy_network"], _REL_ENCODER))
        loss = state["loss"]
        for params in ("value_network_params.", "target_value_network_params."):
            loss = grow(loss, params + _REL_ENCODER)
    except KeyError as err:
        raise ValueError(
            f"the checkpoint has no {err.args[0]!r}, so the stall input cannot be added: "
            "init_from needs a maif train checkpoint of an MFQ network"
        ) from None
    out["loss"] = loss
    return out


def with_widened_network(
    state: dict, network, fov: int, param_names: list[str] | None = None
) -> dict:
    """A ``maif train`` checkpoint's state with its online and target networks grown into the
    widths of ``network`` (:func:`maif.modules.widen_mfq_network`: the same Q-values until
    trained), so that a run of a wider ``model.*`` can start from it (``init_from=`` with
    ``init_widen=true``). A new dict; ``state`` is left as it was.

    Args:
        state: the checkpoint's state (its ``config.model`` builds the saved network).
        network: the run's freshly built value network
            (:func:`maif.trainers.builders.make_value_network`); its random initialisation
            gives the new units their incoming weights, the same in the online and the target
            network.
        fov: the field of view of both.
        param_names: the optimizer's parameters in order (the value network's state-dict
            names); given, Adam's moments are grown too, zero for the new weights (so
            ``init_optimizer=true`` keeps the old weights' moments).

    Raises:
        ValueError: the checkpoint has no model config or networks, or a non-width setting
            differs (the message names it).
    """
    from maif.modules import MFQNetwork, widen_mfq_network
    from maif.trainers.builders import make_value_network
    from maif.trainers.config import ModelConfig

    saved = (state.get("config") or {}).get("model")
    if not saved or "policy_network" not in state or "loss" not in state:
        raise ValueError(
            "init_widen needs a maif train checkpoint with its model config (config.model), "
            "policy_network and loss"
        )
    old = make_value_network(ModelConfig(**saved), fov)
    zeros = copy.deepcopy(network)
    with torch.no_grad():
        for p in zeros.parameters():
            p.zero_()

    def as_mfq(value_network):
        return MFQNetwork(value_network.module[0].module, value_network.module[1].module)

    def grow(weights: dict, prefix: str, start=network) -> dict:
        old.load_state_dict(
            {k[len(prefix) :]: v for k, v in weights.items() if k.startswith(prefix)}
        )
        new = copy.deepcopy(start)
        widen_mfq_network(as_mfq(old), as_mfq(new))
        rest = {k: v for k, v in weights.items() if not k.startswith(prefix)}
        return {**rest, **{prefix + k: v for k, v in new.state_dict().items()}}

    out = dict(state, policy_network=grow(state["policy_network"], ""))
    loss = state["loss"]
    for params in ("value_network_params.", "target_value_network_params."):
        loss = grow(loss, params)
    out["loss"] = loss
    moments = (state.get("optimizer") or {}).get("state") or {}
    if param_names is not None and moments:  # no moments yet (no update): nothing to grow
        if sorted(moments) != list(range(len(param_names))):
            raise ValueError(
                f"the checkpoint's optimizer has moments for parameters {sorted(moments)}, the "
                f"network {len(param_names)} parameters: drop init_optimizer to start Adam afresh"
            )
        grown = {k: dict(v) for k, v in moments.items()}
        for key in ("exp_avg", "exp_avg_sq"):
            weights = {param_names[k]: v[key] for k, v in moments.items()}
            new = grow(weights, "", start=zeros)
            for k in grown:
                grown[k][key] = new[param_names[k]]
        out["optimizer"] = dict(state["optimizer"], state=grown)
    return out
