"""csa.trace/1: reading, validation messages, zero-order hold, writing, round trips."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from conftest import FullDisk
from hypothesis import given, settings
from hypothesis import strategies as st

from csa_cli.devices.base import InputSample
from csa_cli.devices.trace import (
    MAGIC_LINE,
    TraceSource,
    TraceWriter,
    hold_index,
    parse_trace,
    read_trace,
    write_trace,
)
from csa_cli.errors import FormatError

GOOD = f"""{MAGIC_LINE}
# source: hand-written
t,ax,ay,az,buttons
0.05,0.1,0.2,0.3,0
0.10,-0.5,0.0,1.0,2
0.25,0.0,-1.0,0.25,3
"""


def write(tmp_path, text, name="trace.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


def test_reads_a_good_trace_with_comments_and_buttons(tmp_path):
    tr = read_trace(write(tmp_path, GOOD))
    assert tr.kind == "axes" and len(tr) == 3
    np.testing.assert_array_equal(tr.t, [0.05, 0.10, 0.25])
    np.testing.assert_array_equal(tr.axes[1], [-0.5, 0.0, 1.0])
    np.testing.assert_array_equal(tr.buttons, [0, 2, 3])
    assert tr.positions is None and tr.clipped == 0
    assert tr.comments == {"format": "csa.trace/1", "source": "hand-written"}


def test_kind_rules_axes_positions_both_and_columns_in_any_order(tmp_path):
    pos = read_trace(write(tmp_path, f"{MAGIC_LINE}\npz,t,px,py\n1.5,0,0.25,-3\n"))
    assert pos.kind == "positions" and pos.axes is None
    np.testing.assert_array_equal(pos.positions, [[0.25, -3.0, 1.5]])
    np.testing.assert_array_equal(pos.buttons, [0])  # no buttons column -> zeros
    both = read_trace(write(tmp_path, f"{MAGIC_LINE}\nt,ax,ay,az,px,py,pz\n0,0,0,0,1,2,3\n"))
    assert both.kind == "axes+positions"
    with pytest.raises(FormatError, match="positions only"):
        TraceSource(pos)


@pytest.mark.parametrize(
    "body, where, what",
    [
        ("t,ax,ay,az\n0,0,0,0\n0.1,nan,0,0\n", "row 4, column ax", "finite"),
        ("t,ax,ay,az\n0,0,0,0\n0.1,abc,0,0\n", "row 4, column ax", "expected a number, got 'abc'"),
        # float() takes these, a spreadsheet does not: '0_1' would replay as 1.0
        ("t,ax,ay,az\n0,0,0,0\n0.1,0_1,0,0\n", "row 4, column ax", "expected a number, got '0_1'"),
        ("t,ax,ay,az\n0,0,0,0\n0.1,\u0661,0,0\n", "row 4, column ax", "expected a number"),
        ("t,ax,ay,az\n0,0,0,0\n0,0,0,0\n", "row 4, column t", "strictly increasing"),
        ("t,ax,ay,az\n0.2,0,0,0\n0.1,0,0,0\n", "row 4, column t", "strictly increasing"),
        ("t,ax,ay,az\n-0.1,0,0,0\n", "row 3, column t", ">= 0"),
        ("t,ax,ay,az\n0,0,0\n", "row 3", "expected 4 values"),
        ("t,ax,ay\n0,0,0\n", "row 2", "missing az"),
        ("t,ax,ay,az,bx\n0,0,0,0,0\n", "row 2", "unknown column 'bx'"),
        ("t,ax,ay,az,ax\n0,0,0,0,0\n", "row 2", "appears twice"),
        ("ax,ay,az\n0,0,0\n", "row 2", "missing column 't'"),
        ("t,buttons\n0,1\n", "row 2", "needs axis columns"),
        ("t,ax,ay,az,buttons\n0,0,0,0,1.5\n", "row 3, column buttons", "whole number"),
        ("t,ax,ay,az,buttons\n0,0,0,0,-1\n", "row 3, column buttons", "whole number"),
        ("t,ax,ay,az,buttons\n0,0,0,0,4294967296\n", "row 3, column buttons", "32 bits"),
        ("t,ax,ay,az\n0,0,0,0\n\n0.1,0,0,0\n", "row 4", "empty line"),
        ("t,ax,ay,az\n0,0,0,0\n# late comment\n", "row 4", "only above the header"),
        ("t,ax,ay,az\n", "row 2", "no data rows"),
        ("t,px,py,pz\n0,0,inf,0\n", "row 3, column py", "finite"),
    ],
)
def test_bad_traces_name_file_row_and_column(tmp_path, body, where, what):
    path = write(tmp_path, f"{MAGIC_LINE}\n{body}")
    with pytest.raises(FormatError) as exc:
        read_trace(path)
    assert exc.value.source == str(path)
    assert exc.value.field == where
    assert what in exc.value.message
    assert exc.value.format() == f"{path}: {where}: {exc.value.message}"


def test_wrong_first_line_missing_file_and_header():
    with pytest.raises(FormatError, match="first line must be"):
        parse_trace("t,ax,ay,az\n0,0,0,0\n", "x.csv")
    with pytest.raises(FormatError, match="first line must be"):
        parse_trace("", "x.csv")
    with pytest.raises(FormatError, match="missing the header"):
        parse_trace(f"{MAGIC_LINE}\n# only comments\n", "x.csv")
    with pytest.raises(FormatError, match="file not found"):
        read_trace("/nonexistent/trace.csv")


def test_out_of_range_axes_are_clipped_and_counted_or_refused_when_strict(tmp_path):
    path = write(tmp_path, f"{MAGIC_LINE}\nt,ax,ay,az\n0,1.5,-2,0.5\n0.1,1,-1,0\n")
    tr = read_trace(path)
    assert tr.clipped == 2
    np.testing.assert_array_equal(tr.axes, [[1.0, -1.0, 0.5], [1.0, -1.0, 0.0]])
    assert TraceSource(path).info()["counters"]["clipped"] == 2
    with pytest.raises(FormatError) as exc:
        read_trace(path, strict=True)
    assert exc.value.field == "row 3, column ax" and "[-1, 1]" in exc.value.message


def test_zero_order_hold_is_causal_zero_before_first_sample_and_holds_the_last(tmp_path):
    src = TraceSource(write(tmp_path, GOOD))
    assert src.read(0.0) == InputSample(t=0.0, axes=(0.0, 0.0, 0.0), buttons=0, seq=-1)
    assert src.read(0.0499).axes == (0.0, 0.0, 0.0)
    s = src.read(0.05)
    assert (s.t, s.axes, s.buttons, s.seq, s.stale, s.age) == (
        0.05,
        (0.1, 0.2, 0.3),
        0,
        0,
        False,
        0,
    )
    assert src.read(0.0999).seq == 0
    assert src.read(0.1).axes == (-0.5, 0.0, 1.0) and src.read(0.1).buttons == 2
    assert src.read(0.2499).seq == 1
    assert src.read(0.25).seq == 2 and src.read(1e6).axes == (0.0, -1.0, 0.25)
    assert src.duration == 0.25
    info = src.info()
    assert info["kind"] == "trace" and info["rows"] == 3 and info["counters"]["reads"] == 9


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(0.0, 10.0), min_size=1, max_size=30, unique=True),
    st.floats(-1.0, 11.0),
)
def test_hold_index_is_the_last_sample_at_or_before(times, query):
    t = sorted(times)
    i = hold_index(t, query)
    if i < 0:
        assert query < t[0]
    else:
        assert t[i] <= query and (i == len(t) - 1 or t[i + 1] > query)


finite_unit = st.floats(-1.0, 1.0, allow_subnormal=True)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(st.floats(1e-9, 1.0), finite_unit, finite_unit, finite_unit, st.integers(0, 7)),
        min_size=1,
        max_size=40,
    )
)
def test_write_read_round_trip_is_bit_exact(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("rt") / "rt.csv"
    t = np.cumsum([r[0] for r in rows])  # strictly increasing, arbitrary fractions
    with TraceWriter(path, comments={"source": "hypothesis"}, flush_every=7) as w:
        for ti, (_, ax, ay, az, b) in zip(t, rows, strict=True):
            w.write(float(ti), (ax, ay, az), b)
    tr = read_trace(path, strict=True)
    assert [bits(x) for x in tr.t] == [bits(float(x)) for x in t]
    got = [bits(x) for x in tr.axes.ravel()]
    want = [bits(v) for r in rows for v in r[1:4]]
    assert got == want  # -0.0 and subnormals included
    assert tr.buttons.tolist() == [r[4] for r in rows]
    assert tr.comments["source"] == "hypothesis"


def test_writer_keeps_what_was_written_when_the_caller_reuses_its_buffer(tmp_path):
    """Rows are formatted a batch at a time: a list or array the caller changes after
    write() still gives the row it wrote."""
    path = tmp_path / "reuse.csv"
    buf = [0.25, -0.5, 0.0]
    arr = np.array([1.0, 2.0, 3.0])
    with TraceWriter(path, positions=True, flush_every=50) as w:
        for k in range(3):
            buf[0], arr[2] = 0.25 * k, 3.0 + k
            w.write(0.1 * k, buf, k, positions=arr)
    tr = read_trace(path)
    assert tr.axes[:, 0].tolist() == [0.0, 0.25, 0.5]
    assert tr.positions[:, 2].tolist() == [3.0, 4.0, 5.0]
    assert tr.buttons.tolist() == [0, 1, 2]


def test_write_trace_positions_round_trip_and_writer_checks_time(tmp_path):
    path = write(tmp_path, f"{MAGIC_LINE}\nt,ax,ay,az,px,py,pz,buttons\n0,0.1,0,0,1e-3,2,3,1\n")
    tr = read_trace(path)
    out = tmp_path / "copy.csv"
    write_trace(out, tr)
    tr2 = read_trace(out)
    np.testing.assert_array_equal(tr2.positions, tr.positions)
    np.testing.assert_array_equal(tr2.axes, tr.axes)
    with TraceWriter(tmp_path / "w.csv") as w:
        w.write(0.0, (0.0, 0.0, 0.0))
        with pytest.raises(ValueError, match="increase strictly"):
            w.write(0.0, (0.0, 0.0, 0.0))


def test_writer_is_atomic_discard_leaves_nothing_and_close_renames(tmp_path):
    path = tmp_path / "out.csv"
    w = TraceWriter(path)
    w.write(0.0, (0.5, 0.0, 0.0))
    assert not path.exists() and w.tmp_path.exists()
    w.close()
    assert path.exists() and not w.tmp_path.exists()
    assert read_trace(path).axes.tolist() == [[0.5, 0.0, 0.0]]
    w2 = TraceWriter(tmp_path / "gone.csv")
    w2.write(0.0, (0.1, 0.0, 0.0))
    w2.discard()
    assert list(tmp_path.iterdir()) == [path]
    with pytest.raises(RuntimeError), TraceWriter(tmp_path / "kept.csv") as w3:
        w3.write(0.0, (0.2, 0.0, 0.0))
        raise RuntimeError("run failed")
    assert read_trace(tmp_path / "kept.csv").axes.tolist() == [[0.2, 0.0, 0.0]]


KILLED = """
import os, signal, sys
from csa_cli.devices.trace import TraceWriter
w = TraceWriter(sys.argv[1], flush_every=100)
for k in range(250):
    w.write(k * 1e-3, (k / 1000.0, -k / 1000.0, 0.5), k % 4)
print(w.tmp_path, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_writer_leaves_a_readable_csv_of_the_flushed_rows(tmp_path):
    target = tmp_path / "rec.csv"
    proc = subprocess.run(
        [sys.executable, "-c", KILLED, str(target)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == -9
    partial = proc.stdout.strip()
    assert not target.exists()
    tr = read_trace(partial, strict=True)
    assert len(tr) == 200  # two flushes of whole rows; the last 50 were still buffered
    assert tr.axes[199].tolist() == [0.199, -0.199, 0.5] and tr.buttons[199] == 3
    assert math.isclose(tr.t[-1], 0.199)


def _both_paths(text: str, strict: bool = False):
    """parse_trace's at-once path and its row-by-row loop on the same text."""
    from csa_cli.devices import trace as T

    fast = T._parse_well_formed  # the real one; the loop runs when it returns None
    try:
        T._parse_well_formed = lambda *a: None
        slow = parse_trace(text, "x.csv", strict)
    finally:
        T._parse_well_formed = fast
    return parse_trace(text, "x.csv", strict), slow


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(
            st.floats(1e-9, 1.0),
            *[st.floats(-1.5, 1.5, allow_subnormal=True)] * 3,
            *[st.floats(-10.0, 10.0)] * 3,
            st.integers(0, 2**32 - 1),
        ),
        min_size=1,
        max_size=30,
    ),
    st.sampled_from(
        [
            "t,ax,ay,az,buttons",
            "buttons,az,t,ay,ax",
            "t,px,py,pz",
            "t,ax,ay,az,px,py,pz",
            "t, ax ,ay,az",
        ]
    ),  # fmt: skip
    st.sampled_from(["", "\n", "\n\n  \n", "   \n"]),
    st.booleans(),
)
def test_the_at_once_parse_gives_what_the_row_loop_gives(rows, header, tail, spaced):
    cols = [c.strip() for c in header.split(",")]
    t = np.cumsum([r[0] for r in rows])
    lines = [MAGIC_LINE, "# k: v", header]
    for ti, (_, ax, ay, az, px, py, pz, b) in zip(t, rows, strict=True):
        val = {"t": repr(float(ti)), "ax": repr(ax), "ay": repr(ay), "az": repr(az),
               "px": repr(px), "py": repr(py), "pz": repr(pz), "buttons": str(b)}  # fmt: skip
        cells = [val[c] for c in cols]
        lines.append(",".join(f" {c} " if spaced and c != "buttons" else c for c in cells))
    text = "\n".join(lines) + "\n" + tail
    fast, slow = _both_paths(text)
    for name in ("t", "axes", "positions", "buttons"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert (a is None) == (b is None)
        if a is not None:
            assert a.dtype == b.dtype and a.shape == b.shape
            assert a.tobytes() == b.tobytes()  # bit for bit, -0.0 included
    assert (fast.kind, fast.clipped, fast.comments) == (slow.kind, slow.clipped, slow.comments)


def test_the_at_once_parse_takes_a_written_trace_and_leaves_errors_to_the_loop(tmp_path):
    from csa_cli.devices import trace as T

    path = tmp_path / "w.csv"
    with TraceWriter(path) as w:
        for k in range(1, 200):
            w.write(k * 1e-3, (0.1 * (k % 3), -0.2, 0.0), k % 4)
    head, rows = path.read_text().split("t,ax,ay,az,buttons\n")
    rows = rows.splitlines()
    assert T._parse_well_formed(rows, {"t": 0, "ax": 1, "ay": 2, "az": 3, "buttons": 4}, 5,
                                False) is not None  # fmt: skip
    # anything the loop reports is left to it: its message names the row
    for bad, what in (
        ("0.5,nan,0,0,0", "finite"),
        ("0.5,0,0,0", "expected 5 values"),
        ("0.0001,0,0,0,0", "strictly increasing"),
        ("0.5,0,0,0,x", "bitmask"),
    ):
        text = head + "t,ax,ay,az,buttons\n" + "\n".join(rows[:50] + [bad] + rows[60:]) + "\n"
        with pytest.raises(FormatError, match=what) as e:
            parse_trace(text, "x.csv")
        row = len(head.splitlines()) + 1 + 50 + 1  # the head, the column names, 50 rows
        assert f"row {row}" in str(e.value) and f"row {row}0" not in str(e.value)


def test_a_unicode_digit_in_buttons_is_a_format_error_naming_its_cell():
    text = f"{MAGIC_LINE}\nt,ax,ay,az,buttons\n0.1,0,0,0,1\n0.2,0,0,0,\u00b2\n"
    with pytest.raises(FormatError, match=r"row 4, column buttons.*whole number"):
        parse_trace(text, "x.csv")


def test_a_trace_that_cannot_be_written_is_one_error_and_leaves_nothing(tmp_path):
    from csa_cli.devices.trace import TraceWriter
    from csa_cli.errors import CsaError

    out = tmp_path / "input.csv"
    w = TraceWriter(out, flush_every=2)
    w._f = FullDisk(w._f)
    w.write(0.0, (0.0, 0.0, 0.0))
    with pytest.raises(CsaError) as exc:
        w.write(0.001, (0.0, 0.0, 0.0))
    assert exc.value.format() == f"{out}: cannot write the file: No space left on device"
    with pytest.raises(CsaError):
        w.close()  # the last rows cannot be written either: nothing is renamed
    assert list(tmp_path.iterdir()) == []
