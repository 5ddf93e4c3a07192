"""Every command of README.md runs as written, in order, on a fresh directory (issue 11 item 14).

Every fenced ``bash`` and ``python`` block of the README is extracted and run in order in one
temporary directory: bash lines as commands (``maif`` runs this checkout's code through ``python
-m maif.cli``, ``python3`` is this interpreter), python blocks as scripts. Sizes are shrunk so
the test stays small: ``maif generate`` writes at most ``SMALL_NUM`` instances (its instance
``i`` depends only on ``(seed, i)``, so the README's sets are prefixes of what it writes) and
``maif render`` draws at most ``SMALL_STEPS`` steps. Long commands are listed in ``SKIP`` with
the reason; the test fails when a skipped command is no longer in the README, or when any other
command exits non-zero or raises.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SMALL_NUM = 4
SMALL_STEPS = 24

#: command prefix -> why the README test does not run it
SKIP = {
    "python3 -m pip install": "sets up the machine (CI runs it before the tests)",
    "python3 -m pytest": "runs the test suite this test belongs to",
    "maif train experiment=default out_dir=runs/default ": "hours: the shipped model run",
    "maif train resume=runs/default": "needs the hours-long default run",
    "maif train experiment=default out_dir=runs/d2": "an hours-long run (W&B, 2 collectors)",
    "python3 examples/torchrl_vdn.py --instances sets/16x16_m4 ": (
        "5 CPU-minutes of training; tests/examples/test_torchrl_vdn.py runs it small"
    ),
}


def readme_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, body)`` of every fenced bash / python block, in order."""
    return [(m[1], m[2]) for m in re.finditer(r"^```(bash|python)\n(.*?)^```", text, re.M | re.S)]


def bash_commands(body: str) -> list[str]:
    """The commands of a bash block: continuations joined, comments dropped."""
    joined = re.sub(r"\\\n\s*", " ", body)
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            out.append(shlex.join(words))
    return out


def _skip_reason(command: str) -> str | None:
    return next((why for prefix, why in SKIP.items() if (command + " ").startswith(prefix)), None)


def _shrink(words: list[str]) -> list[str]:
    if words[:2] == ["maif", "generate"]:
        return [f"num={min(int(w[4:]), SMALL_NUM)}" if w.startswith("num=") else w for w in words]
    if words[:2] == ["maif", "render"] and not any(w.startswith("max_steps=") for w in words):
        return [*words, f"max_steps={SMALL_STEPS}"]
    return words


def _argv(command: str) -> list[str]:
    words = _shrink(shlex.split(command))
    if words[0] == "maif":
        return [sys.executable, "-m", "maif.cli", *words[1:]]
    if words[0] in ("python", "python3"):
        return [sys.executable, *words[1:]]
    raise AssertionError(f"README command {command!r}: add a runner for {words[0]!r}")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def test_readme_has_blocks_and_the_skip_list_is_current():
    blocks = readme_blocks(README.read_text())
    assert {lang for lang, _ in blocks} == {"bash", "python"}
    commands = [c for lang, body in blocks if lang == "bash" for c in bash_commands(body)]
    for prefix in SKIP:
        assert any((c + " ").startswith(prefix) for c in commands), f"stale SKIP entry {prefix!r}"


def test_bash_commands_parse():
    assert bash_commands("maif a x=1 \\\n    y=2  # note\n# only a comment\n") == ["maif a x=1 y=2"]


@pytest.mark.slow
def test_every_readme_block_runs_in_order(tmp_path):
    env, ran = _env(), []
    for lang, body in readme_blocks(README.read_text()):
        if lang == "python":
            steps = [("python block", [sys.executable, "-c", body])]
        else:
            steps = [(c, _argv(c)) for c in bash_commands(body) if _skip_reason(c) is None]
        for what, argv in steps:
            start = time.perf_counter()
            out = subprocess.run(
                argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
            )
            assert out.returncode == 0, (
                f"README {what} failed (exit {out.returncode}):\n"
                f"{body if lang == 'python' else ''}\n{out.stderr[-3000:]}"
            )
            ran.append(what)
            print(f"{time.perf_counter() - start:6.1f} s  {what}")  # shown with pytest -s
    assert len(ran) >= 10, ran
