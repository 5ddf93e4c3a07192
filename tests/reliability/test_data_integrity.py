"""Instance, solution and transition sets are size-checked against ``meta.json`` and read
read-only: a damaged file is an error naming it, and it is never modified."""

from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict

from maif.data import load_instances, save_instances
from maif.data.solutions import load_solutions, make_solution_set, save_solutions
from maif.data.trajectories import TransitionWriter, load_transitions
from maif.envs import InstanceGenerator
from maif.evaluation.cli import evaluate_main
from tests.reliability.helpers import sha256


def _instances(tmp_path):
    path = save_instances(InstanceGenerator(12, 3, 3, seed=0).sample(6), tmp_path / "set")
    return path, path / "grid.memmap", "grid", load_instances


def _solutions(tmp_path):
    from maif.data.solutions import METRIC_COLUMNS

    td = make_solution_set(
        [torch.zeros(2, 3, 2, dtype=torch.int64)] * 4, 2, [2, 2, 2, 2], [0.1, 0.2, 0.3, 0.4]
    )
    rows = [dict.fromkeys(METRIC_COLUMNS, 0.0) for _ in range(4)]
    path = save_solutions(td, tmp_path / "sol", rows)
    return path, path / "paths.memmap", "paths", load_solutions


def _transitions(tmp_path):
    data = TensorDict(
        {"agents": {"observation": torch.rand(8, 3, 4)}, "next": {"reward": torch.rand(8, 1)}},
        [8],
    )
    TransitionWriter(tmp_path / "ds").write(data)
    shard = tmp_path / "ds" / "shard_000000"
    return tmp_path / "ds", shard / "agents" / "observation.memmap", "observation", load_transitions


SETS = {"instances": _instances, "solutions": _solutions, "transitions": _transitions}


def _snapshot(root):
    return {p: (p.stat().st_size, sha256(p)) for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("kind", SETS)
def test_a_truncated_file_is_an_error_naming_it_and_stays_untouched(tmp_path, kind):
    root, victim, _, load = SETS[kind](tmp_path)
    load(root)  # intact: loads
    full = victim.stat().st_size
    with open(victim, "r+b") as fh:
        fh.truncate(full // 2)
    before = _snapshot(root)
    with pytest.raises(ValueError) as err:
        load(root)
    msg = str(err.value)
    assert str(victim) in msg and f"holds {full // 2} bytes" in msg and f"= {full} bytes" in msg
    assert _snapshot(root) == before  # no file grew back, nothing rewritten
    assert victim.stat().st_size == full // 2


@pytest.mark.parametrize("kind", SETS)
def test_a_meta_shape_larger_than_the_data_is_a_value_error(tmp_path, kind):
    root, victim, key, load = SETS[kind](tmp_path)
    meta_path = victim.parent / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta[key]["shape"][0] *= 4  # e.g. a meta.json copied from a bigger set
    meta_path.write_text(json.dumps(meta))
    before = _snapshot(root)
    with pytest.raises(ValueError, match="meta.json shape larger than the data") as err:
        load(root)
    assert str(victim) in str(err.value)
    assert _snapshot(root) == before


def test_evaluate_refuses_a_truncated_instance_set_and_leaves_it_alone(tmp_path):
    root, victim, _, _ = _instances(tmp_path)
    with open(victim, "r+b") as fh:
        fh.truncate(victim.stat().st_size // 2)
    before = _snapshot(root)
    with pytest.raises(ValueError, match="grid.memmap"):
        evaluate_main(
            ["solver=spp", f"instances={root}", f"out={tmp_path / 'o'}", "progress=false"]
        )
    assert _snapshot(root) == before


@pytest.mark.parametrize("kind", SETS)
def test_inputs_are_opened_read_only_and_never_mapped_writable(tmp_path, kind, monkeypatch):
    import builtins

    root, _, _, load = SETS[kind](tmp_path)
    opened = []
    real_open, real_from_file = builtins.open, torch.from_file

    def spy_open(file, mode="r", *args, **kwargs):
        opened.append((str(file), mode))
        return real_open(file, mode, *args, **kwargs)

    def spy_from_file(filename, shared=None, *args, **kwargs):  # how load_memmap maps files
        opened.append((str(filename), "shared mapping" if shared else "r"))
        return real_from_file(filename, shared, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(torch, "from_file", spy_from_file)
    load(root)
    monkeypatch.undo()
    memmaps = [(p, m) for p, m in opened if p.startswith(str(root)) and p.endswith(".memmap")]
    assert memmaps, "no memmap file was read"
    for path, mode in memmaps:
        assert not set(mode) & set("wa+") and "shared" not in mode, f"{path} opened {mode!r}"


def test_render_refuses_a_truncated_solution_set_and_leaves_it_alone(tmp_path):
    from maif.envs.render import render_main

    sol, victim, _, _ = _solutions(tmp_path)
    inst = save_instances(InstanceGenerator(12, 2, 2, seed=0).sample(4), tmp_path / "set")
    with open(victim, "r+b") as fh:
        fh.truncate(victim.stat().st_size // 2)
    before = _snapshot(sol)
    with pytest.raises(ValueError, match="paths.memmap"):
        render_main([f"instances={inst}", f"solutions={sol}", f"out={tmp_path / 'r.gif'}"])
    assert _snapshot(sol) == before
