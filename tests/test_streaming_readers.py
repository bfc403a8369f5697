"""The trace and TLX readers stream (issue 26 item 2): the trace a block of rows at a
time, giving what one block gives (rows, errors and their row numbers), and ``until``
stops reading early; a TLX file past its row limit is refused when the limit is
reached, without reading on."""

from __future__ import annotations

import numpy as np
import pytest

from csa_cli.devices import trace as T
from csa_cli.devices.trace import MAGIC_LINE, parse_trace, read_trace
from csa_cli.errors import FormatError
from csa_cli.report import tlx as X
from csa_cli.report.tlx import read_tlx

TLX_HEADER = "participant,task,condition,mental,physical,temporal,performance,effort,frustration"


def text_of(rows: list[str], tail: str = "") -> str:
    return "\n".join([MAGIC_LINE, "# k: v", "t,ax,ay,az,buttons", *rows]) + "\n" + tail


def rows_of(n: int, start: int = 1) -> list[str]:
    return [f"{k / 1000!r},{(k % 7) / 5 - 0.6!r},-0.25,{(k % 3) * 0.7!r},{k % 4}"
            for k in range(start, start + n)]  # fmt: skip


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(T, "READ_BLOCK", 7)
    monkeypatch.setattr(T, "FIRST_BLOCK", 2)


def same(a, b) -> None:
    for name in ("t", "axes", "positions", "buttons"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None)
        if x is not None:
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    assert (a.kind, a.clipped, a.comments) == (b.kind, b.clipped, b.comments)


@pytest.mark.parametrize("n", [1, 6, 7, 8, 50])
@pytest.mark.parametrize("tail", ["", "\n", "\n\n  \n"])
def test_blocks_read_what_one_block_reads(monkeypatch, n, tail):
    text = text_of(rows_of(n), tail)
    whole = parse_trace(text, "x.csv")
    monkeypatch.setattr(T, "READ_BLOCK", 7)
    monkeypatch.setattr(T, "FIRST_BLOCK", 2)  # (blocks of 2, 4, 7, 7, ... rows)
    same(parse_trace(text, "x.csv"), whole)
    assert len(whole) == n and whole.clipped == sum(
        abs((k % 7) / 5 - 0.6) > 1 or (k % 3) * 0.7 > 1 for k in range(1, n + 1)
    )


@pytest.mark.parametrize("where", [3, 7, 8, 20])
@pytest.mark.parametrize(
    "bad, what",
    [
        ("0.5,nan,0,0,0", "finite"),
        ("0.5,0,0,0", "expected 5 values"),
        ("0.0001,0,0,0,0", "strictly increasing"),
        ("", "empty line inside the data"),
        ("# late", "comment lines"),
    ],
)
def test_an_error_in_any_block_names_its_row(small_blocks, where, bad, what):
    rows = rows_of(30)
    rows[where] = bad
    with pytest.raises(FormatError, match=what) as e:
        parse_trace(text_of(rows), "x.csv")
    assert f"row {3 + where + 1}" in str(e.value)  # the head, then the rows


def test_empty_lines_that_end_a_block_are_inside_the_data_if_rows_follow(small_blocks):
    rows = rows_of(20)
    rows[4:6] = ["", "  "]  # the last two lines of the second block (rows 2..5)
    with pytest.raises(FormatError, match=r"row 8: empty line inside the data"):
        parse_trace(text_of(rows), "x.csv")


def test_until_stops_reading_after_the_first_later_row(tmp_path, small_blocks):
    rows = rows_of(40)
    rows[30] = "this row is never read"
    path = tmp_path / "t.csv"
    path.write_text(text_of(rows))
    with pytest.raises(FormatError, match="row 34"):
        read_trace(path)
    tr = read_trace(path, until=0.0125)
    assert tr.t.tolist() == [k / 1000 for k in range(1, 14)]  # up to 0.013 > until
    whole = parse_trace(text_of(rows_of(13)), "x.csv")
    same(tr, whole)
    assert len(read_trace(path, until=0.013)) == 14  # (a row at until: the next one too)
    assert len(read_trace(path, until=0.0)) == 1


def test_until_past_the_end_reads_it_all(tmp_path, small_blocks):
    path = tmp_path / "t.csv"
    path.write_text(text_of(rows_of(20)))
    assert len(read_trace(path, until=5.0)) == 20
    assert np.array_equal(read_trace(path, until=5.0).t, read_trace(path).t)


def test_a_symlink_loop_is_one_error(tmp_path):
    loop = tmp_path / "loop.csv"
    loop.symlink_to(loop)
    with pytest.raises(FormatError, match="loop.csv: cannot read the file"):
        read_trace(loop)


def tlx_rows(n: int) -> list[str]:
    return [f"P{k},layup,corrective,50,40,30,20,10,5" for k in range(n)]


def test_a_tlx_file_reads_as_a_stream_with_its_rows_named_by_line(tmp_path):
    p = tmp_path / "tlx.csv"
    rows = tlx_rows(5)
    rows[3] = "P3,layup,corrective,50,40,30,20,10,7"
    p.write_text("# example\n" + TLX_HEADER + "\n\n" + "\r\n".join(rows) + "\n# after\n")
    with pytest.raises(FormatError, match=r"row 7\.frustration: expected 0 to 100"):
        read_tlx(p)
    p.write_text("\n".join([TLX_HEADER, *tlx_rows(3), "# an example comment after"]) + "\n")
    data = read_tlx(p)
    assert len(data.responses) == 3 and data.example  # (a comment after the rows counts)


def test_a_tlx_file_past_the_row_limit_is_refused_without_reading_on(tmp_path, monkeypatch):
    assert X.MAX_ROWS == 100_000
    monkeypatch.setattr(X, "MAX_ROWS", 4)
    p = tmp_path / "tlx.csv"
    p.write_text("\n".join([TLX_HEADER, *tlx_rows(4)]) + "\n")
    assert len(read_tlx(p).responses) == 4
    p.write_text("\n".join([TLX_HEADER, *tlx_rows(5), "not, a, row", *tlx_rows(9)[6:]]) + "\n")
    with pytest.raises(FormatError, match=r"row 6: more than 4 response rows"):
        read_tlx(p)


def test_a_tlx_symlink_loop_is_one_error(tmp_path):
    loop = tmp_path / "loop.csv"
    loop.symlink_to(loop)
    with pytest.raises(FormatError, match="loop.csv: cannot read the file"):
        read_tlx(loop)
