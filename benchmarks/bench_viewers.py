"""The robot in the viewers: what its meshes and its tree add to the logs.

Figures, for a 20 s synthetic run at 1 kHz (every tick field, the arm's joint angles),
written by ``RunLogger.tick`` in the process (``background=False``: the figures are
the writers' own work; with the log-writer process, ``csa run``'s default on two CPUs
or more, it happens on another core) with the Panda and its pad tool from their URDF
(``Scene.robot_urdf``) and without:

- the size of each log, ``log.mcap``, ``log.rrd`` and ``log.ros2.mcap``, and what the
  robot adds (its meshes once, its tree per pose sample): MB;
- the write time of all three logs, s, and as a share of the run's 20 s (goal: the
  logs <= 10 % of the run time with the robot);
- reading the robot (URDF and meshes, ``robot_from_urdf``) the first time in a process
  and again (the meshes are cached), s;
- that the meshes are written once: ``/scene/robot`` messages in ``log.mcap`` (1).

Each write is done three times; the median is the figure. Run as ``python
benchmarks/bench_viewers.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import dataclasses
import pathlib
import statistics
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from csa_cli.logs import schema as S  # noqa: E402
from csa_cli.logs.logger import LOG_FILES, RunLogger  # noqa: E402
from csa_cli.logs.synthetic import synthetic_run, tick_records  # noqa: E402

SECONDS = 20.0
REPEATS = 3
FORMATS = ("mcap", "rrd", "ros2")
DEFAULT_FORMATS = ("mcap", "rrd")


def _urdf() -> str:
    from csa_cli.sim import panda, tools

    tool = tools.get_tool("pad")
    return panda.display_urdf(tool, *panda.tcp_transform(tool))


def _write(d: pathlib.Path, run, scene, formats=FORMATS) -> float:
    records = list(tick_records(run))
    t0 = time.perf_counter()
    logger = RunLogger(d, run.config, scene, formats, start_time_ns=1_700_000_000_000_000_000)
    for t, rec in records:
        logger.tick(t, rec)
    logger.close(run.summary)
    return time.perf_counter() - t0


def _robot_messages(path: pathlib.Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    ids = [c.id for c in summary.channels.values() if c.topic == S.TOPIC_ROBOT]
    return sum(summary.statistics.channel_message_counts.get(i, 0) for i in ids)


def main() -> dict:
    from csa_cli.logs.robot import _read_obj_cached, robot_from_urdf

    urdf = _urdf()
    _read_obj_cached.cache_clear()
    t0 = time.perf_counter()
    robot_from_urdf(urdf, S.JOINT_NAMES)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    robot_from_urdf(urdf, S.JOINT_NAMES)
    again = time.perf_counter() - t0

    run = synthetic_run(SECONDS)
    plain = dataclasses.replace(run.scene, link_names=())
    scenes = {"without robot": plain, "with robot": dataclasses.replace(plain, robot_urdf=urdf)}
    out: dict = {"robot_read_first_s": first, "robot_read_cached_s": again}
    print(f"the robot in the viewers ({SECONDS:g} s synthetic run at 1 kHz, writers inline)")
    print(f"  {'read URDF + meshes, first / cached':<44s} {first:8.3f} / {again:.3f} s")
    with tempfile.TemporaryDirectory() as tmp:
        for label, scene in scenes.items():
            times = []
            for k in range(REPEATS):
                d = pathlib.Path(tmp) / f"{label.replace(' ', '_')}_{k}"
                times.append(_write(d, run, scene))
            sizes = {fmt: (d / LOG_FILES[fmt]).stat().st_size / 1e6 for fmt in FORMATS}
            wall = statistics.median(times)
            share = 100.0 * wall / SECONDS
            out[label] = {"write_s": wall, "share_pct": share, "size_mb": sizes,
                          "robot_scene_messages": _robot_messages(d / "log.mcap")}  # fmt: skip
            size_text = ", ".join(f"{fmt} {mb:.2f}" for fmt, mb in sizes.items())
            print(f"  {label + ': sizes MB':<44s} {size_text}")
            ok = "  ok" if share <= 10.0 else "  MISSED"
            target = "   (goal <= 10 % with the robot)" if label == "with robot" else ""
            print(f"  {label + ': write all three, share of run':<44s} "
                  f"{wall:8.3f} s = {share:4.1f} %{target}{ok if target else ''}")  # fmt: skip
            times = [_write(pathlib.Path(tmp) / f"default_{label}_{k}", run, scene,
                            DEFAULT_FORMATS) for k in range(REPEATS)]  # fmt: skip
            wall = statistics.median(times)
            share = 100.0 * wall / SECONDS
            out[label]["default_formats_write_s"] = wall
            out[label]["default_formats_share_pct"] = share
            print(f"  {label + ': write mcap + rrd (the default)':<44s} "
                  f"{wall:8.3f} s = {share:4.1f} %")  # fmt: skip
    added = {f: out["with robot"]["size_mb"][f] - out["without robot"]["size_mb"][f]
             for f in FORMATS}  # fmt: skip
    out["robot_adds_mb"] = added
    print(f"  {'the robot adds, MB':<44s} " + ", ".join(f"{f} {v:+.2f}" for f, v in added.items()))
    n = out["with robot"]["robot_scene_messages"]
    print(f"  {'/scene/robot messages in log.mcap':<44s} {n:8d}   (goal: 1, once){'  ok' if n == 1 else '  MISSED'}")  # fmt: skip  # noqa: E501
    return out


if __name__ == "__main__":
    main()
