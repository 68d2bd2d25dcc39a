"""
End the process with a given status if a call does not return in time, GIL or not.

A node process that has saved everything it recorded may still hang in the middleware's
teardown: Fast DDS 2.14's ``DomainParticipantImpl::set_listener`` busy-spins in
``delete_participant`` while a discovery callback runs (eProsima/Fast-DDS#6513), inside
rclpy's ``destroy_node`` of the process's last node, with the GIL held, so no Python thread
or signal handler can run.  :class:`ExitGuard` arms two POSIX timers whose notification
threads call libc directly (``SIGEV_THREAD``, through ctypes): the first writes a line to
stderr (``perror``), the second calls ``_exit(status)``.  Neither needs the interpreter.
Disarmed when the guarded call returns.  Where the timers cannot be had (not glibc), the
guard does nothing and says so (:attr:`ExitGuard.armed`).

This module does not import rclpy.
"""

from __future__ import annotations

import ctypes
from typing import Optional

#: ``sigev_notify`` value: call a function in a new thread (glibc's ``SIGEV_THREAD``).
SIGEV_THREAD = 2
#: ``clockid_t`` of the timers (``CLOCK_MONOTONIC``).
CLOCK_MONOTONIC = 1
#: Seconds between the message and the exit: the message's thread writes before ``_exit``.
MESSAGE_LEAD_S = 0.1
#: glibc's librt by its soname (``ctypes.util.find_library`` would import subprocess and
#: tempfile into every node for a name that is fixed).
LIBRT = 'librt.so.1'
#: Integers of padding in glibc's ``struct sigevent`` union (64 bytes in all).
_SIGEV_PAD_INTS = 12


class _SigevThread(ctypes.Structure):
    _fields_ = [('function', ctypes.c_void_p), ('attribute', ctypes.c_void_p)]


class _SigevUnion(ctypes.Union):
    _fields_ = [('pad', ctypes.c_int * _SIGEV_PAD_INTS), ('thread', _SigevThread)]


class _Sigevent(ctypes.Structure):
    # sigev_value is a union of int and pointer: a pointer-sized integer holds either.
    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('un', _SigevUnion)]


class _Timespec(ctypes.Structure):
    _fields_ = [('sec', ctypes.c_long), ('nsec', ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [('interval', _Timespec), ('value', _Timespec)]


def _libc() -> Optional[ctypes.CDLL]:
    """Return the C library with ``timer_create`` (glibc >= 2.34; librt before)."""
    for name in (None, LIBRT):
        try:
            lib = ctypes.CDLL(name, use_errno=True)
            lib.timer_create
            lib._exit
            lib.perror
        except (OSError, AttributeError):
            continue
        return lib
    return None


class ExitGuard:
    """
    A context manager: ``_exit(status)`` after ``limit_s`` unless the block has left.

    Parameters
    ----------
    limit_s : float
        Wall seconds the block may take [s].
    status : int
        Exit status of the process if it does not (0-255).
    message : str
        Written to stderr (followed by libc's ``": Success"``) just before the exit.

    """

    def __init__(self, limit_s: float, status: int, message: str) -> None:
        if not 0 <= status <= 255:
            raise ValueError(f'exit status {status} is not in 0..255')
        self.limit_s = float(limit_s)
        self.status = int(status)
        # Kept referenced: the notification thread reads it after __enter__ returned.
        self._message = ctypes.create_string_buffer(message.encode())
        self._timers = []
        self._lib = _libc()
        #: Whether the timers are armed (False outside the block, or without glibc timers).
        self.armed = False

    def _arm(self, function: str, value: int, after_s: float) -> bool:
        event = _Sigevent()
        event.value = value
        event.notify = SIGEV_THREAD
        event.un.thread.function = ctypes.cast(getattr(self._lib, function),
                                               ctypes.c_void_p).value
        timer = ctypes.c_void_p()
        if self._lib.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)):
            return False
        self._timers.append(timer)
        sec = int(after_s)
        spec = _Itimerspec(value=_Timespec(sec, int(round((after_s - sec) * 1e9))))
        return self._lib.timer_settime(timer, 0, ctypes.byref(spec), None) == 0

    def __enter__(self) -> 'ExitGuard':
        if self._lib is None:
            return self
        address = ctypes.addressof(self._message)
        lead = min(MESSAGE_LEAD_S, self.limit_s / 2)
        self.armed = (self._arm('perror', address, self.limit_s - lead)
                      and self._arm('_exit', self.status, self.limit_s))
        if not self.armed:
            self._disarm()
        return self

    def _disarm(self) -> None:
        for timer in self._timers:
            self._lib.timer_delete(timer)
        self._timers = []
        self.armed = False

    def __exit__(self, *exc: object) -> None:
        if self._lib is not None:
            self._disarm()


def flush_c_streams() -> None:
    """Flush C's stdio buffers (``fflush(NULL)``), as ``_exit`` would not."""
    lib = _libc()
    if lib is not None:
        lib.fflush(None)
