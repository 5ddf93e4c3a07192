"""Read a TensorDict memmap directory safely: sizes checked first, files opened read-only.

``TensorDict.load_memmap`` maps every ``<key>.memmap`` file shared and writable and sizes the
mapping from ``meta.json``; a file shorter than its entry is silently extended with zeros
(the user's file grows on disk) and a shape larger than the data surfaces as a
``RuntimeError``. :func:`read_memmap` instead walks ``meta.json`` the way ``load_memmap`` does
(the same key-to-file encoding, nested TensorDicts as sub-directories), checks that every
file holds exactly ``numel * itemsize`` bytes, and only then reads each file into memory with
a read-only ``open``: an input is never mapped writable, extended or modified.

Example:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from maif.data.memmap import read_memmap
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = TensorDict({"a": torch.arange(3), "n": {"b": torch.ones(3, 2)}}, [3]).memmap(d)
    ...     td = read_memmap(d)
    ...     print(td["a"].tolist(), td["n", "b"].shape)
    [0, 1, 2] torch.Size([3, 2])
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict._utils_key_json import _encode_key_for_filesystem

__all__ = ["read_memmap"]

_TENSORDICT_TYPES = ("<class 'tensordict._td.TensorDict'>", "TensorDict")
_DTYPES = {
    str(d): d
    for d in (
        torch.bool,
        torch.uint8,
        torch.int8,
        torch.int16,
        torch.int32,
        torch.int64,
        torch.float16,
        torch.bfloat16,
        torch.float32,
        torch.float64,
        torch.complex64,
        torch.complex128,
    )
}


def _meta(prefix: Path) -> dict:
    path = prefix / "meta.json"
    if not path.is_file():
        raise ValueError(f"{str(prefix)!r} is not a TensorDict memmap: it has no meta.json")
    try:
        with open(path, "rb") as fh:
            meta = json.load(fh)
    except (OSError, ValueError) as err:
        raise ValueError(f"{str(path)!r} is not readable JSON: {err}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{str(path)!r} is not a TensorDict meta.json (not a JSON object)")
    return meta


def _is_safe_legacy_key(key: str, *, is_collection: bool = False) -> bool:
    """Whether a raw (legacy, unencoded) key names a file beneath its prefix: no separators,
    no drive prefix, and for a sub-directory not ``""``, ``.`` or ``..`` (tensordict 0.14's
    rule; tensordict 0.13, the newest that runs on the GPU machines' torch 2.11, lacks it)."""
    if "/" in key or "\\" in key or (len(key) >= 2 and key[0].isalpha() and key[1] == ":"):
        return False
    return not is_collection or key not in ("", ".", "..")


def _file(prefix: Path, key: str, suffix: str = ".memmap") -> Path:
    robust = prefix / f"{_encode_key_for_filesystem(key, robust=True)}{suffix}"
    if not robust.exists() and _is_safe_legacy_key(key, is_collection=suffix == ""):
        legacy = prefix / f"{_encode_key_for_filesystem(key, robust=False)}{suffix}"
        if legacy.exists():
            return legacy
    return robust


def _shape(entry: dict, where: str) -> tuple[int, ...]:
    shape = entry.get("shape")
    if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
        raise ValueError(f"{where}: meta.json gives the shape {shape!r}, not a list of sizes")
    return tuple(shape)


def _read(path: Path, dtype: torch.dtype, shape: tuple[int, ...], where: str) -> torch.Tensor:
    """Read exactly ``shape`` elements of ``dtype`` from ``path`` (opened read-only)."""
    itemsize = torch.empty((), dtype=dtype).element_size()
    expected = math.prod(shape) * itemsize
    actual = path.stat().st_size if path.is_file() else None
    if actual is None:
        if expected == 0:  # tensordict writes no file for an empty tensor
            return torch.empty(shape, dtype=dtype)
        raise ValueError(f"{where}: {str(path)!r} is missing ({expected} bytes expected)")
    if actual != expected:
        raise ValueError(
            f"{where}: {str(path)!r} holds {actual} bytes but meta.json describes "
            f"{list(shape)} {dtype} = {expected} bytes ("
            + (
                "shorter: truncated, or a meta.json shape larger than the data"
                if actual < expected
                else "longer than described"
            )
            + "); the file was left untouched"
        )
    buf = torch.empty(expected, dtype=torch.uint8)
    with open(path, "rb") as fh:
        got = fh.readinto(memoryview(buf.numpy()))
    if got != expected:  # the file shrank while being read
        raise ValueError(f"{where}: {str(path)!r} ended after {got} of {expected} bytes")
    return buf.view(dtype).reshape(shape)


def _load(prefix: Path, where: str) -> TensorDict:
    meta = _meta(prefix)
    kind = meta.get("_type")
    if kind not in _TENSORDICT_TYPES:
        raise ValueError(
            f"{where}: {str(prefix / 'meta.json')!r} describes a {kind!r}; maif reads plain "
            "TensorDict memmaps only"
        )
    batch = _shape(meta, where)
    out = TensorDict({}, batch_size=batch)
    for key, entry in meta.items():
        if not isinstance(entry, dict):
            continue
        name = f"{where}[{key!r}]"
        if "type" in entry:
            if entry["type"] not in _TENSORDICT_TYPES:
                raise ValueError(f"{name}: entry type {entry['type']!r} is not supported")
            sub = _file(prefix, key, "")
            if not sub.is_dir():
                raise ValueError(f"{name}: the sub-directory {str(sub)!r} is missing")
            value = _load(sub, name)
        else:
            dtype = _DTYPES.get(entry.get("dtype"))
            if dtype is None:
                raise ValueError(f"{name}: unsupported dtype {entry.get('dtype')!r}")
            if entry.get("is_nested", False):
                raise ValueError(f"{name}: nested (jagged) tensors are not supported")
            value = _read(_file(prefix, key), dtype, _shape(entry, name), name)
        if tuple(value.shape[: len(batch)]) != batch:
            raise ValueError(
                f"{name}: shape {list(value.shape)} does not start with the batch size "
                f"{list(batch)} of {str(prefix / 'meta.json')!r}"
            )
        out.set(key, value)
    return out


def read_memmap(path: str | Path) -> TensorDict:
    """A TensorDict memmap directory read into memory, every file's size checked first.

    Raises:
        ValueError: no ``meta.json``, an unreadable ``meta.json``, a missing file, or a file
            whose byte size differs from what ``meta.json`` describes (naming the file and the
            expected and actual sizes); the files are never modified.
    """
    path = Path(path)
    return _load(path, str(path))
