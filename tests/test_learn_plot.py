"""``csa learn --plot``: what was learned, readable. The segments by name, the rollouts'
deviation from the reference on an axis of its own (in mm), no text over other text
(the title and the legend included), PNG at 300 dpi or SVG or PDF by the suffix, the
same bytes for the same model, and another file never replaced."""

from __future__ import annotations

import re

import numpy as np
from conftest import ROOT
from figure_checks import assert_text_apart

from csa_cli.cli import main
from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_segments
from csa_cli.plots import plot_model


def _plot(name, out):
    task = load_task(ROOT / "tasks" / f"{name}.yaml")
    segments, refs = learn_segments(task)
    plot_model(task, segments, refs, out)
    return task, segments


def _panel(fig, label: str):
    (ax,) = [ax for ax in fig.axes if ax.get_ylabel().replace("\n", " ") == label]
    return ax


def test_learn_plot_names_segments_and_keeps_text_apart(tmp_path, saved):
    """Layup: 30 segments, the lifts too short for their names."""
    task, _ = _plot("layup", tmp_path / "p.png")
    ((fmt, fig),) = saved
    assert fmt == "png"
    assert_text_apart(fig)
    shown = {t.get_text() for t in _panel(fig, "segment").texts}
    names = {s.name for s in task.segments}
    assert shown <= names
    assert {n for n in names if not n.startswith("lift")} <= shown, sorted(shown)
    title = fig.get_suptitle()
    assert task.name in title and "waypoints" in title


def test_learn_plot_deviation_is_the_rollout_minus_the_reference(tmp_path, saved):
    task, _ = _plot("rivets", tmp_path / "p.png")
    ((_, fig),) = saved
    assert_text_apart(fig)
    assert {t.get_text() for t in _panel(fig, "segment").texts} == {s.name for s in task.segments}
    dev = _panel(fig, "rollout − reference (mm)")
    z = _panel(fig, "z (m)")
    lines = {ln.get_label(): ln for ln in dev.get_lines() if not ln.get_label().startswith("_")}
    assert set(lines) == {f"{v} {d}" for v in "xyz" for d in ("forward", "backward")}
    assert dev.get_legend() is not None
    worst = max(np.abs(ln.get_ydata()).max() for ln in lines.values())
    # the DMPs follow the minimum-jerk reference to within a micrometre, yet not exactly:
    # the difference is invisible on the z panel's scale (decimetres) and plain here
    assert 1e-5 < worst < 1e-2, worst
    assert worst * 1e-3 < 1e-4 * np.ptp(z.get_ylim())


def test_learn_plot_formats_by_suffix_and_the_same_bytes(tmp_path):
    """The same model, the same bytes; an SVG's clip ids aside: matplotlib names a clip
    box by a hash of its floats, whose last bits its constrained layout does not keep
    from one figure to the next (the drawn coordinates, printed to 6 decimals, are the
    same)."""
    ids = re.compile(rb"\bp[0-9a-f]{10}\b")  # (the clip ids: "p" and 10 hex digits)
    for suffix, head in ((".svg", b"<?xml"), (".pdf", b"%PDF-")):
        a, b = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
        _plot("sanding", a)
        _plot("sanding", b)
        assert a.read_bytes().startswith(head)
        assert ids.sub(b"p", a.read_bytes()) == ids.sub(b"p", b.read_bytes()), suffix
    assert len(ids.findall((tmp_path / "a.svg").read_bytes())) > 10
    _plot("sanding", tmp_path / "c.png")
    png = (tmp_path / "c.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    i = png.index(b"pHYs")  # pixels per metre: 300 dpi
    assert round(int.from_bytes(png[i + 4 : i + 8], "big") * 0.0254) == 300


def test_cli_plot_never_replaces_another_file(tmp_path, capsys):
    notes = tmp_path / "notes.svg"
    notes.write_text("my notes, not a figure\n")
    code = main(["learn", "--allow-outside", str(ROOT / "tasks/sanding.yaml"),
                 "-o", str(tmp_path / "s.model"), "--plot", str(notes)])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "notes.svg" in err and "not a SVG file" in err
    assert notes.read_text() == "my notes, not a figure\n"
    assert not (tmp_path / "s.model").exists()
