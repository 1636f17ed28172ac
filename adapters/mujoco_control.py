"""MuJoCo's control callback compiled: the mixed-dynamics torques at every integrator stage with no
Python in the step.

MuJoCo calls ``mjcb_control(const mjModel* m, mjData* d)`` inside ``mj_forward`` at every integrator
stage (see :mod:`adapters.mujoco`).  A Python callback costs about 3 us a stage before it does any
work, as much as MuJoCo's own stage on a small tree, so the adapter installs a C function instead:
a Numba ``cfunc`` (``mujoco.set_mjcb_control`` takes a ctypes function pointer and calls it directly).
It does what the Python callback does, with the same compiled kernel and so the same numbers:
``mj_fullM`` into the engine's dense buffer, the mixed dynamics
(:func:`adapters.mixed_dynamics.mixed_torques_into`, on a work space of its own: no allocation, so
no Numba runtime inside MuJoCo's step) into ``qfrc_applied``, one count per stage.

Where the callback finds its arrays
-----------------------------------
A C callback gets only ``m`` and ``d``.  The model is compiled with ``nuserdata = 1``; the engine's
*context* (an int64 array of addresses and sizes, :data:`SLOTS`) is kept alive by the engine and its
address written into ``d->userdata[0]``.  The callback reads ``d->userdata`` at its byte offset in
``mjData``, which depends on MuJoCo's build: :func:`userdata_offset` finds it by looking for the
value of the ``userdata`` pointer (``MjData.userdata``'s address) among the words of the ``mjData``
struct (``MjData._address``), with the ``qacc`` pointer's value two words before it (the struct's
order: ``qacc``, ``act_dot``, ``userdata``), and every ``MjData`` is checked at that offset before
its callback is built.  The offset is a closure constant of the compiled function, so
Numba's cache holds one function per offset (the cache key includes the closure's values).
``mj_fullM`` is called through its address (``ctypes`` on the library MuJoCo's Python package
loaded), read from the context at run time, so the cached code holds no address of this process.

A motion whose acceleration varies on a piece (splines) is evaluated in the callback at the stage's
time, ``d->time``: its offset in ``mjData`` is found by writing two sentinel values into
``MjData.time`` (:func:`time_offset`), it is checked on every ``MjData`` and kept in the context, and
the motion's arrays (:class:`adapters.compiled_motion.MotionArrays`) go to
:func:`adapters.compiled_motion.evaluate_into`, which allocates nothing either.

When the offset or ``mj_fullM`` cannot be found, :func:`compiled_control` says why and the adapter
keeps the Python callback (a motion is then evaluated in Python, at every stage).
"""
from __future__ import annotations

import ctypes
import glob
import os
import re
from functools import lru_cache

import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.extending import intrinsic

from adapters import compiled_motion, mixed_dynamics
from adapters.compiled_motion import evaluate_into
from adapters.jit import cfunc
from adapters.mixed_dynamics import WORK_EXTRA, mixed_torques_into

#: the context's slots (int64 each)
SLOTS = ("full_m", "M", "bias", "passive", "applied", "qdd", "order", "dof", "work", "nv", "n", "stages", "status",
         # a motion evaluated at every stage (its array form, adapters.compiled_motion): on/off, where
         # mjData's time is, the piece time, the arrays and their sizes, the (3, n) values
         "evaluate", "time_offset", "piece_time", "q0", "trapezoids", "n_trapezoids", "deltas", "knots", "n_knots",
         "knot_ptr", "n_groups", "orders", "coefficients", "n_coefficients", "coef_ptr", "values")
(FULL_M, M_BUF, BIAS, PASSIVE, APPLIED, QDD, ORDER, DOF, WORK, NV, N, STAGES, STATUS, EVALUATE, TIME_OFFSET, PIECE_TIME,
 Q0, TRAPEZOIDS, N_TRAPEZOIDS, DELTAS, KNOTS, N_KNOTS, KNOT_PTR, N_GROUPS, ORDERS, COEFFICIENTS, N_COEFFICIENTS,
 COEF_PTR, VALUES) = range(len(SLOTS))
N_SLOTS = len(SLOTS)
#: two values written into mjData's ``time`` to find its offset (exact binary fractions, unlike any
#: other word of the struct)
TIME_SENTINELS = (1234567.890625, -7654321.109375)
#: how far into mjData the userdata pointer is looked for (bytes; MuJoCo 3.x-4.x: about 160 kB)
SEARCH_BYTES = 1 << 21
#: bytes read at a time: the search reads at most this far past the userdata field, and dozens of
#: pointer fields follow it in mjData
_CHUNK = 256


@intrinsic
def _f64_at(typingctx, address):
    """A float64 pointer from an integer address."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.PointerType(ir.DoubleType()))
    return types.CPointer(types.float64)(address), codegen


@intrinsic
def _i64_at(typingctx, address):
    """An int64 pointer from an integer address."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.PointerType(ir.IntType(64)))
    return types.CPointer(types.int64)(address), codegen


@intrinsic
def _address_of(typingctx, pointer):
    """The integer address of a void pointer."""
    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))
    return types.int64(pointer), codegen


@intrinsic
def _call_full_m(typingctx, function, m, d, dst):
    """``mj_fullM(m, d, dst)`` through the function's address."""
    def codegen(context, builder, signature, args):
        fp, m_, d_, dst_ = args
        fnty = ir.FunctionType(ir.VoidType(), [m_.type, d_.type, dst_.type])
        builder.call(builder.inttoptr(fp, fnty.as_pointer()), [m_, d_, dst_])
        return context.get_dummy_value()
    return types.void(function, m, d, dst), codegen


def _make(offset: int):
    """The callback for mjData's userdata pointer at byte ``offset`` (a closure constant)."""

    def control(m, d):
        userdata = carray(_i64_at(_address_of(d) + offset), 1)[0]
        ctx = carray(_i64_at(carray(_i64_at(userdata), 1)[0]), N_SLOTS)
        nv, n = ctx[NV], ctx[N]
        if ctx[EVALUATE] != 0:  # the motion's q'' at the stage's time, on the run's piece
            t = carray(_f64_at(_address_of(d) + ctx[TIME_OFFSET]), 1)[0]
            pt = carray(_f64_at(ctx[PIECE_TIME]), 1)[0]
            u, k, g, c = ctx[N_TRAPEZOIDS], ctx[N_KNOTS], ctx[N_GROUPS], ctx[N_COEFFICIENTS]
            values = carray(_f64_at(ctx[VALUES]), (3, n))
            evaluate_into(carray(_f64_at(ctx[Q0]), n), carray(_f64_at(ctx[TRAPEZOIDS]), (u, 3)),
                          carray(_f64_at(ctx[DELTAS]), (u, n)), carray(_f64_at(ctx[KNOTS]), k),
                          carray(_i64_at(ctx[KNOT_PTR]), g + 1), carray(_i64_at(ctx[ORDERS]), g),
                          carray(_f64_at(ctx[COEFFICIENTS]), c), carray(_i64_at(ctx[COEF_PTR]), g + 1), t, pt, values)
            qdd = values[2]
        else:
            qdd = carray(_f64_at(ctx[QDD]), n)
        _call_full_m(ctx[FULL_M], m, d, _f64_at(ctx[M_BUF]))
        info = mixed_torques_into(carray(_f64_at(ctx[M_BUF]), (nv, nv)), carray(_f64_at(ctx[BIAS]), nv),
                                  carray(_f64_at(ctx[PASSIVE]), nv), qdd,
                                  carray(_i64_at(ctx[ORDER]), nv), carray(_f64_at(ctx[APPLIED]), nv),
                                  carray(_i64_at(ctx[DOF]), n), carray(_f64_at(ctx[WORK]), nv + WORK_EXTRA))
        ctx[STAGES] += 1
        if info != 0 and ctx[STATUS] == 0:
            ctx[STATUS] = info

    return control


@lru_cache(maxsize=None)
def _compiled(offset: int):
    return cfunc(_make(offset), types.void(types.voidptr, types.voidptr), depends=(mixed_dynamics, compiled_motion))


def _anchors(data) -> tuple[int, int]:
    """The values of mjData's ``qacc`` and ``userdata`` pointers (two fields apart: ``qacc``,
    ``act_dot``, ``userdata``); both arrays have a size, so the bindings' arrays start where the
    pointers point (an array of size zero gets another address from the bindings)."""
    return int(data.qacc.ctypes.data), int(data.userdata.ctypes.data)


def userdata_offset(data) -> int | None:
    """Byte offset of ``userdata`` in the mjData struct of ``data`` (an MjData with nuserdata >= 1),
    or None when it is not found within :data:`SEARCH_BYTES`: the first word holding the userdata
    pointer's value that has the qacc pointer's value two words before it (arrays of size zero just
    before ``userdata`` in MuJoCo's buffer, such as ``act_dot`` without activations, share its
    address, so the value alone is not enough; of two such words, the later).  The struct is read in
    small chunks up to the first one with the value, so nothing past the struct is read."""
    qacc, userdata = _anchors(data)
    base = int(data._address)
    previous = np.zeros(2, dtype=np.int64)
    for start in range(0, SEARCH_BYTES, _CHUNK):
        words = np.concatenate([previous, np.frombuffer(ctypes.string_at(base + start, _CHUNK), dtype=np.int64)])
        hits = np.flatnonzero(words[2:] == userdata)
        for i in hits[::-1]:  # the last: act_dot may hold the same value just before userdata
            if words[i] == qacc:
                return start + 8 * int(i)
        if hits.size:
            return None
        previous = words[-2:].copy()
    return None


def _holds(data, offset: int) -> bool:
    """Whether ``data``'s mjData struct has the qacc and userdata pointers at ``offset - 16`` and ``offset``."""
    address = int(data._address) + offset
    words = (ctypes.c_int64.from_address(address - 16).value, ctypes.c_int64.from_address(address).value)
    return words == _anchors(data)


def _word(address: int) -> int:
    return ctypes.c_int64.from_address(address).value


def _bits(x: float) -> int:
    return int(np.array(x, dtype=np.float64).view(np.int64))


def time_offset(data, limit: int) -> int | None:
    """Byte offset of ``time`` in the mjData struct of ``data``, searched in its first ``limit`` bytes
    (``time`` comes before ``userdata``): the one word that holds each of :data:`TIME_SENTINELS`
    when ``data.time`` is set to it (``data.time`` is put back), or None."""
    base = int(data._address)
    saved = data.time
    try:
        data.time = TIME_SENTINELS[0]
        words = np.frombuffer(ctypes.string_at(base, limit), dtype=np.int64)
        found = np.flatnonzero(words == _bits(TIME_SENTINELS[0])) * 8
        data.time = TIME_SENTINELS[1]
        found = [int(o) for o in found if _word(base + int(o)) == _bits(TIME_SENTINELS[1])]
    finally:
        data.time = saved
    return found[0] if len(found) == 1 else None


def _holds_time(data, offset: int) -> bool:
    """Whether ``data``'s mjData struct has ``time`` at ``offset`` (``data.time`` is put back)."""
    saved = data.time
    try:
        data.time = TIME_SENTINELS[1]
        return _word(int(data._address) + offset) == _bits(TIME_SENTINELS[1])
    finally:
        data.time = saved


@lru_cache(maxsize=None)
def full_m_address() -> int | None:
    """Address of ``mj_fullM`` in the MuJoCo library the Python package loaded, or None (also when
    the bindings' ``mj_fullM`` is not ``(m, d, dst)``, the signature the callback calls)."""
    import mujoco

    if not re.match(r"mj_fullM\(m: [^,]*MjModel, d: [^,]*MjData, dst:", mujoco.mj_fullM.__doc__ or ""):
        return None
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(glob.glob(os.path.join(folder, pattern))):
            try:
                return int(ctypes.cast(ctypes.CDLL(path).mj_fullM, ctypes.c_void_p).value)
            except (OSError, AttributeError):
                continue
    return None


class CompiledControl:
    """The compiled callback bound to one engine's MjData: ``install`` before ``mj_step``,
    ``stages`` / ``status`` after it."""

    def __init__(self, function, data, offset: int, full_m: int, M, bias, passive, applied, qdd, order, dof,
                 time_at: int | None = None):
        self.function = function
        self.data = data
        self.offset = offset
        n = len(dof)
        # the arrays the context points to stay referenced here
        work = np.zeros(M.shape[0] + WORK_EXTRA)
        self.piece_time = np.zeros(1)  # the run's piece time, for a motion evaluated at every stage
        self._arrays = (M, bias, passive, applied, qdd, order, dof, work, self.piece_time, np.zeros((3, n)))
        self.qdd = qdd
        self.ctx = np.zeros(len(SLOTS), dtype=np.int64)
        for slot, a in zip((M_BUF, BIAS, PASSIVE, APPLIED, QDD, ORDER, DOF, WORK, PIECE_TIME, VALUES), self._arrays):
            self.ctx[slot] = _address(a, SLOTS[slot])
        self.ctx[FULL_M] = full_m
        self.ctx[NV], self.ctx[N] = M.shape[0], n
        #: whether a motion can be evaluated at every stage (mjData's time was found)
        self.evaluates = time_at is not None
        self.ctx[TIME_OFFSET] = time_at or 0
        self._motion = None
        self.pointer = function.ctypes
        self._userdata = data.userdata.view(np.int64)
        self._ctx_address = int(self.ctx.ctypes.data)  # ndarray.ctypes costs about 2 us a call

    def install(self, set_callback) -> None:
        """Point ``d->userdata[0]`` at the context (MuJoCo never writes userdata, ``mj_resetData``
        zeroes it), zero the counters, and install the callback."""
        self._userdata[0] = self._ctx_address
        self.ctx[STAGES] = 0
        self.ctx[STATUS] = 0
        set_callback(self.pointer)

    def use_motion(self, arrays) -> None:
        """Evaluate the motion of ``arrays`` (:class:`adapters.compiled_motion.MotionArrays`, or None:
        the constant ``qdd``) at every stage; its arrays stay referenced until the next call."""
        if arrays is None:
            self.ctx[EVALUATE] = 0
            self._motion = None
            return
        if not self.evaluates:
            raise ValueError("mujoco control: mjData's time was not found, the motion cannot be evaluated")
        if arrays is not self._motion:
            for slot, a in ((Q0, arrays.q0), (TRAPEZOIDS, arrays.trapezoids), (DELTAS, arrays.deltas),
                            (KNOTS, arrays.knots), (KNOT_PTR, arrays.knot_ptr), (ORDERS, arrays.orders),
                            (COEFFICIENTS, arrays.coefficients), (COEF_PTR, arrays.coef_ptr)):
                self.ctx[slot] = _address(a, SLOTS[slot])
            self.ctx[N_TRAPEZOIDS], self.ctx[N_KNOTS] = arrays.trapezoids.shape[0], arrays.knots.shape[0]
            self.ctx[N_GROUPS], self.ctx[N_COEFFICIENTS] = arrays.orders.shape[0], arrays.coefficients.shape[0]
            if arrays.q0.shape[0] != self.ctx[N] or arrays.deltas.shape[1:] != (self.ctx[N],) \
                    or arrays.knot_ptr.shape[0] != arrays.orders.shape[0] + 1:
                raise ValueError("mujoco control: the motion's arrays do not fit the model")
            self._motion = arrays
        self.ctx[EVALUATE] = 1

    @property
    def stages(self) -> int:
        return int(self.ctx[STAGES])

    @property
    def status(self) -> int:
        return int(self.ctx[STATUS])


def _address(a: np.ndarray, slot: str) -> int:
    if not (a.flags.c_contiguous and a.dtype in (np.float64, np.int64)):
        raise ValueError(f"mujoco control: array of slot {slot} is not a contiguous float64/int64 array")
    return int(a.ctypes.data)


def compiled_control(data, M, bias, passive, applied, qdd, order, dof) -> tuple[CompiledControl | None, str]:
    """``(control, "")`` for an MjData whose model has ``nuserdata >= 1``, or ``(None, reason)``."""
    if data.userdata.shape[0] < 1:
        return None, "the model has no userdata"
    full_m = full_m_address()
    if full_m is None:
        return None, "mj_fullM not found in the MuJoCo library"
    offset = _known_offset(data)
    if offset is None:
        return None, "the userdata pointer was not found in mjData"
    try:
        function = _compiled(offset)
    except Exception as exc:  # noqa: BLE001 - Numba failing leaves the Python callback
        return None, f"compiling the callback failed: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
    return CompiledControl(function, data, offset, full_m, M, bias, passive, applied, qdd, order, dof,
                           _known_time_offset(data, offset)), ""


_offsets: list = []
_time_offsets: list = []


def _known(found: list, holds, search) -> int | None:
    """An offset found once per process (kept in ``found``) that ``holds`` on this MjData, else the
    one ``search`` finds now (kept if it holds), else None."""
    for offset in found:
        if holds(offset):
            return offset
    offset = search()
    if offset is not None and holds(offset):
        found.append(offset)
        return offset
    return None


def _known_offset(data) -> int | None:
    """The userdata offset, checked on this MjData."""
    return _known(_offsets, lambda o: _holds(data, o), lambda: userdata_offset(data))


def _known_time_offset(data, userdata_at: int) -> int | None:
    """mjData's time offset, checked on this MjData (searched before ``userdata``)."""
    return _known(_time_offsets, lambda o: _holds_time(data, o), lambda: time_offset(data, userdata_at))
