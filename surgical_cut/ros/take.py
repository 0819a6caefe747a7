"""Serialized messages taken from rclpy subscriptions with their whole rmw message info, the
publisher's GID included (rclpy's own take leaves the GID out of its info dict).

:class:`SerializedTaker` calls ``rcl_take_serialized_message`` of the ``librcl`` rclpy
itself loaded, through ctypes (which releases the interpreter lock for the call), into one
serialized buffer that the middleware grows as messages need. :class:`TakeWaitable` puts a
taker in an rclpy executor: the executor wakes when the subscription has messages and the
callback gets each one with its full info; the subscription itself must then be left to no
executor (a :class:`NeverExecuted` callback group), or the executor would take from it
without the GID.

The info is the dict rclpy's raw take gives (``source_timestamp`` and ``received_timestamp``
[ns], ``publication_sequence_number``, ``reception_sequence_number``, None where the
middleware does not number messages) plus ``publisher_gid`` (bytes, 16) and
``from_intra_process`` (bool).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import threading
import weakref
from pathlib import Path
from typing import Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities, Waitable

__all__ = ["SerializedTaker", "TakeWaitable", "NeverExecuted", "gid_text", "load_library"]

#: rmw_types.h: RMW_GID_STORAGE_SIZE (Jazzy).
GID_SIZE = 16
#: rcl/types.h: rcl_ret_t values.
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
#: rmw/types.h: a sequence number the middleware does not support.
SEQUENCE_NUMBER_UNSUPPORTED = 2**64 - 1
#: First capacity of a taker's buffer [bytes]; the middleware grows it for bigger messages.
INITIAL_CAPACITY = 4096


class _Allocator(ctypes.Structure):
    """rcutils_allocator_t (rcutils/allocator.h)."""
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):
    """rcutils_uint8_array_t, which is rmw_serialized_message_t (rcutils/types/uint8_array.h)."""
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):
    """rmw_gid_t (rmw/types.h)."""
    _fields_ = [("implementation_identifier", ctypes.c_char_p),
                ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    """rmw_message_info_t (rmw/types.h)."""
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64), ("publisher_gid", _Gid),
                ("from_intra_process", ctypes.c_bool)]


class _ErrorString(ctypes.Structure):
    """rcutils_error_string_t (rcutils/error_handling.h): RCUTILS_ERROR_MESSAGE_MAX_LENGTH."""
    _fields_ = [("str", ctypes.c_char * 1024)]


def _candidates(name: str) -> list[str]:
    """Where ``lib<name>.so`` may be: by its soname first (rclpy's extension, imported here,
    has loaded it: the dynamic loader hands back that one), then the lib folder beside
    rclpy's site-packages (the PyPI wheels' layout), the venv's and the ROS installs'."""
    from rclpy.impl.implementation_singleton import rclpy_implementation

    filename = f"lib{name}.so"
    extension = Path(rclpy_implementation.__file__).resolve()  # lib/pythonX.Y/site-packages/
    folders = [extension.parents[3], Path(sys.prefix) / "lib"]
    folders += [Path(p) / "lib" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(
        os.pathsep) if p]
    found = ctypes.util.find_library(name)
    return [filename] + [str(f / filename) for f in folders] + ([found] if found else [])


def load_library(name: str) -> ctypes.CDLL:
    """``lib<name>.so`` of ROS (``rcl``, ``rcutils``), the one rclpy uses.

    Raises:
        RuntimeError: it is nowhere to be found; the message lists where it was looked for.
    """
    tried = []
    for candidate in _candidates(name):
        try:
            return ctypes.CDLL(candidate)
        except OSError as exc:
            tried.append(f"{candidate} ({exc})")
    raise RuntimeError(f"cannot load lib{name}.so, which rclpy needs; tried: "
                       + "; ".join(tried))


_functions = None


def _librcl():
    """The C functions a taker calls, typed; loaded once."""
    global _functions
    if _functions is None:
        rcl, rcutils = load_library("rcl"), load_library("rcutils")
        take = rcl.rcl_take_serialized_message
        take.restype = ctypes.c_int
        take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                         ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        allocator = rcutils.rcutils_get_default_allocator
        allocator.restype, allocator.argtypes = _Allocator, []
        init = rcutils.rcutils_uint8_array_init
        init.restype = ctypes.c_int
        init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t,
                         ctypes.POINTER(_Allocator)]
        fini = rcutils.rcutils_uint8_array_fini
        fini.restype, fini.argtypes = ctypes.c_int, [ctypes.POINTER(_Uint8Array)]
        error = rcutils.rcutils_get_error_string
        error.restype, error.argtypes = _ErrorString, []
        reset = rcutils.rcutils_reset_error
        reset.restype, reset.argtypes = None, []
        _functions = take, allocator, init, fini, error, reset
    return _functions


def _last_error() -> str:
    _, _, _, _, error, reset = _librcl()
    text = error().str.decode(errors="replace")
    reset()
    return text


def gid_text(gid: bytes | None) -> str:
    """A GID as ``ros2 topic info -v`` prints it: hex bytes joined by dots; ``anonymous``
    for None (messages whose info named no publisher)."""
    return "anonymous" if gid is None else ".".join(f"{b:02x}" for b in gid)


def _sequence_number(value: int) -> int | None:
    return None if value == SEQUENCE_NUMBER_UNSUPPORTED else value


class SerializedTaker:
    """Takes the messages of one subscription as CDR bytes with their full message info.

    Args:
        subscription: an rclpy subscription (of any type; ``raw`` or not, the bytes are
            taken as they came).

    Raises:
        RuntimeError: librcl cannot be loaded, or the buffer cannot be made.

    :meth:`take` may be called from any thread (one at a time: a lock guards the buffer);
    :meth:`close` frees the buffer, as the taker's collection does when it was not closed.
    """

    def __init__(self, subscription: Subscription):
        self.subscription = subscription
        take, allocator, init, fini, _, _ = _librcl()
        self._take = take
        self._info = _MessageInfo()
        self._buffer = _Uint8Array()
        self._allocator = allocator()
        self._lock = threading.Lock()
        if init(ctypes.byref(self._buffer), INITIAL_CAPACITY,
                ctypes.byref(self._allocator)) != RCL_RET_OK:
            raise RuntimeError(f"cannot make a serialized message buffer: {_last_error()}")
        # frees the buffer once, at close() or when the taker is collected
        self._free = weakref.finalize(self, fini, ctypes.byref(self._buffer))

    def take(self) -> tuple[bytes, dict] | None:
        """The oldest message waiting: ``(cdr_bytes, info)`` (see the module's docstring),
        or None when none waits.

        Raises:
            RuntimeError: the take failed for another reason (rcl's error message), or the
                taker is closed.
        """
        with self._lock:
            if not self._free.alive:
                raise RuntimeError("take from a closed SerializedTaker")
            handle = self.subscription.handle
            with handle:
                ret = self._take(handle.pointer, ctypes.byref(self._buffer),
                                 ctypes.byref(self._info), None)
            if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
                return None
            if ret != RCL_RET_OK:
                raise RuntimeError(f"rcl_take_serialized_message on "
                                   f"{self.subscription.topic_name} failed ({ret}): "
                                   f"{_last_error()}")
            info = self._info
            data = ctypes.string_at(self._buffer.buffer, self._buffer.buffer_length)
            return data, {
                "source_timestamp": info.source_timestamp,
                "received_timestamp": info.received_timestamp,
                "publication_sequence_number": _sequence_number(
                    info.publication_sequence_number),
                "reception_sequence_number": _sequence_number(info.reception_sequence_number),
                "publisher_gid": bytes(info.publisher_gid.data),
                "from_intra_process": bool(info.from_intra_process),
            }

    def close(self) -> None:
        """Frees the buffer; later takes raise."""
        with self._lock:
            self._free()

    def __enter__(self) -> SerializedTaker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NeverExecuted(CallbackGroup):
    """A callback group no executor runs: give it to ``create_subscription`` for a
    subscription that only a taker takes from (an executor then neither waits on it nor
    takes from it)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class TakeWaitable(Waitable):
    """An executor's entity that wakes when ``subscription`` has messages, takes all that
    wait (with GID, through ``taker``) and calls ``callback(cdr_bytes, info)`` for each, in
    order. Add it with ``node.add_waitable``; create the subscription in a
    :class:`NeverExecuted` group.

    Args:
        taker: the subscription's taker (others may take through it too, such as a drain
            between frames).
        callback: called in the executor's thread for each message.
        callback_group: the group the waitable runs in (such as the node's
            ``default_callback_group``).
        on_taken: called with the number of messages each wake took, after their
            callbacks (a full queue's worth says messages may have been dropped).
    """

    def __init__(self, taker: SerializedTaker, callback: Callable[[bytes, dict], None],
                 callback_group: CallbackGroup,
                 on_taken: Callable[[int], None] | None = None):
        super().__init__(callback_group)
        self.taker = taker
        self.callback = callback
        self.on_taken = on_taken
        self._index: int | None = None

    def __enter__(self):
        self.taker.subscription.handle.__enter__()

    def __exit__(self, *exc):
        self.taker.subscription.handle.__exit__(*exc)

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set) -> None:
        self._index = wait_set.add_subscription(self.taker.subscription.handle)

    def is_ready(self, wait_set) -> bool:
        return self._index is not None and wait_set.is_ready("subscription", self._index)

    def take_data(self) -> list[tuple[bytes, dict]]:
        taken = []
        while (message := self.taker.take()) is not None:
            taken.append(message)
        return taken

    async def execute(self, taken_data: list[tuple[bytes, dict]]) -> None:
        for data, info in taken_data:
            self.callback(data, info)
        if self.on_taken is not None:
            self.on_taken(len(taken_data))
