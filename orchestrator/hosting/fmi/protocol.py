"""The isolation host's wire format, shared by the parent (:mod:`.host`) and the child
(:mod:`.host_child`).

The pipe
--------
Both directions: a 4-byte little-endian payload length, a 1-byte code, the payload.
Requests: ``C`` a call (JSON ``{"m": method, "a": args}``), ``W`` a write of bound inputs
(no reply), ``S`` a step (two doubles ``t``, ``h``), ``R`` a read of bound outputs.
Replies: ``o`` a result, ``e`` an error (JSON), ``s`` a step that reached ``t + h`` (the
bound outputs follow), ``u`` a step outcome other than that (JSON).

The shared-memory step channel
------------------------------
After ``start_stepping`` the steps (and reads of the outputs that come with them) can go
through a region both processes map instead (``host_loop.c`` holds the layout and both
loops): a head of :func:`loop_library`'s ``wmr_ipc_head_size()`` bytes, then
:data:`IN_CAP` input doubles, then the bound outputs as doubles (of the types in
:data:`OUT_TYPES`, each exact in a double). A request is an operation
(:data:`OP_STEP`, :data:`OP_READ`), ``t``, ``h`` and the key of the input binding whose
values are in the slot; the child answers :data:`CODE_DONE` (the outputs are in the slot)
or :data:`CODE_PIPE` (the answer, one of the replies above, is on the pipe). Pipe messages
the parent sends meanwhile are counted in the head, so that the child's loop returns to
Python to read them.
"""

from __future__ import annotations

import ctypes
import struct
import threading
from pathlib import Path

CALL, WRITE, STEP, READ = b"C", b"W", b"S", b"R"
OK, ERR, STEPPED, OUTCOME = b"o", b"e", b"s", b"u"
HEAD = struct.Struct("<Ic")
#: The codes a reply may carry, and the longest payload one may have (bytes): anything
#: else in the reply pipe is not ours (native code writing into descriptors it does
#: not own) and ends the child. The largest replies are the values of a get (an FMI 3
#: array as JSON) and a serialized FMU state; a bound far above those keeps what a
#: reply can make the parent hold small beside the machine's memory.
REPLIES = frozenset((OK, ERR, STEPPED, OUTCOME))
MAX_PAYLOAD = 64 << 20

# -- the shared-memory channel (the same numbers as host_loop.c) -----------------------
#: Operations of a request.
OP_STEP, OP_READ = 1, 2
#: Reply codes in the region.
CODE_DONE, CODE_PIPE = 1, 2
#: What the parent's wait returns.
WAIT_PENDING, WAIT_DONE, WAIT_PIPE, WAIT_DEAD, WAIT_BAD = 0, 1, 2, -1, -2
#: What the child's loop returns.
SERVE_PIPE, SERVE_ODD, SERVE_REQ, SERVE_INTR = 1, 2, 3, 4
#: Where a request the child's loop did not finish stopped.
STAGE_BAD, STAGE_SET, STAGE_STEP, STAGE_GET = 1, 2, 3, 4
#: Input values one request carries; a binding of more goes through the pipe.
IN_CAP = 1024
#: Sequence numbers and message counts are 32-bit and wrap.
MASK = 0xFFFFFFFF
#: Where the child's words start in the head (bytes): ``ack``, then ``code`` (uint32 each);
#: the parent's words fill the cache line before them.
ACK_OFFSET = 64
#: Where the child reports its own wait counts (four uint64: spun, late, slept, wake_ns).
COUNTS_OFFSET = ACK_OFFSET + 24

_SOURCE = Path(__file__).with_name("host_loop.c")
_LIBS: dict[str, tuple[ctypes.CDLL, Path]] = {}
_LOCK = threading.Lock()


#: Output types a reply in the region carries, each exact in a double: FMI type name ->
#: the C loop's type code (host_loop.c's ``T_*``). Others (64-bit integers, strings,
#: FMI 3 enumerations, which are exchanged as Int64) keep the steps on the pipe.
OUT_TYPES = {
    2: {"Real": 1, "Integer": 7, "Enumeration": 7, "Boolean": 9},
    3: {"Float64": 1, "Float32": 2, "Int8": 3, "UInt8": 4, "Int16": 5, "UInt16": 6,
        "Int32": 7, "UInt32": 8, "Boolean": 10},
}


def out_convert(fmi_type: str):
    """How the parent turns a reply's double back into the value the pipe would carry:
    ``int`` for integer types, ``bool`` for booleans, None for reals (as they are)."""
    if fmi_type == "Boolean":
        return bool
    if fmi_type in ("Real", "Float64", "Float32"):
        return None
    return int


class OutputGroup(ctypes.Structure):
    """The C struct ``wmr_output``: one group of outputs of one type."""

    _fields_ = [("get", ctypes.c_void_p), ("vr", ctypes.POINTER(ctypes.c_uint)),
                ("nvr", ctypes.c_size_t), ("n", ctypes.c_size_t), ("type", ctypes.c_int),
                ("buf", ctypes.c_void_p)]


class InputBinding(ctypes.Structure):
    """The C struct ``wmr_input``: one input binding of the child."""

    _fields_ = [("vr", ctypes.POINTER(ctypes.c_uint)), ("nvr", ctypes.c_size_t),
                ("n", ctypes.c_size_t), ("ok", ctypes.c_int)]


class Spin(ctypes.Structure):
    """The C struct ``wmr_spin``: one side's adaptive spinning and its counts."""

    _fields_ = [("spin_s", ctypes.c_double), ("late_s", ctypes.c_double),
                ("pauses", ctypes.c_uint32), ("skip", ctypes.c_uint32),
                ("backoff", ctypes.c_uint32), ("backoff_max", ctypes.c_uint32),
                ("runouts", ctypes.c_uint32), ("runouts_max", ctypes.c_uint32),
                ("spun", ctypes.c_uint64),
                ("late", ctypes.c_uint64), ("slept", ctypes.c_uint64),
                ("wake_ns", ctypes.c_uint64)]

    def counts(self) -> dict[str, float]:
        """Answers seen while spinning (``spun``; ``late``: of them, after having been
        descheduled), answers that needed a sleep (``slept``), and the mean time from
        the other side's time stamp to a sleeper's wake-up (``wake_us``, us)."""
        return wait_counts(self.spun, self.late, self.slept, self.wake_ns)


def wait_counts(spun: int, late: int, slept: int, wake_ns: int) -> dict[str, float]:
    """The wait counts of one side as :meth:`Spin.counts` gives them."""
    return {"spun": int(spun), "late": int(late), "slept": int(slept),
            "wake_us": round(wake_ns / slept / 1e3, 1) if slept else 0.0}


def spin(spin_s: float, policy: dict) -> Spin:
    """A fresh :class:`Spin` that spins up to ``spin_s`` (s), with the ``late_s``,
    ``pauses``, ``backoff_max`` and ``runouts_max`` of ``policy``."""
    return Spin(spin_s=float(spin_s), late_s=float(policy["late_s"]),
                pauses=int(policy["pauses"]), backoff=1,
                backoff_max=max(1, int(policy["backoff_max"])),
                runouts_max=max(1, int(policy["runouts_max"])))


class Link(ctypes.Structure):
    """The C struct ``wmr_ipc_link``: the parent's end of a channel (the region, this
    side's spinning, the reply slot, the last request's number and time, the input
    binding waiting in the slot)."""

    _fields_ = [("r", ctypes.c_void_p), ("sp", ctypes.c_void_p), ("outputs", ctypes.c_void_p),
                ("n_out", ctypes.c_uint32), ("seq", ctypes.c_uint32),
                ("in_key", ctypes.c_int32), ("n_in", ctypes.c_uint32),
                ("wait_s", ctypes.c_double), ("posted", ctypes.c_double),
                ("done", ctypes.c_uint64), ("reply_fd", ctypes.c_int), ("pad", ctypes.c_int),
                ("place", ctypes.c_void_p)]


#: Modes of :class:`Place` (``host_loop.c``'s ``PLACE_*``).
PLACE_MODES = {"off": 0, "auto": 1, "always": 2}


class Place(ctypes.Structure):
    """The C struct ``wmr_place``: whether the parent's thread and the child share one
    CPU now (``tid`` non-zero), when to judge again, and the counts."""

    _fields_ = [("child", ctypes.c_int32), ("tid", ctypes.c_int32),
                ("mode", ctypes.c_uint32), ("window", ctypes.c_uint32),
                ("hold", ctypes.c_uint32), ("hold_max", ctypes.c_uint32),
                ("hold_now", ctypes.c_uint32), ("left", ctypes.c_uint32),
                ("shared", ctypes.c_uint32), ("streak", ctypes.c_uint32),
                ("slept0", ctypes.c_uint64),
                ("moves", ctypes.c_uint64), ("together", ctypes.c_uint64),
                ("self_mask", ctypes.c_uint64 * 16), ("child_mask", ctypes.c_uint64 * 16)]


def place(child: int, policy: dict) -> Place:
    """A :class:`Place` for the child with process id ``child``, with the ``place``
    mode (``"auto"``, ``"always"``, ``"off"``), ``place_window``, ``place_hold`` and
    ``place_hold_max`` (requests) of ``policy``."""
    window = max(1, int(policy["place_window"]))
    hold = max(1, int(policy["place_hold"]))
    return Place(child=int(child), mode=PLACE_MODES[policy["place"]],
                 window=window, hold=hold, hold_now=hold,
                 hold_max=max(hold, int(policy["place_hold_max"])),
                 left=1 if policy["place"] == "always" else window)


class ChildLoop(ctypes.Structure):
    """The C struct ``wmr_child``: the FMU's functions, the bindings, the request served."""

    _fields_ = [
        ("comp", ctypes.c_void_p), ("do_step", ctypes.c_void_p), ("set", ctypes.c_void_p),
        ("outs", ctypes.POINTER(OutputGroup)), ("n_outs", ctypes.c_size_t),
        ("ins", ctypes.POINTER(InputBinding)), ("n_ins", ctypes.c_size_t),
        ("in_cap", ctypes.c_size_t),
        ("fmi", ctypes.c_int), ("req_fd", ctypes.c_int), ("passive", ctypes.c_int),
        ("consumed", ctypes.c_uint32), ("spin", Spin),
        ("seq", ctypes.c_uint32), ("op", ctypes.c_uint32), ("in_key", ctypes.c_int32),
        ("n_in", ctypes.c_uint32), ("t", ctypes.c_double), ("h", ctypes.c_double),
        ("stage", ctypes.c_int), ("status", ctypes.c_int), ("group", ctypes.c_int),
        ("event", ctypes.c_bool), ("terminate", ctypes.c_bool), ("early", ctypes.c_bool),
        ("last", ctypes.c_double),
    ]


def region_layout(lib: ctypes.CDLL, n_out: int) -> tuple[int, int, int]:
    """``(size, inputs offset, outputs offset)`` of a region (bytes) for ``n_out``
    bound outputs; the size is rounded up to whole pages."""
    head = lib.wmr_ipc_head_size()
    in_off = head
    out_off = in_off + 8 * IN_CAP
    size = out_off + 8 * max(1, n_out)
    page = 4096
    return -(-size // page) * page, in_off, out_off


def loop_library(path: str | None = None) -> tuple[ctypes.CDLL, Path]:
    """The loaded ``host_loop.c`` library and its file.

    Parameters
    ----------
    path : str, optional
        A library already compiled (the child loads the one its parent built); without
        it ``host_loop.c`` is compiled on first use (:func:`.native.compile_library`).

    Raises
    ------
    Exception
        When there is no C compiler, compiling fails, or the library's layout differs
        from the ctypes structures here.
    """
    with _LOCK:
        key = path or ""
        if key in _LIBS:
            return _LIBS[key]
        if path is None:
            from wmr_cosim.hosting.fmi.native import compile_library

            lib_path = compile_library(_SOURCE)
        else:
            lib_path = Path(path)
        lib = ctypes.CDLL(str(lib_path))
        u32, dbl, vp = ctypes.c_uint32, ctypes.c_double, ctypes.c_void_p
        lib.wmr_ipc_map.argtypes = [ctypes.c_int, ctypes.c_size_t]
        lib.wmr_ipc_map.restype = vp
        lib.wmr_ipc_unmap.argtypes = [vp, ctypes.c_size_t]
        lib.wmr_ipc_unmap.restype = ctypes.c_int
        for name in ("wmr_ipc_head_size", "wmr_ipc_child_size", "wmr_ipc_input_size",
                     "wmr_ipc_spin_size", "wmr_ipc_ack_offset", "wmr_ipc_output_size",
                     "wmr_ipc_link_size", "wmr_place_size"):
            getattr(lib, name).restype = ctypes.c_size_t
        lib.wmr_ipc_notify.argtypes = [vp, u32]
        lib.wmr_ipc_notify.restype = None
        lib.wmr_ipc_post.argtypes = [vp, u32, dbl, dbl]
        lib.wmr_ipc_post.restype = None
        lib.wmr_ipc_collect.argtypes = [vp, vp, ctypes.c_size_t]
        lib.wmr_ipc_collect.restype = ctypes.c_int
        lib.wmr_ipc_request.argtypes = [vp, u32, dbl, dbl]
        lib.wmr_ipc_request.restype = ctypes.c_int
        lib.wmr_ipc_wait.argtypes = [vp, vp, u32, ctypes.c_int, dbl, ctypes.c_int]
        lib.wmr_ipc_wait.restype = ctypes.c_int
        lib.wmr_spin_ran_out.argtypes = [ctypes.POINTER(Spin)]
        lib.wmr_spin_ran_out.restype = None
        lib.wmr_spin_result.argtypes = [ctypes.POINTER(Spin), dbl, dbl]
        lib.wmr_spin_result.restype = None
        lib.wmr_ipc_ack.argtypes = [vp, u32, u32]
        lib.wmr_ipc_ack.restype = None
        lib.wmr_ipc_serve.argtypes = [vp, vp, vp, ctypes.POINTER(ChildLoop)]
        lib.wmr_ipc_serve.restype = ctypes.c_int
        lib.wmr_place_apart.argtypes = [ctypes.POINTER(Place), vp, ctypes.c_int]
        lib.wmr_place_apart.restype = None
        lib.wmr_place_next.argtypes = [ctypes.POINTER(Place), ctypes.c_uint64, ctypes.c_int]
        lib.wmr_place_next.restype = ctypes.c_int
        if lib.wmr_ipc_child_size() != ctypes.sizeof(ChildLoop) or \
                lib.wmr_ipc_input_size() != ctypes.sizeof(InputBinding) or \
                lib.wmr_ipc_output_size() != ctypes.sizeof(OutputGroup) or \
                lib.wmr_ipc_spin_size() != ctypes.sizeof(Spin) or \
                lib.wmr_ipc_link_size() != ctypes.sizeof(Link) or \
                lib.wmr_place_size() != ctypes.sizeof(Place) or \
                lib.wmr_ipc_ack_offset() != ACK_OFFSET:
            raise RuntimeError("host_loop.c's layout differs from ctypes'")
        _LIBS[key] = (lib, lib_path)
        return _LIBS[key]
