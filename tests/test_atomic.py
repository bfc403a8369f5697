"""The atomic writer (csa_cli/files/atomic.py) and what the commands say when their
output path cannot be written: one error line naming the path, nothing left behind."""

from __future__ import annotations

import os
import stat

import pytest
from conftest import ROOT

from csa_cli.cli import main
from csa_cli.errors import CsaError
from csa_cli.files.atomic import atomic_path, write_text


def test_a_finished_write_replaces_the_file_and_a_failed_one_leaves_it(tmp_path):
    out = tmp_path / "a.txt"
    write_text(out, "one")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_text("two")
        raise RuntimeError("the writer failed")
    assert out.read_text() == "one"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_an_oserror_inside_the_block_names_the_path_and_leaves_nothing(tmp_path):
    out = tmp_path / "a.txt"
    with pytest.raises(CsaError) as exc, atomic_path(out) as tmp:
        tmp.write_text("half")
        raise OSError(28, "No space left on device")
    assert exc.value.format() == f"{out}: cannot write the file: No space left on device"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "make, target, message",
    [
        (lambda d: (d / "f").write_text("x"), "f/o.yaml", "cannot make its directory {d}/f: "
         "a file is in the way"),
        (lambda d: (d / "f").write_text("x"), "f/g/o.yaml", "cannot make its directory "
         "{d}/f/g: a file is in the way"),
        (lambda d: (d / "o.yaml").mkdir(), "o.yaml", "exists and is not a regular file: "
         "choose another path"),
        (lambda d: os.mkfifo(d / "o.yaml"), "o.yaml", "exists and is not a regular file: "
         "choose another path"),
    ],
    ids=["under-a-file", "deeper-under-a-file", "a-directory", "a-fifo"],
)  # fmt: skip
def test_paths_that_cannot_take_the_file(tmp_path, make, target, message):
    make(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(CsaError) as exc:
        write_text(tmp_path / target, "x")
    assert exc.value.format() == f"{tmp_path / target}: " + message.format(d=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_device_is_never_replaced(tmp_path):
    """Root may rename over /dev/null; the writer refuses any target that is not a
    regular file, so ``-o /dev/null`` cannot turn the device into a YAML file."""
    with pytest.raises(CsaError, match="/dev/null: exists and is not a regular file"):
        write_text("/dev/null", "x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def _one_error_line(capsys, args) -> str:
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_fit_surface_and_learn_name_an_output_path_they_cannot_write(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    mesh = ROOT / "surfaces" / "plate.stl"
    task = ROOT / "tasks" / "polishing.yaml"
    line = _one_error_line(capsys, ["fit-surface", mesh, "-o", tmp_path / "f" / "o.yaml"])
    assert line == f"error: {tmp_path / 'f' / 'o.yaml'}: cannot make its directory " \
        f"{tmp_path / 'f'}: a file is in the way"  # fmt: skip
    line = _one_error_line(
        capsys, ["learn", "--allow-outside", task, "-o", tmp_path / "f" / "p.model"]
    )
    assert line.startswith(f"error: {tmp_path / 'f' / 'p.model'}: cannot make its directory")
    line = _one_error_line(capsys, ["learn", "--allow-outside", task, "-o", ""])
    assert line == "error: -o: expected a file path, got an empty path"
    line = _one_error_line(capsys, ["fit-surface", mesh, "-o", "/dev/null"])
    assert line == "error: /dev/null: exists and is not a regular file: choose another path"
    line = _one_error_line(
        capsys,
        [
            "learn",
            "--allow-outside",
            task,
            "-o",
            tmp_path / "p.model",
            "--plot",
            tmp_path / "f" / "x.png",
        ],
    )
    assert line.startswith(f"error: {tmp_path / 'f' / 'x.png'}: cannot make its directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]
