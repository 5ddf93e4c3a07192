"""Read an offline W&B run (``run-<id>.wandb``) in tests: wandb >= 0.19 (wandb-core) writes
config, history and the exit status only to this LevelDB-log file of protobuf records, not to
``files/config.yaml`` / ``files/wandb-summary.json``, and ships no Python reader for it."""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path

_BLOCK, _HEADER = 32768, 7  # LevelDB log blocks; a 7-byte ":W&B" file header, 7-byte records


def read_records(path: str | Path) -> list:
    """All records of a ``.wandb`` file, as ``wandb_internal_pb2.Record`` messages."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = Path(path).read_bytes()
    if data[:4] != b":W&B":
        raise ValueError(f"{path} is not a W&B transaction log")
    records, chunk, pos = [], b"", _HEADER
    while pos + _HEADER <= len(data):
        if _BLOCK - pos % _BLOCK < _HEADER:  # block trailer padding
            pos += _BLOCK - pos % _BLOCK
            continue
        _, n, kind = struct.unpack("<IHB", data[pos : pos + _HEADER])
        pos += _HEADER
        if kind == 0 and n == 0:
            break
        chunk += data[pos : pos + n]
        pos += n
        if kind in (1, 4):  # FULL or LAST
            record = pb.Record()
            record.ParseFromString(chunk)
            records.append(record)
            chunk = b""
    return records


def summarize_run(run_dir: str | Path, timeout_s: float = 30.0) -> dict:
    """``{"config": {...}, "history_keys": set, "exit_code": int | None}`` of an offline run.

    wandb's service process writes the file after ``finish()`` returns, so this waits up to
    ``timeout_s`` for the exit record.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        info = _summarize(run_dir)
        if info["exit_code"] is not None or time.monotonic() > deadline:
            return info
        time.sleep(0.2)


def _summarize(run_dir: str | Path) -> dict:
    (path,) = Path(run_dir).glob("*.wandb")
    config, keys, exit_code = {}, set(), None
    for record in read_records(path):
        kind = record.WhichOneof("record_type")
        if kind in ("run", "config"):
            items = record.run.config.update if kind == "run" else record.config.update
            for item in items:
                config[item.key or "/".join(item.nested_key)] = json.loads(item.value_json)
        elif kind == "history":
            keys |= {item.key or "/".join(item.nested_key) for item in record.history.item}
        elif kind == "exit":
            exit_code = record.exit.exit_code
    return {"config": config, "history_keys": keys, "exit_code": exit_code}
