"""Instance sets: DESIGN §2 format round trip and `maif generate`."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from maif.cli import main
from maif.data import load_instances, make_instance_set, save_instances, validate_instances
from maif.envs import InstanceGenerator
from maif.envs.grid import parse_map


def test_round_trip_with_plain_tensordict(tmp_path):
    td = InstanceGenerator(16, 4, 5, dynamic=True, seed=0).sample(3)
    save_instances(td, tmp_path / "set")
    # other tools read it without maif
    raw = TensorDict.load_memmap(tmp_path / "set")
    assert raw["grid"].dtype == torch.bool and raw["starts"].dtype == torch.int64
    assert set(raw.keys()) == {"grid", "starts", "goals", "goals_switch", "switch_step"}
    assert (load_instances(tmp_path / "set") == td).all()


def test_generate_cli(tmp_path):
    out = tmp_path / "gen"
    rc = main(
        [
            "generate",
            "--map-size",
            "20",
            "--formation-size",
            "5",
            "--agents",
            "6",
            "--num",
            "4",
            "--seed",
            "3",
            "--dynamic",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    td = load_instances(out)
    assert td.batch_size == (4,) and td["starts"].shape == (4, 6, 2)
    # instance i is drawn from (seed, i) alone (sample_set), not from one running RNG
    assert (td == InstanceGenerator(20, 5, 6, dynamic=True, seed=3).sample_set(4)).all()


def test_generate_cli_reports_bad_input(tmp_path, capsys):
    rc = main(
        [
            "generate",
            "--map-size",
            "8",
            "--formation-size",
            "2",
            "--agents",
            "5",
            "--num",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 2
    assert "5 agents do not fit" in capsys.readouterr().err


def test_generate_cli_scattered_layout(tmp_path, capsys):
    base = ["generate", "layout=scattered", "map_size=12", "agents=4", "density=0.2", "seed=1"]
    assert main([*base, "num=3", f"out={tmp_path / 'a'}"]) == 0
    td = load_instances(tmp_path / "a")
    expected = InstanceGenerator(12, None, 4, density=0.2, seed=1, layout="scattered")
    assert (td == expected.sample_set(3)).all()
    assert (td["grid"].sum((1, 2)) == int(144 * 0.2)).all()  # obstacles anywhere
    # --key value flags and the prefix property hold as in the paper layout
    flags = ["--layout", "scattered", "--map-size", "12", "--agents", "4", "--density", "0.2"]
    assert main(["generate", *flags, "--seed", "1", "--num", "5", f"--out={tmp_path / 'b'}"]) == 0
    assert (load_instances(tmp_path / "b")[:3] == td).all()
    capsys.readouterr()
    # formation_size belongs to the paper layout; a layout typo names the accepted ones
    assert main([*base, "formation_size=3", "num=1", f"out={tmp_path / 'c'}"]) == 2
    assert "formation_size is a key of layout=paper" in capsys.readouterr().err
    assert main(["generate", "layout=movingai", "map_size=12", "agents=4", "num=1"]) == 2
    assert "layout must be one of paper, scattered, got 'movingai'" in capsys.readouterr().err
    assert main(["generate", "map_size=12", "agents=4", "num=1", f"out={tmp_path / 'd'}"]) == 2
    assert "needs formation_size=..." in capsys.readouterr().err  # the paper layout needs it
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_switch_step_zero_marks_an_instance_without_a_switch(tmp_path):
    """A mixed set (InstanceMixture) holds static instances beside dynamic ones as
    goals_switch = goals, switch_step = 0; any other switch_step 0 (or a negative) is refused."""
    a = parse_map("a.A.")
    td = make_instance_set(**a, goals_switch=a["goals"], switch_step=0)
    assert (load_instances(save_instances(td, tmp_path / "set")) == td).all()
    moved = td.clone()
    moved["goals_switch"] = torch.tensor([[[0, 3]]])
    with pytest.raises(ValueError, match=r"instance 0: switch_step 0 means no switch, but its"):
        validate_instances(moved)
    moved["switch_step"] = torch.tensor([-1])
    with pytest.raises(ValueError, match=r"values >= 1 \(or 0: no switch\), got \[-1\]"):
        validate_instances(moved)
