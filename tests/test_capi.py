"""The cell's per-tick calls through pybullet's C API (csa_cli/sim/capi.py) against
pybullet's Python functions, and the checks that guard the client handle."""

from __future__ import annotations

import ctypes
import sys

import numpy as np
import pytest

pytest.importorskip("pybullet")
import pybullet as p  # noqa: E402
from test_sim import DOWN, PLATE_POSE, PLATE_TOP, plate_mesh  # noqa: E402

from csa_cli.sim import Cell, capi, ik_solve  # noqa: E402

_HAS_TABLE = sys.platform.startswith("linux") and capi._TABLE in capi._elf_symbols(
    p.__file__, {capi._TABLE}
)
here = pytest.mark.skipif(
    not _HAS_TABLE or capi.njit is None,
    reason="pybullet's module has no symbol table here (or numba is missing): Python path",
)


def _cell(monkeypatch, on: bool, tool: str = "pad") -> Cell:
    monkeypatch.setenv("CSA_PYBULLET_CAPI", "1" if on else "0")
    cell = Cell.create(tool, plate_mesh(), PLATE_POSE)
    assert (cell._io is not None) == on
    return cell


def _pressing_run(cell: Cell, n: int = 900, press: bool = True) -> np.ndarray:
    """Down onto the plate in free space, then pressing (10 N) and sliding on it (or,
    ``press=False``, sliding 2 cm above it): every value of every tick's state, and of
    every command's result."""
    above = np.array([0.5, 0.0, PLATE_TOP + 0.02])
    cell.reset(ik_solve(cell, above, DOWN))
    out = []
    for k in range(n):
        x = 0.5 + 0.04 * np.sin(3e-3 * k)
        if not press:
            res = cell.command_pose([x, 0.01, PLATE_TOP + 0.02], DOWN)
        elif k < 300:
            res = cell.command_pose([0.5, 0.0, PLATE_TOP + 0.02 - 1e-4 * k], DOWN)
        else:
            res = cell.command_hybrid([x, 0.01, PLATE_TOP], DOWN, [0.0, 0.0, 1.0], 10.0)
        s = cell.step()
        lim = s.limits
        out.append(
            np.concatenate(
                (
                    s.q,
                    s.dq,
                    s.tau,
                    s.tcp_pos,
                    s.tcp_quat,
                    s.tcp_vel,
                    s.wrench_world,
                    res.dq,
                    [res.pos_error, res.rot_error, res.force, lim.torque, lim.velocity],
                )
            )  # fmt: skip
        )
    return np.array(out)


@here
def test_the_cell_ticks_through_the_c_api_where_pybullet_has_its_symbols(monkeypatch):
    monkeypatch.delenv("CSA_PYBULLET_CAPI", raising=False)
    with Cell.create("roller") as cell:
        assert cell._io is not None


@here
@pytest.mark.parametrize("tool", ["pad", "gripper"])  # with and without a spring joint
def test_the_c_api_path_is_bit_identical_to_pybullets_functions(monkeypatch, tool):
    press = tool == "pad"
    with _cell(monkeypatch, True, tool) as fast, _cell(monkeypatch, False, tool) as ref:
        a, b = _pressing_run(fast, press=press), _pressing_run(ref, press=press)
        again = _pressing_run(fast, press=press)  # after a reset (from a run in contact)
    force = a[:, 34:37] @ [0.0, 0.0, 1.0]
    if press:
        assert force[-300:].min() > 5.0  # really pressing
    assert np.ptp(a[:, 7:14], axis=0).max() > 0.05  # really moving
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(again, b)


def test_the_environment_turns_the_c_path_off(monkeypatch):
    with _cell(monkeypatch, False) as cell:
        assert cell._io is None
        s = cell.step()
        assert np.all(np.isfinite(s.q))


@here
def test_a_table_that_does_not_check_out_is_not_used(monkeypatch):
    """Each of client_handle's checks, failing: the handle is not used."""
    monkeypatch.delenv("CSA_PYBULLET_CAPI", raising=False)
    with Cell.create("pad") as cell, Cell.create("gripper", plate_mesh(), PLATE_POSE) as other:
        c = cell._c
        real = capi.client_handle(c)
        other_h = capi.client_handle(other._c)
        assert real and other_h and real != other_h
        table, funcs = capi._library()
        slots = (ctypes.c_uint64 * capi._TABLE_SLOTS).from_address(table)
        fake = (ctypes.c_uint64 * capi._TABLE_SLOTS)(*slots)

        def with_table(tab) -> int | None:
            monkeypatch.setattr(capi, "_library", lambda: (ctypes.addressof(tab), funcs))
            return capi.client_handle(c)

        assert with_table(fake) == real  # the copy checks out
        fake[c] = 0  # a connected client without a handle
        assert with_table(fake) is None
        fake[c] = real
        free = next(i for i in range(c + 1, c + 16) if not fake[i])
        fake[free] = real  # a handle where pybullet has no client
        assert with_table(fake) is None
        fake[free] = 0
        fake[c] = other_h  # another client's handle: not the number of bodies pybullet reports
        assert p.getNumBodies(physicsClientId=c) != p.getNumBodies(physicsClientId=other._c)
        assert with_table(fake) is None


def test_a_file_that_is_not_elf_has_no_symbols(tmp_path):
    path = tmp_path / "not.so"
    path.write_bytes(b"MZ" + bytes(200))
    assert capi._elf_symbols(str(path), {"sPhysicsClients1"}) == {}


@here
def test_the_elf_reader_finds_an_exported_function_where_the_loader_put_it():
    syms = capi._elf_symbols(p.__file__, {"b3GetNumBodies", "b3InitStepSimulationCommand"})
    _table, funcs = capi._library()
    base = int(funcs[0]) - capi._elf_symbols(p.__file__, {capi.FUNCTIONS[0]})[capi.FUNCTIONS[0]][0]
    lib = ctypes.CDLL(p.__file__)
    for name, (value, _size, kind, sec_type) in syms.items():
        assert kind == 2 and sec_type == 1  # STT_FUNC, in SHT_PROGBITS (.text)
        assert base + value == ctypes.cast(getattr(lib, name), ctypes.c_void_p).value


@here
def test_a_closed_cell_raises_instead_of_calling_a_freed_client(monkeypatch):
    monkeypatch.delenv("CSA_PYBULLET_CAPI", raising=False)
    cell = Cell.create("pad")
    assert cell._io is not None
    cell.close()
    with pytest.raises(p.error):
        cell.step()
