"""Issue 15, nineteenth session: which preference rule holds up on instances it did not see?

Two-fold cross-validation of ``solver.mix_lambda``'s rules on the per-setting tables of the
eighteenth session: for each of the 13 static settings, the 50-instance table of
``calibrate18.sh`` (``runs/cal18/all.pt``) and the 100-instance one of ``calibrate18b.sh``
(``runs/cal18b/after_L32_M10_scattered.pt``, before pooling) are independent validation sets of
the fifth model (the same 21 preferences, beta 50). A rule picks a preference on one table and
is scored on the other (both ways, weighted by the scored set's size, so each setting counts
once): summed success over the 13 settings, and the mean MIX(0.5) over them. No test instance
is involved. Runs in seconds (reads two checkpoints).

Rules: the shipped one (lowest MIX among the preferences within ``tol`` of the best success;
``tol`` 0.05), the same with the success smoothed over a preference and its grid neighbours
(mean or min of the three), one preference per layout (the tables of all settings of a layout
pooled, ``PreferenceCalibration.pooled``), and fixed preferences.
"""

from __future__ import annotations

import sys

from maif.trainers.calibration import SETTING_TABLES_KEY, PreferenceCalibration
from maif.trainers.checkpoint import read_checkpoint

A = "runs/cal18/all.pt"
B = "runs/cal18b/after_L32_M10_scattered.pt"
MU = 0.5


def smooth(success: list[float], kind: str) -> list[float]:
    if kind == "raw":
        return success
    out = []
    for k in range(len(success)):
        w = success[max(0, k - 1) : k + 2]
        out.append(min(w) if kind == "min" else sum(w) / len(w))
    return out


def pick(table: PreferenceCalibration, kind: str, tol: float) -> int:
    mix = table.mix(MU)
    s = smooth(list(table.success_rate), kind)
    solved = [k for k, m in enumerate(mix) if m is not None]
    best = max(s[k] for k in solved)
    return min((k for k in solved if s[k] >= best - tol), key=lambda k: (mix[k], k))


def pooled(tables: list[PreferenceCalibration]) -> PreferenceCalibration:
    out = tables[0]
    for t in tables[1:]:
        out = out.pooled(t)
    return out


def main() -> None:
    a = read_checkpoint(sys.argv[1] if len(sys.argv) > 1 else A)[SETTING_TABLES_KEY]
    b = read_checkpoint(sys.argv[2] if len(sys.argv) > 2 else B)[SETTING_TABLES_KEY]
    keys = [k for k in sorted(a) if k in b and b[k] != a[k]]  # the remeasured static settings
    tables = {
        k: (PreferenceCalibration.from_dict(a[k]), PreferenceCalibration.from_dict(b[k]))
        for k in keys
    }
    layout = {k: k.split("/")[2] for k in keys}
    by_layout = {
        side: {
            lay: pooled([tables[k][side] for k in keys if layout[k] == lay])
            for lay in set(layout.values())
        }
        for side in (0, 1)
    }
    rules = [
        (f"per setting, {kind} success, tol {tol}", kind, tol, False)
        for kind in ("raw", "mean", "min")
        for tol in (0.0, 0.02, 0.05)
    ]
    rules += [
        (f"one per layout (pooled), tol {tol}", "raw", tol, True) for tol in (0.0, 0.02, 0.05)
    ]
    print(f"{len(keys)} settings: {', '.join(keys)}\n")
    print("| rule | summed success (of 13) | mean MIX(0.5) |\n|---|---|---|")
    for label, kind, tol, pool in rules:
        total = mix = 0.0
        for k in keys:
            for side in (0, 1):
                train = by_layout[side][layout[k]] if pool else tables[k][side]
                test = tables[k][1 - side]
                j = pick(train, kind, tol)
                weight = test.num_instances / (
                    tables[k][0].num_instances + tables[k][1].num_instances
                )
                total += weight * test.success_rate[j]
                mix += weight * test.mix(MU)[j] / len(keys)
        print(f"| {label} | {total:.3f} | {mix:.2f} |")
    for lam in (0.6, 0.65, 0.7, 0.75):
        total = mix = 0.0
        for k in keys:
            n = sum(t.num_instances for t in tables[k])
            for t in tables[k]:
                j = t.preferences.index(lam)
                total += t.num_instances / n * t.success_rate[j]
                mix += t.num_instances / n * t.mix(MU)[j] / len(keys)
        print(f"| fixed lam {lam} | {total:.3f} | {mix:.2f} |")


if __name__ == "__main__":
    main()
