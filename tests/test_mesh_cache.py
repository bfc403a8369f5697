"""csa_cli.files.mesh_cache: a mesh's parsed arrays kept on disk, and the cell's
work-piece meshes read through it (a run whose part was read before does not import
trimesh)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from csa_cli.files.mesh_cache import cached_mesh

OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n"


@pytest.fixture
def cache_home(tmp_path, monkeypatch):
    home = tmp_path / "cache"
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    return home


@pytest.fixture
def mesh(tmp_path):
    """A small OBJ file, and a reader of it that counts its calls (``read.calls``)."""
    path = tmp_path / "m.obj"
    path.write_text(OBJ)
    calls = []
    read = _counting_reader(calls)
    read.calls = calls
    return path, read


def _entry(cache_home):
    """The one entry the cache holds."""
    (entry,) = (cache_home / "csa" / "meshes").glob("*.npz")
    return entry


def _counting_reader(calls):
    def read(path):
        calls.append(path)
        text = open(path).read().split("\n")
        v = [[float(x) for x in ln.split()[1:]] for ln in text if ln.startswith("v ")]
        f = [[int(x) - 1 for x in ln.split()[1:]] for ln in text if ln.startswith("f ")]
        return np.array(v, dtype=np.float64), np.array(f, dtype=np.int64)

    return read


def test_a_mesh_is_read_once_and_comes_back_as_read(mesh, cache_home):
    mesh, read = mesh
    calls = read.calls
    v1, f1 = cached_mesh(mesh, read, __file__, "r1")
    v2, f2 = cached_mesh(mesh, read, __file__, "r1")
    assert len(calls) == 1
    assert v2.dtype == np.float64 and f2.dtype == np.int64
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(f1, f2)
    entry = _entry(cache_home)
    assert entry is not None and entry.parent == cache_home / "csa" / "meshes"
    assert entry.is_file() and not list(entry.parent.glob("*.tmp"))


def test_an_edited_mesh_or_another_reader_reads_it_again(mesh, cache_home):
    mesh, read = mesh
    calls = read.calls
    cached_mesh(mesh, read, __file__, "r1")
    cached_mesh(mesh, read, __file__, "r2")  # another reader (say a new trimesh release)
    assert len(calls) == 2
    mesh.write_text(OBJ + "v 2 2 2\n")  # an edit: size and time change
    st = os.stat(mesh)
    os.utime(mesh, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    v, _f = cached_mesh(mesh, read, __file__, "r1")
    assert len(calls) == 3 and len(v) == 5


def test_a_damaged_entry_is_read_again_and_replaced(mesh, cache_home):
    mesh, read = mesh
    calls = read.calls
    cached_mesh(mesh, read, __file__, "r1")
    entry = _entry(cache_home)
    entry.write_bytes(b"PK\x03\x04 not an npz")
    v, _f = cached_mesh(mesh, read, __file__, "r1")
    assert len(calls) == 2 and len(v) == 4
    cached_mesh(mesh, read, __file__, "r1")
    assert len(calls) == 2  # (replaced by a good entry)


def test_without_a_writable_cache_the_mesh_is_read_every_time(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache folder would go\n")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    mesh = tmp_path / "m.obj"
    mesh.write_text(OBJ)
    calls = []
    read = _counting_reader(calls)
    for _ in range(2):
        v, _f = cached_mesh(mesh, read, __file__, "r1")
        assert len(v) == 4
    assert len(calls) == 2


def test_without_the_readers_source_the_mesh_is_read_every_time(mesh, tmp_path, cache_home):
    mesh, read = mesh
    for _ in range(2):
        v, _f = cached_mesh(mesh, read, str(tmp_path / "no-such-source.py"), "r1")
        assert len(v) == 4
    assert len(read.calls) == 2
    assert not (cache_home / "csa" / "meshes").exists()


def test_a_refused_mesh_is_not_cached(tmp_path, cache_home):
    mesh = tmp_path / "m.obj"
    mesh.write_text(OBJ)

    def refuse(path):
        raise ValueError("not a mesh")

    for _ in range(2):
        with pytest.raises(ValueError, match="not a mesh"):
            cached_mesh(mesh, refuse, __file__, "r1")
    assert not (cache_home / "csa" / "meshes").exists()


def test_a_work_piece_read_before_needs_no_trimesh(tmp_path, cache_home):
    """check_mesh of an STL path: the same arrays as trimesh reads; in a fresh process,
    once the mesh was read, trimesh is not imported."""
    import trimesh

    from csa_cli.sim.world import check_mesh

    stl = tmp_path / "part.stl"
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    stl.write_bytes(box.export(file_type="stl"))
    v, f = check_mesh(stl)
    tm = trimesh.load(str(stl), force="mesh")
    np.testing.assert_array_equal(v, np.asarray(tm.vertices, dtype=float))
    np.testing.assert_array_equal(f, np.asarray(tm.faces, dtype=np.int64))
    code = (
        "import sys\n"
        "from csa_cli.sim.world import check_mesh\n"
        f"v, f = check_mesh({str(stl)!r})\n"
        "print(len(v), len(f), 'trimesh' in sys.modules)\n"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(cache_home)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.split()  # fmt: skip
    assert out == [str(len(v)), str(len(f)), "False"]
