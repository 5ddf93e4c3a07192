"""``solver.mix_lambda``: the preference rules of :mod:`maif.trainers.calibration`."""

from __future__ import annotations

import hashlib

import pytest
import torch

from maif.data import save_instances
from maif.envs import InstanceGenerator
from maif.evaluation.solvers import make_solver
from maif.solvers.learned import PACKAGED_CHECKPOINT
from maif.trainers.calibration import (
    MOVE_COST,
    PreferenceCalibration,
    analytic_network_preference,
    calibrate_main,
    calibrate_preferences,
    calibration_of,
    instance_settings,
    start_layouts,
)
from maif.trainers.checkpoint import read_checkpoint, write_checkpoint


@pytest.mark.parametrize("lam", [0.0, 0.1, 0.5, 0.9, 0.93, 1.0])
def test_analytic_rule_inverts_the_return_scale(lam):
    # omega(lam) weighs T by c * lam and F_avg by (1 - lam): it optimises MIX(mu) with this mu
    mu = MOVE_COST * lam / (MOVE_COST * lam + 1 - lam) if lam < 1 else 1.0
    assert analytic_network_preference(mu) == pytest.approx(lam)


def test_analytic_rule_rejects_out_of_range():
    with pytest.raises(ValueError, match=r"mix_lambda must lie in \[0, 1\], got 1.5"):
        analytic_network_preference(1.5)


def _table(**kw) -> PreferenceCalibration:
    base = dict(
        preferences=(0.3, 0.5, 0.9, 0.97),
        success_rate=(0.2, 0.87, 1.0, 0.97),
        makespan=(90.0, 60.0, 55.0, 50.0),
        f_avg=(1.0, 30.0, 17.8, 66.4),
        num_instances=30,
    )
    return PreferenceCalibration(**{**base, **kw})


def test_calibrated_rule_success_first_then_lowest_mix():
    cal = _table()
    # 0.3 has the lowest MIX(0.5) (45.5) but solves 20 %: out; 0.5 is 0.13 below the best: out
    assert cal.mix(0.5) == pytest.approx([45.5, 45.0, 36.4, 58.2])
    assert cal.network_preference(0.5) == 0.9
    assert cal.network_preference(1.0) == 0.97  # within the 0.05 tolerance, shortest makespan
    assert _table(success_tolerance=0.0).network_preference(1.0) == 0.9
    assert _table(success_tolerance=1.0).network_preference(0.0) == 0.3


def test_calibrated_rule_errors():
    with pytest.raises(ValueError, match="no preference that solved"):
        _table(makespan=(None,) * 4, f_avg=(None,) * 4).network_preference(0.5)
    with pytest.raises(ValueError, match="success_rate has 1 entries, preferences has 4"):
        _table(success_rate=(1.0,))
    with pytest.raises(ValueError, match="malformed preference calibration table"):
        PreferenceCalibration.from_dict({"preferences": [0.5]})


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow
def test_mix_lambda_through_the_solver_and_maif_calibrate(tmp_path):
    insts = tmp_path / "val"
    save_instances(InstanceGenerator(8, 2, 2, seed=0).sample(3), insts)
    # the shipped model carries a table measured on 32x32 / 10 (benchmarks/README.md)
    shipped = make_solver("mfceq", mix_lambda=0.5)
    table = PreferenceCalibration.from_dict(read_checkpoint(PACKAGED_CHECKPOINT)["calibration"])
    assert shipped.preference_rule == "calibrated"
    assert shipped.preference == table.network_preference(0.5)
    # a checkpoint without a table: the analytic rule
    state = read_checkpoint(PACKAGED_CHECKPOINT)
    del state["calibration"], state["maif_checkpoint"]
    bare = write_checkpoint(state, tmp_path / "bare.pt")
    solver = make_solver("mfceq", checkpoint=str(bare), mix_lambda=0.5)
    assert solver.preference_rule == "analytic"
    assert solver.preference == pytest.approx(analytic_network_preference(0.5))
    with pytest.raises(ValueError, match="not both"):
        make_solver("mfceq", mix_lambda=0.5, preference=0.5)

    before = _digest(bare)
    out = tmp_path / "calibrated.pt"
    argv = [f"instances={insts}", f"out={out}", "preferences=[0.2,0.9]", "beta=null"]
    assert calibrate_main([f"checkpoint={bare}", *argv]) == 0
    assert _digest(bare) == before  # the input is never modified
    state = read_checkpoint(out)
    table = PreferenceCalibration.from_dict(state["calibration"])
    assert table.preferences == (0.2, 0.9) and table.num_instances == 3 and table.beta is None
    solver = make_solver("mfceq", checkpoint=str(out), mix_lambda=0.5)
    assert solver.preference_rule == "calibrated"
    assert solver.preference == table.network_preference(0.5)

    with pytest.raises(ValueError, match="exists; pass overwrite=true"):
        calibrate_main([f"checkpoint={bare}", *argv])
    with pytest.raises(ValueError, match="is the input checkpoint"):
        calibrate_main([f"checkpoint={out}", f"instances={insts}", f"out={out}", "overwrite=true"])
    with pytest.raises(ValueError, match="unknown key"):
        calibrate_main([f"checkpoint={out}", "instance=x", "out=y"])


def _instances(starts, goals):
    from tensordict import TensorDict

    s, g = torch.tensor([starts]), torch.tensor([goals])
    return TensorDict(
        {"grid": torch.zeros(1, 6, 6, dtype=torch.bool), "starts": s, "goals": g}, [1]
    )


def test_start_layouts_tell_a_translated_formation_from_a_scattered_one():
    paper = InstanceGenerator(10, 3, 3, seed=0).sample(3)
    scattered = InstanceGenerator(10, num_agents=3, seed=0, layout="scattered").sample(3)
    assert start_layouts(torch.cat([paper, scattered])) == ["paper"] * 3 + ["scattered"] * 3
    # the same cells with two goals swapped: the shape is kept, the formation is not
    assert start_layouts(_instances([[0, 0], [0, 1]], [[4, 4], [4, 5]])) == ["paper"]
    assert start_layouts(_instances([[0, 0], [0, 1]], [[4, 5], [4, 4]])) == ["scattered"]


def test_calibration_of_prefers_the_layouts_own_table():
    general, own = _table().to_dict(), _table(preferences=(0.1, 0.2, 0.3, 0.4)).to_dict()
    state = {"calibration": general, "calibration_by_layout": {"scattered": own}}
    assert calibration_of(state, "scattered").preferences == (0.1, 0.2, 0.3, 0.4)
    assert calibration_of(state, "paper") == calibration_of(state) == _table()
    assert calibration_of({"calibration_by_layout": {"scattered": own}}, "paper") is None
    with pytest.raises(ValueError, match="layout must be one of paper, scattered .*got 'corner'"):
        calibration_of(state, "corner")
    with pytest.raises(ValueError, match=r"keyed by paper, scattered, got \['dense'\]"):
        calibration_of({"calibration_by_layout": {"dense": own}}, "paper")


def test_the_solver_runs_each_instance_at_its_layouts_preference(tmp_path):
    state = read_checkpoint(PACKAGED_CHECKPOINT)
    state.pop("maif_checkpoint")
    # hand-made tables: the general one picks 0.9 for MIX(0.5), the scattered one 0.3
    state["calibration"] = _table().to_dict()
    cheap = _table(success_rate=(1.0,) * 4, makespan=(10.0, 60.0, 55.0, 50.0))  # 0.3: MIX 5.5
    state["calibration_by_layout"] = {"scattered": cheap.to_dict()}
    ck = str(write_checkpoint(state, tmp_path / "two_tables.pt"))
    paper = InstanceGenerator(10, 3, 3, seed=1).sample(3)
    scattered = InstanceGenerator(10, num_agents=3, seed=1, layout="scattered").sample(2)
    mixed = torch.cat([paper[:2], scattered, paper[2:]])
    solver = make_solver("mfceq", checkpoint=ck, mix_lambda=0.5, max_steps=24)
    assert (solver.preference, solver.preference_rule) == (0.9, "calibrated")
    assert solver.layout_preferences == {
        "paper": (0.9, "calibrated"),
        "scattered": (0.3, "calibrated for the scattered layout"),
    }
    assert solver.network_preferences(mixed) == [0.9, 0.9, 0.3, 0.3, 0.9]
    plans = solver.solve_set(mixed)
    # each instance's plan is the one of its layout's preference, in the set's order
    at = {
        lam: make_solver("mfceq", checkpoint=ck, preference=lam, max_steps=24) for lam in (0.3, 0.9)
    }
    expected = at[0.9].solve_set(paper), at[0.3].solve_set(scattered)
    for got, want in zip(plans, [*expected[0][:2], *expected[1], expected[0][2]], strict=True):
        assert got.status == want.status
        if want.paths is not None:
            assert (got.paths == want.paths).all()


@pytest.mark.slow
def test_maif_calibrate_layout_keeps_the_other_tables(tmp_path):
    paper, scattered = tmp_path / "paper", tmp_path / "scattered"
    save_instances(InstanceGenerator(8, 2, 2, seed=0).sample(2), paper)
    save_instances(
        InstanceGenerator(8, num_agents=2, seed=0, layout="scattered").sample(2), scattered
    )
    common = ["preferences=[0.2,0.9]", "beta=null"]
    general = tmp_path / "general.pt"
    assert calibrate_main([f"instances={paper}", f"out={general}", *common]) == 0
    both = tmp_path / "both.pt"
    argv = [f"checkpoint={general}", f"instances={scattered}", "layout=scattered", f"out={both}"]
    assert calibrate_main([*argv, *common]) == 0
    state = read_checkpoint(both)
    assert state["calibration"] == read_checkpoint(general)["calibration"]
    assert set(state["calibration_by_layout"]) == {"scattered"}
    assert state["calibration_by_layout"]["scattered"]["source"] == str(scattered)
    with pytest.raises(
        ValueError, match=r"layout=paper: 2 of the 2 instances .* \(first: instance 0\)"
    ):
        calibrate_main(
            [
                f"checkpoint={general}",
                f"instances={scattered}",
                "layout=paper",
                f"out={tmp_path / 'x.pt'}",
                *common,
            ]
        )
    with pytest.raises(ValueError, match="layout must be one of paper, scattered"):
        calibrate_main([f"instances={paper}", "layout=random", f"out={tmp_path / 'y.pt'}"])


def test_instance_settings_and_the_settings_own_table():
    paper = InstanceGenerator(10, 3, 3, seed=0).sample(2)
    scattered = InstanceGenerator(10, num_agents=3, seed=0, layout="scattered").sample(1)
    assert instance_settings(torch.cat([paper, scattered])) == [
        "10x10/3/paper",
        "10x10/3/paper",
        "10x10/3/scattered",
    ]
    general, own = _table().to_dict(), _table(preferences=(0.1, 0.2, 0.3, 0.4)).to_dict()
    state = {"calibration": general, "calibration_by_setting": {"10x10/3/paper": own}}
    assert calibration_of(state, "paper", "10x10/3/paper").preferences == (0.1, 0.2, 0.3, 0.4)
    assert calibration_of(state, "paper", "12x12/3/paper") == _table()  # not this setting's
    assert calibration_of(state, "paper") == _table()
    for bad in ({"10x10/3": own}, {"10x10/3/dense": own}, [own]):
        with pytest.raises(ValueError, match="malformed 'calibration_by_setting'.*'HxW/M/layout'"):
            calibration_of({"calibration": general, "calibration_by_setting": bad}, setting="x")


def test_the_solver_runs_a_setting_at_its_own_tables_preference(tmp_path):
    state = read_checkpoint(PACKAGED_CHECKPOINT)
    state.pop("maif_checkpoint")
    state.pop("calibration_by_layout", None)
    state["calibration"] = _table().to_dict()  # picks 0.9 for MIX(0.5)
    cheap = _table(success_rate=(1.0,) * 4, makespan=(10.0, 60.0, 55.0, 50.0))  # picks 0.3
    state["calibration_by_setting"] = {"10x10/3/paper": cheap.to_dict()}
    ck = str(write_checkpoint(state, tmp_path / "setting.pt"))
    solver = make_solver("mfceq", checkpoint=ck, mix_lambda=0.5, max_steps=24)
    assert solver.setting_preferences == {"10x10/3/paper": (0.3, "calibrated for 10x10/3/paper")}
    paper = InstanceGenerator(10, 3, 3, seed=1).sample(2)
    scattered = InstanceGenerator(10, num_agents=3, seed=1, layout="scattered").sample(1)
    assert solver.network_preferences(torch.cat([paper, scattered])) == [0.3, 0.3, 0.9]
    other = InstanceGenerator(12, 3, 3, seed=1).sample(2)  # another map size: the general table
    assert solver.network_preferences(other) == [0.9, 0.9]
    four = InstanceGenerator(10, 3, 4, seed=1).sample(1)  # another team size
    assert solver.network_preferences(four) == [0.9]
    # a formation switch is a setting of its own: the static table does not apply to it ...
    dynamic = InstanceGenerator(10, 3, 3, seed=1, dynamic=True).sample(1)
    assert instance_settings(dynamic) == ["10x10/3/paper/dynamic"]
    assert solver.network_preferences(dynamic) == [0.9]
    # ... and its own table does, to it only
    state["calibration_by_setting"] = {"10x10/3/paper/dynamic": cheap.to_dict()}
    ck_dyn = str(write_checkpoint(state, tmp_path / "dynamic.pt"))
    solver_dyn = make_solver("mfceq", checkpoint=ck_dyn, mix_lambda=0.5, max_steps=24)
    assert solver_dyn.network_preferences(torch.cat([paper[:1], paper[:1]])) == [0.9, 0.9]
    assert solver_dyn.network_preferences(dynamic) == [0.3]
    # the raw preference ignores every table
    raw = make_solver("mfceq", checkpoint=ck, preference=0.6, max_steps=24)
    assert raw.network_preferences(paper) == [0.6, 0.6]
    plans = solver.solve_set(paper)
    want = make_solver("mfceq", checkpoint=ck, preference=0.3, max_steps=24).solve_set(paper)
    for got, exp in zip(plans, want, strict=True):
        assert got.status == exp.status
        if exp.paths is not None:
            assert (got.paths == exp.paths).all()


def test_maif_calibrate_setting_keeps_the_other_tables(tmp_path):
    paper, mixed = tmp_path / "paper", tmp_path / "mixed"
    save_instances(InstanceGenerator(8, 2, 2, seed=0).sample(2), paper)
    scattered = InstanceGenerator(8, num_agents=2, seed=0, layout="scattered").sample(1)
    save_instances(torch.cat([InstanceGenerator(8, 2, 2, seed=0).sample(1), scattered]), mixed)
    common = ["preferences=[0.2,0.9]", "beta=null"]
    out = tmp_path / "setting.pt"
    argv = [f"instances={paper}", "setting=true", f"out={out}", *common]
    assert calibrate_main(argv) == 0
    state, shipped = read_checkpoint(out), read_checkpoint(PACKAGED_CHECKPOINT)
    assert state["calibration"] == shipped["calibration"]  # the general table is kept
    assert state.get("calibration_by_layout") == shipped.get("calibration_by_layout")
    tables, before = state["calibration_by_setting"], shipped.get("calibration_by_setting", {})
    assert set(tables) == {*before, "8x8/2/paper"}  # the shipped settings' tables are kept
    assert all(tables[k] == before[k] for k in before)
    assert tuple(tables["8x8/2/paper"]["preferences"]) == (0.2, 0.9)
    with pytest.raises(ValueError, match=r"instance 1 of .* is of '8x8/2/scattered', instance 0"):
        calibrate_main([f"instances={mixed}", "setting=true", f"out={tmp_path / 'x.pt'}"])
    with pytest.raises(ValueError, match="give layout=... or setting=true, not both"):
        calibrate_main([f"instances={paper}", "setting=true", "layout=paper", "out=y.pt"])
    with pytest.raises(ValueError, match="setting must be true or false, got 'yes'"):
        calibrate_main([f"instances={paper}", "setting=yes", "out=y.pt"])


def test_pooled_tables_are_the_tables_of_the_union(tmp_path):
    """Pooling two tables equals calibrating on the concatenated validation set."""
    from maif.solvers.learned import load_policy_network

    net, fov = load_policy_network(PACKAGED_CHECKPOINT)
    a = InstanceGenerator(10, 3, 3, seed=3).sample(3)
    b = InstanceGenerator(10, 3, 3, seed=4).sample(2)
    kw = dict(fov=fov, preferences=(0.3, 0.65), max_steps=40, beta=None)  # greedy: no draws
    both = calibrate_preferences(net, torch.cat([a, b]), **kw)
    pooled = calibrate_preferences(net, a, **kw).pooled(calibrate_preferences(net, b, **kw))
    assert pooled.num_instances == 5 and pooled.success_rate == pytest.approx(both.success_rate)
    for got, want in ((pooled.makespan, both.makespan), (pooled.f_avg, both.f_avg)):
        assert [g is None for g in got] == [w is None for w in want]
        assert [g for g in got if g is not None] == pytest.approx(
            [w for w in want if w is not None]
        )
    with pytest.raises(ValueError, match="same preferences and beta"):
        pooled.pooled(_table())
