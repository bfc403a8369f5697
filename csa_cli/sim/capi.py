"""The cell's per-tick pybullet calls through pybullet's C API, compiled (numba).

Each tick the cell sends the arm's joint-velocity command, the tool spring's force and
a step, and reads the joint states back. Through pybullet's Python functions that is
four calls, each parsing its arguments and building Python objects (the joint states:
nine tuples of four values and a 6-tuple), ~8 us of Python a tick around the server's
own work. :class:`CellIO` makes the same calls on the same client through the C API
functions that pybullet's module exports (``b3JointControlCommandInit2``,
``b3SubmitClientCommandAndWaitStatus``, ``b3GetJointState``, ...), from compiled code,
with the values the Python functions would pass (their defaults included: a velocity
gain of 1.0). The server does the same work on the same values, so the simulation is
the same bit for bit (tests compare the two paths tick by tick); the read-out also runs
:func:`csa_cli.sim.kernel.state` in the same compiled call.

Finding the client. pybullet keeps its clients' C handles in a table private to its
module (``sPhysicsClients1``), which it does not export. Its Linux wheels ship the
module with its symbol table, so :func:`client_handle` reads the table's place from the
module file's own ELF symbols and checks what it finds before using it: the symbol is a
zero-initialised table of 1024 pointers; the slot of every client id pybullet reports
as connected is set and every other one is zero; and the handle answers the C API with
the number of bodies pybullet reports. Anything else (another platform, a stripped
build, a table that does not match) and the cell keeps pybullet's Python functions:
same results, slower. ``CSA_PYBULLET_CAPI=0`` in the environment turns the C path off.

The compiled functions take the C functions' addresses as an argument (an int64 array,
:data:`FUNCTIONS` order) and call through them, so they are cached like the kernels.
"""

from __future__ import annotations

import ctypes
import os
import struct
from functools import lru_cache

import numpy as np
import pybullet as p

from csa_cli.accel import entry, njit
from csa_cli.sim import kernel as _kernel

#: The C API functions used, in the order of the address array.
FUNCTIONS = (
    "b3JointControlCommandInit2",
    "b3JointControlSetDesiredVelocity",
    "b3JointControlSetKd",
    "b3JointControlSetMaximumForce",
    "b3JointControlSetDesiredForceTorque",
    "b3SubmitClientCommandAndWaitStatus",
    "b3InitStepSimulationCommand",
    "b3RequestActualStateCommandInit",
    "b3GetJointState",
    "b3GetNumBodies",
)
_F_INIT, _F_VEL, _F_KD, _F_FMAX, _F_TAU, _F_SUBMIT, _F_STEP, _F_STATE, _F_JOINT = range(9)
#: pybullet's table of client handles (pybullet.c: MAX_PHYSICS_CLIENTS pointers).
_TABLE = "sPhysicsClients1"
_TABLE_SLOTS = 1024
#: pybullet's default velocity gain of setJointMotorControlArray (VELOCITY_CONTROL).
_KD = 1.0
#: doubles of a b3JointSensorState: position, velocity, reaction wrench (6), torque.
_JOINT_STATE = 9
_JOINT_STATE_BYTES = 8 * _JOINT_STATE
_ENV = "CSA_PYBULLET_CAPI"


def _elf_symbols(path: str, names: set[str]) -> dict[str, tuple[int, int, int, int]]:
    """``name -> (value, size, symbol type, type of its section)`` of the named symbols
    in the ELF symbol table (.symtab) of a little-endian 64-bit file; {} if it has none."""
    out: dict[str, tuple[int, int, int, int]] = {}
    with open(path, "rb") as fh:
        head = fh.read(64)
        if head[:4] != b"\x7fELF" or head[4] != 2 or head[5] != 1:
            return out
        (shoff,) = struct.unpack_from("<Q", head, 0x28)
        shentsize, shnum = struct.unpack_from("<HH", head, 0x3A)
        fh.seek(shoff)
        sh = fh.read(shentsize * shnum)
        sections = [struct.unpack_from("<IIQQQQIIQQ", sh, i * shentsize) for i in range(shnum)]
        for _name, kind, _fl, _addr, off, size, link, _info, _al, entsize in sections:
            if kind != 2 or entsize != 24 or link >= shnum:  # SHT_SYMTAB
                continue
            fh.seek(off)
            table = np.frombuffer(
                fh.read(size),
                dtype=np.dtype(
                    [
                        ("name", "<u4"),
                        ("info", "u1"),
                        ("other", "u1"),
                        ("shndx", "<u2"),
                        ("value", "<u8"),
                        ("size", "<u8"),
                    ]
                ),
            )
            s_off, s_size = sections[link][4], sections[link][5]
            fh.seek(s_off)
            strings = fh.read(s_size)
            for name in names:
                key = b"\0" + name.encode() + b"\0"
                at = strings.find(key)
                while at >= 0:
                    hit = table[table["name"] == at + 1]
                    if len(hit):
                        r = hit[0]
                        sec = int(r["shndx"])
                        sec_type = sections[sec][1] if sec < shnum else -1
                        out[name] = (int(r["value"]), int(r["size"]), int(r["info"]) & 0xF,
                                     sec_type)  # fmt: skip
                        break
                    at = strings.find(key, at + 1)
    return out


@lru_cache(maxsize=1)
def _library() -> tuple[int, np.ndarray] | None:
    """(address of pybullet's client table, the C functions' addresses), or None."""
    path = p.__file__
    try:
        lib = ctypes.CDLL(path)  # the module already loaded: the same mapping
        funcs = np.array(
            [ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in FUNCTIONS],
            dtype=np.int64,
        )
        syms = _elf_symbols(path, {_TABLE, FUNCTIONS[0]})
    except (OSError, AttributeError, ValueError, struct.error):
        return None
    if _TABLE not in syms or FUNCTIONS[0] not in syms:
        return None
    value, size, kind, sec_type = syms[_TABLE]
    # the table as pybullet.c declares it: an object (STT_OBJECT) of 1024 pointers,
    # zero-initialised (in a SHT_NOBITS section, .bss)
    if size != 8 * _TABLE_SLOTS or kind != 1 or sec_type != 8:
        return None
    base = int(funcs[0]) - syms[FUNCTIONS[0]][0]
    return base + value, funcs


def client_handle(client: int) -> int | None:
    """pybullet's C handle of ``client`` (a connected client id), checked; None where
    it cannot be found or does not check out (see the module docstring)."""
    if os.environ.get(_ENV, "1") == "0" or njit is None:
        return None
    lib = _library()
    if lib is None or not 0 <= client < _TABLE_SLOTS:
        return None
    table, funcs = lib
    slots = (ctypes.c_uint64 * _TABLE_SLOTS).from_address(table)
    for i in range(min(_TABLE_SLOTS, client + 16)):
        if bool(slots[i]) != bool(p.getConnectionInfo(i)["isConnected"]):
            return None
    handle = int(slots[client])
    at = int(funcs[FUNCTIONS.index("b3GetNumBodies")])
    num_bodies = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p)(at)
    if num_bodies(handle) != p.getNumBodies(physicsClientId=client):
        return None
    return handle


# -- calls through an address (cached compiled code: no address is a constant) ----------
if njit is not None:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    def _caller(ret, *params):
        """An intrinsic ``call(address, *args)``: the C function at ``address`` with
        parameter types ``params`` (numba types), returning ``ret``."""

        def codegen(context, builder, sig, args):
            fnty = ir.FunctionType(
                context.get_value_type(ret), [context.get_value_type(t) for t in params]
            )
            fn = builder.inttoptr(args[0], fnty.as_pointer())
            vals = [
                context.cast(builder, v, sig.args[i + 1], params[i]) for i, v in enumerate(args[1:])
            ]
            return builder.call(fn, vals)

        n = len(params)
        if n == 1:

            @intrinsic
            def call(typingctx, addr, a):
                return ret(types.int64, a), codegen

        elif n == 2:

            @intrinsic
            def call(typingctx, addr, a, b):
                return ret(types.int64, a, b), codegen

        elif n == 3:

            @intrinsic
            def call(typingctx, addr, a, b, c):
                return ret(types.int64, a, b, c), codegen

        else:

            @intrinsic
            def call(typingctx, addr, a, b, c, d):
                return ret(types.int64, a, b, c, d), codegen

        return call

    p_velocity_control = np.int32(p.VELOCITY_CONTROL)
    p_torque_control = np.int32(p.TORQUE_CONTROL)
    _u64, _i32, _f64 = types.uint64, types.int32, types.float64
    _c_cmd_init = _caller(_u64, _u64, _i32, _i32)  # (client, body, mode) -> command
    _c_set = _caller(_i32, _u64, _i32, _f64)  # (command, dof index, value)
    _c_submit = _caller(_u64, _u64, _u64)  # (client, command) -> status
    _c_init1 = _caller(_u64, _u64)  # (client) -> command
    _c_init2 = _caller(_u64, _u64, _i32)  # (client, body) -> command
    _c_joint = _caller(_i32, _u64, _u64, _i32, _u64)  # (client, status, joint, out*)

    @njit(cache=True, nogil=True)
    def _drive(fn, h, body, dofs, dq, forces):
        """setJointMotorControlArray(body, arm, VELOCITY_CONTROL, targetVelocities=dq,
        forces=forces): what pybullet's function sends."""
        cmd = _c_cmd_init(fn[_F_INIT], h, body, p_velocity_control)
        for i in range(7):
            _c_set(fn[_F_VEL], cmd, dofs[i], dq[i])
            _c_set(fn[_F_KD], cmd, dofs[i], _KD)
            _c_set(fn[_F_FMAX], cmd, dofs[i], forces[i])
        _c_submit(fn[_F_SUBMIT], h, cmd)

    @njit(cache=True, nogil=True)
    def _step(fn, h, body, spring_dof, force):
        """The spring's setJointMotorControlArray(TORQUE_CONTROL) (spring_dof >= 0),
        then stepSimulation."""
        if spring_dof >= 0:
            cmd = _c_cmd_init(fn[_F_INIT], h, body, p_torque_control)
            _c_set(fn[_F_TAU], cmd, spring_dof, force)
            _c_submit(fn[_F_SUBMIT], h, cmd)
        _c_submit(fn[_F_SUBMIT], h, _c_init1(fn[_F_STEP], h))

    @njit(cache=True, nogil=True, error_model="numpy")
    def _read(fn, h, body, joints, buf, f_filt, first, consts, chain):
        """getJointStates(body, joints) into ``buf`` (one b3JointSensorState a row),
        then :func:`kernel.state` of it. Returns ``(ok, q, dq, taus, spring, *state)``
        (``spring``: the last joint's position and velocity)."""
        st = _c_submit(fn[_F_SUBMIT], h, _c_init2(fn[_F_STATE], h, body))
        ok = True
        addr = buf.ctypes.data
        for i in range(joints.shape[0]):
            if _c_joint(fn[_F_JOINT], h, st, joints[i], addr + i * _JOINT_STATE_BYTES) == 0:
                ok = False
        b = buf
        q = (b[0, 0], b[1, 0], b[2, 0], b[3, 0], b[4, 0], b[5, 0], b[6, 0])
        dq = (b[0, 1], b[1, 1], b[2, 1], b[3, 1], b[4, 1], b[5, 1], b[6, 1])
        taus = (b[0, 8], b[1, 8], b[2, 8], b[3, 8], b[4, 8], b[5, 8], b[6, 8])
        react = (b[7, 2], b[7, 3], b[7, 4], b[7, 5], b[7, 6], b[7, 7])
        last = joints.shape[0] - 1
        spring = (b[last, 0], b[last, 1])
        pos, quat, vel, wrench, filt, saturated = _kernel.state(
            q, dq, react, taus, f_filt, first, consts, chain
        )
        return ok, q, dq, taus, spring, pos, quat, vel, wrench, filt, saturated


class CellIO:
    """The cell's per-tick calls on one pybullet client through the C API.

    Parameters
    ----------
    handle : int
        The client's C handle (:func:`client_handle`).
    client, body : int
        The pybullet client id and the robot's body id.
    arm : sequence of 7 int
        The arm's joint indices (command order).
    read_joints : sequence of int
        Joints read each tick: the seven arm joints, the flange (sensor) joint, and the
        spring joint last when there is one.
    spring : int or None
        The spring joint (driven in TORQUE_CONTROL each step), or None.
    forces : sequence of 7 float
        N m, the arm motors' force cap (``setJointMotorControlArray``'s ``forces``).
    """

    def __init__(self, handle: int, client: int, body: int, arm, read_joints, spring, forces):
        _lib = _library()
        assert _lib is not None
        self._fn = _lib[1]
        self._h = np.uint64(handle)
        self._body = np.int32(body)

        def dof(j: int) -> int:
            return int(p.getJointInfo(body, j, physicsClientId=client)[4])  # uIndex

        self._dofs = np.array([dof(j) for j in arm], dtype=np.int32)
        self._spring = np.int32(-1 if spring is None else dof(spring))
        self._forces = np.array(forces, dtype=np.float64)
        self._joints = np.array(read_joints, dtype=np.int32)
        self._buf = np.zeros((len(read_joints), _JOINT_STATE))
        self._k_drive = self._k_step = self._k_read = None

    @classmethod
    def create(cls, client: int, body: int, arm, read_joints, spring, forces) -> CellIO | None:
        """A CellIO for the client, or None where the C path is not available."""
        handle = client_handle(client)
        if handle is None:
            return None
        return cls(handle, client, body, arm, read_joints, spring, forces)

    def drive(self, dq: tuple) -> None:
        """The arm's joint-velocity command (7 floats), the motors' force capped."""
        args = (self._fn, self._h, self._body, self._dofs, dq, self._forces)
        if self._k_drive is not None:
            self._k_drive(*args)
        else:
            _, self._k_drive = entry(_drive, args)

    def step(self, spring_force: float) -> None:
        """The spring's force (ignored without a spring), then one physics step."""
        args = (self._fn, self._h, self._body, self._spring, spring_force)
        if self._k_step is not None:
            self._k_step(*args)
        else:
            _, self._k_step = entry(_step, args)

    def read(self, f_filt: tuple, first: bool, consts, chain) -> tuple:
        """The joint states and :func:`kernel.state` of them: ``(q, dq, taus, spring,
        tcp_pos, tcp_quat, tcp_vel, wrench, f_filt, saturated)``."""
        args = (self._fn, self._h, self._body, self._joints, self._buf, f_filt, first,
                consts, chain)  # fmt: skip
        if self._k_read is not None:
            out = self._k_read(*args)
        else:
            out, self._k_read = entry(_read, args)
        if not out[0]:
            raise RuntimeError("pybullet: the joint states could not be read")
        return out[1:]


__all__ = ["FUNCTIONS", "CellIO", "client_handle"]
