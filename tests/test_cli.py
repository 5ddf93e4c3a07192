"""The ``maif`` command line a researcher expects (issue 11 items 5, 7, 12): version, help of
every command on stdout, the resolved config, rejected config typos, one argument style."""

from __future__ import annotations

import pytest

from maif import __version__
from maif.cli import COMMANDS, main
from maif.data import load_instances


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"maif {__version__}"


def test_top_level_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {name} " in out for name in COMMANDS)


@pytest.mark.parametrize("name", sorted(COMMANDS))
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_every_command_help_on_stdout(name, flag, capsys):
    assert main([name, flag]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    out = captured.out
    assert out.startswith(f"usage: maif {name}")
    assert "keys (key=default" in out and "example" in out
    assert f"\n  maif {name} " in out  # an example to copy
    assert ">>>" not in out  # not a docstring


def test_train_help_lists_every_schema_key_with_its_default(capsys):
    from maif.trainers.config import schema_keys

    assert main(["train", "--help"]) == 0
    out = capsys.readouterr().out
    assert "optim.lr=0.0003" in out and "Adam learning rate" in out
    assert all(f"  {key}=" in out for key, _, _ in schema_keys())


@pytest.mark.parametrize("how", [["--cfg", "job"], ["print_config=true"]])
def test_train_prints_the_resolved_config(how, tmp_path, capsys):
    out_dir = tmp_path / "run"
    argv = ["train", *how, "experiment=smoke", f"out_dir={out_dir}", "optim.lr=0.0123"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "experiment: smoke" in text and "lr: 0.0123" in text
    assert not out_dir.exists()  # printed, not trained


@pytest.mark.parametrize("key", ["optim.lrr", "+optim.lrr", "++optim.lrr"])
def test_config_typos_are_rejected_with_a_suggestion(key, capsys):
    assert main(["train", "experiment=smoke", f"{key}=1e-3", "--cfg", "job"]) == 2
    err = capsys.readouterr().err
    assert "unknown config key 'optim.lrr'" in err and "did you mean optim.lr?" in err


def test_config_typo_in_a_field_name_alone():
    from maif.trainers import load_config

    with pytest.raises(ValueError, match=r"did you mean optim\.lr\?"):
        load_config(["experiment=smoke", "lr=0.1"])
    with pytest.raises(ValueError, match="unknown config key 'fo'"):
        load_config(["experiment=smoke", "+fo=1"])


def test_generate_key_value_and_flags_agree(tmp_path):
    kv = ["map_size=12", "formation_size=3", "agents=3", "num=3", "seed=5", "dynamic=true"]
    assert main(["generate", *kv, f"out={tmp_path / 'a'}"]) == 0
    flags = ["--map-size", "12", "--formation-size=3", "--agents", "3", "--num", "3"]
    assert main(["generate", *flags, "--seed", "5", "--dynamic", f"--out={tmp_path / 'b'}"]) == 0
    assert (load_instances(tmp_path / "a") == load_instances(tmp_path / "b")).all()


def test_generate_bad_keys(tmp_path, capsys):
    assert main(["generate", "map_size=12", f"out={tmp_path}"]) == 2
    assert "needs formation_size=..." in capsys.readouterr().err
    assert main(["generate", "--map-sise", "12"]) == 2
    assert "unknown key 'map_sise'" in capsys.readouterr().err


def test_generate_smaller_set_is_a_prefix(tmp_path):
    base = ["generate", "map_size=14", "formation_size=3", "agents=4", "seed=2"]
    assert main([*base, "num=3", f"out={tmp_path / 'small'}"]) == 0
    assert main([*base, "num=8", f"out={tmp_path / 'big'}"]) == 0
    small, big = load_instances(tmp_path / "small"), load_instances(tmp_path / "big")
    assert (big[:3] == small).all()
    assert not (big[3]["grid"] == big[0]["grid"]).all()  # instances still differ
    assert main([*base[:-1], "seed=3", "num=3", f"out={tmp_path / 'other'}"]) == 0
    assert not (load_instances(tmp_path / "other")["grid"] == small["grid"]).all()
