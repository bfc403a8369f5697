"""Recorded-run benchmark: real-time factor of a layup run and where the time goes.

A layup run (93 s of task time at 1 kHz) replayed from a recorded trace, with logs
(MCAP + RRD) and without; target >= 10x real time on one core. The split per tick:
input (trace + recording), executor, command (IK and limits), physics (pybullet step),
read + scoring, logging.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

from csa_cli.learn import learn_task  # noqa: E402
from csa_cli.run import RunOptions, run_task  # noqa: E402


def main() -> dict:
    out: dict = {}
    print("csa run: a recorded layup run (93 s of task time at 1 kHz)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = tmp / "layup.model"
        learn_task(ROOT / "tasks/layup.yaml", model)
        first = run_task(model, tmp / "expert", RunOptions(operator="expert", formats=()))
        trace = str(tmp / "expert" / "input.csv")
        for label, formats in (("with logs (mcap+rrd)", ("mcap", "rrd")), ("no logs", ())):
            s = run_task(model, tmp / label.split()[0], RunOptions(trace=trace, formats=formats))
            assert s["quality"] == first["quality"]
            rtf = s["real_time_factor"]
            out[label] = {"real_time_factor": rtf, "wall_s": s["wall_time_s"],
                          "split_us": s["timing_us_per_tick"]}  # fmt: skip
            print(row(f"real-time factor, {label}", f"{rtf:.1f}x", "target >= 10x", rtf >= 10))
            split = s["timing_us_per_tick"]
            total = sum(split.values())
            parts = ", ".join(f"{k} {v:.0f}" for k, v in split.items())
            print(f"      us per tick: {parts} (sum {total:.0f})")
    return out


if __name__ == "__main__":
    main()
