"""Byte transports between a real driver and a port: pyserial URLs, in memory, pseudo-terminals.

A real driver never opens a hard-coded port: it is given a device path or any pyserial URL
(``/dev/ttyUSB0``, ``socket://host:port``, ``loop://``), or an already-open serial-like object.

An *emulator* is a device model that speaks the device's exact bytes::

    class Emulator(Protocol):
        def receive(self, data: bytes, t_s: float) -> None: ...  # bytes from the host
        def poll(self, t_s: float) -> bytes: ...                  # bytes the device sent by t_s

Two ways to connect a driver to one:

* ``MemoryPort(emulator, clock)``: a serial-like object, no threads. Writing hands the bytes to the
  emulator at once; reading first pumps the emulator at the clock's time. With a ``SimClock`` the
  whole exchange is deterministic, which is how the lockstep session runs the real drivers.
* ``PtyEmulator(emulator)``: the emulator on the master side of ``os.openpty()`` in a thread; the
  driver opens ``.path`` like a real tty. Used by tests and ``devices probe`` demos.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable
from typing import Protocol

__all__ = ["Emulator", "MemoryPort", "PtyEmulator", "SerialLike", "open_port"]


class Emulator(Protocol):
    def receive(self, data: bytes, t_s: float) -> None: ...

    def poll(self, t_s: float) -> bytes: ...


class SerialLike(Protocol):
    """The part of ``serial.Serial`` that drivers may use."""

    timeout: float | None

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    @property
    def in_waiting(self) -> int: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


def open_port(port: str | SerialLike, baudrate: int, timeout_s: float | None = 0.0) -> SerialLike:
    """Open ``port`` (a path or pyserial URL) or pass an already-open serial-like object through."""
    if not isinstance(port, str):
        return port
    import serial  # pyserial; imported here so pure codecs never need it

    return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout_s, write_timeout=1.0)


class MemoryPort:
    """A serial-like host end wired straight to an emulator (no threads, no real time).

    ``timeout`` is accepted for compatibility; reads never block: they return what the emulator
    has sent by ``clock()``. ``tamper`` (tests) may rewrite every chunk the device sends.
    """

    def __init__(
        self,
        emulator: Emulator,
        clock: Callable[[], float],
        tamper: Callable[[bytes], bytes] | None = None,
    ) -> None:
        self.emulator = emulator
        self.clock = clock
        self.tamper = tamper
        self.timeout: float | None = 0.0
        self.is_open = True
        self._buf = bytearray()
        self.bytes_to_device = 0
        self.bytes_from_device = 0

    def _poll(self) -> bytes:
        """What the emulator has sent by now (tampered with, counted), not yet buffered."""
        if not self.is_open:
            raise OSError("MemoryPort is closed")
        out = self.emulator.poll(self.clock())
        if out:
            if self.tamper is not None:
                out = self.tamper(out)
            self.bytes_from_device += len(out)
        return out

    def _pump(self) -> None:
        out = self._poll()
        if out:
            self._buf += out

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise OSError("MemoryPort is closed")
        data = bytes(data)
        self.bytes_to_device += len(data)
        self.emulator.receive(data, self.clock())
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = self._poll()
        buf = self._buf
        if not buf and type(out) is bytes and len(out) <= size:
            return out  # nothing was waiting and all of it fits: the emulator's bytes as they are
        if out:
            buf += out
        n = min(size, len(buf))
        out = bytes(buf[:n])
        del buf[:n]
        return out

    def read_all(self) -> bytes:
        out = self._poll()
        buf = self._buf
        if not buf and type(out) is bytes:
            return out
        if out:
            buf += out
        out = bytes(buf)
        buf.clear()
        return out

    @property
    def in_waiting(self) -> int:
        self._pump()
        return len(self._buf)

    def reset_input_buffer(self) -> None:
        self._pump()
        self._buf.clear()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.is_open = False


class PtyEmulator:
    """Run an emulator on a pseudo-terminal in a background thread.

    ``path`` is the slave device a driver opens (``serial_for_url(path)``). ``close()`` makes the
    port vanish (reads on the driver side then fail, as when a USB cable is pulled). Use as a
    context manager. The emulator sees ``time.monotonic()`` as its clock.
    """

    def __init__(self, emulator: Emulator, period_s: float = 0.0005) -> None:
        self.emulator = emulator
        self.period_s = period_s
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"pty-{type(emulator).__name__}", daemon=True)
        self.error: BaseException | None = None
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                r, _, _ = select.select([self._master], [], [], self.period_s)
                now = time.monotonic()
                with self._lock:
                    if r:
                        try:
                            data = os.read(self._master, 65536)
                        except OSError:
                            data = b""
                        if data:
                            self.emulator.receive(data, now)
                    out = self.emulator.poll(now)
                if out:
                    self._write_all(out)
        except BaseException as exc:  # noqa: BLE001 - the emulator thread must survive anything to hand it to the test through .error
            self.error = exc

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                time.sleep(0.0005)
                continue
            except OSError:
                return
            view = view[n:]

    def inject(self, data: bytes) -> None:
        """Write raw bytes to the driver as if the device had sent them (corruption tests)."""
        self._write_all(data)

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> PtyEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
