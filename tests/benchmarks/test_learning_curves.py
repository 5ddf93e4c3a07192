"""benchmarks/learning_curves.py: one run's figure and the comparison of several runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "learning_curves.py"


@pytest.fixture(scope="module")
def lc():
    spec = importlib.util.spec_from_file_location("learning_curves", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(root: Path, name: str, metrics: dict[str, list[tuple[int, float]]]) -> Path:
    for key, rows in metrics.items():
        f = root / name / "logs" / "default" / "scalars" / f"{key}.csv"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("".join(f"{x},{y}\n" for x, y in rows))
    return root / name


def test_read_scalars_keys_frames_and_values(lc, tmp_path):
    run = _run(tmp_path, "a", {"train/l_a": [(512, 3.0), (1024, 2.5)]})
    assert lc.read_scalars(run) == {"train/l_a": ([512.0, 1024.0], [3.0, 2.5])}
    with pytest.raises(ValueError, match="no CSV scalars"):
        lc.read_scalars(tmp_path / "empty")


def test_heldout_sets_are_read_nested_and_get_their_panels(lc, tmp_path, monkeypatch):
    run = _run(
        tmp_path,
        "a",
        {
            "train/success_rate": [(512, 0.5)],
            "eval/heldout/success_rate": [(512, 0.4)],
            "eval/heldout/v32/success_rate": [(512, 0.3)],
            "eval/heldout/v64/success_rate": [(512, 0.5)],
        },
    )
    keys = set(lc.read_scalars(run))
    assert keys == {
        "train/success_rate",
        "eval/heldout/success_rate",
        "eval/heldout/v32/success_rate",
        "eval/heldout/v64/success_rate",
    }
    import matplotlib.axes

    drawn = []
    real = matplotlib.axes.Axes.plot

    def spy(ax, *args, label=None, **kwargs):
        drawn.append(label)
        return real(ax, *args, label=label, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", spy)
    lc.plot(run, tmp_path / "a.png")
    # the success panel, then one line per held-out set; panels with nothing logged are left out
    assert drawn == [
        "train/success_rate",
        "eval/heldout/success_rate",
        "eval/heldout/v32/success_rate",
        "eval/heldout/v64/success_rate",
    ]
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"


def test_compare_writes_one_png_and_names_bad_input(lc, tmp_path):
    a = _run(tmp_path, "a", {"train/success_rate": [(512, 0.5), (1024, 0.75)]})
    b = _run(tmp_path, "b", {"train/success_rate": [(512, 0.25)], "train/l_a": [(512, 1.0)]})
    out = lc.main(
        [
            str(a),
            str(b),
            "--metrics",
            "train/success_rate",
            "train/l_a",
            "--labels",
            "A",
            "B",
            "--out",
            str(tmp_path / "c.png"),
        ]
    )
    assert out == 0 and (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="1 labels for 2 run directories"):
        lc.plot_compare([a, b], tmp_path / "d.png", labels=["A"])
    with pytest.raises(ValueError, match="no run logged 'eval/F_avg'"):
        lc.plot_compare([a, b], tmp_path / "d.png", metrics=("eval/F_avg",))
    assert not (tmp_path / "d.png").exists()
