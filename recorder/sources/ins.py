"""The INS source: a serial port / pty (pyserial), UDP or TCP, parsed as Inertial Labs or NMEA.

Byte chunks are handed on exactly as read (``/ins/raw``: concatenated they are the byte stream) and
every solution the protocol parser completes follows with the chunk's receive stamp. A device that
vanishes (USB unplugged, TCP peer gone) is counted and reopened once a second; the other streams
keep recording meanwhile.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable
from typing import Protocol

import serial

from recorder import logformat as lf
from recorder.clock import HostClock
from recorder.protocols.inertiallabs import FrameParser
from recorder.protocols.nmea import NmeaParser
from recorder.records import InsSolution
from recorder.sources.endpoints import Endpoint

RawHandler = Callable[[int, bytes], None]
SolutionHandler = Callable[[int, InsSolution], None]
REOPEN_INTERVAL_S = 1.0


InsParser = FrameParser | NmeaParser


def make_parser(protocol: str) -> InsParser:
    """The streaming parser for ``protocol`` (``inertiallabs`` or ``nmea``)."""
    if protocol == lf.PROTOCOL_INERTIALLABS:
        return FrameParser()
    if protocol == lf.PROTOCOL_NMEA:
        return NmeaParser()
    raise ValueError(f"INS protocol {protocol!r} not one of {', '.join(lf.INS_PROTOCOLS)}")


def rejected_count(parser: InsParser) -> int:
    """Frames or sentences the parser rejected (bad checksum, bad length, malformed)."""
    if isinstance(parser, FrameParser):
        return parser.stats.bad_checksum + parser.stats.bad_length
    return parser.stats.bad_checksum + parser.stats.malformed


class _Transport(Protocol):
    def read(self) -> bytes: ...
    def close(self) -> None: ...


class _SerialTransport:
    def __init__(self, ep: Endpoint) -> None:
        self._port = serial.Serial(ep.path, ep.baud, timeout=0.1)

    def read(self) -> bytes:
        n = self._port.in_waiting
        return bytes(self._port.read(n if n > 0 else 1))

    def close(self) -> None:
        self._port.close()


class _UdpTransport:
    def __init__(self, ep: Endpoint) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self._sock.bind((ep.host, ep.port))
        self._sock.settimeout(0.1)
        self._source = ep.source
        self.port = self._sock.getsockname()[1]

    def read(self) -> bytes:
        try:
            data, addr = self._sock.recvfrom(65535)
        except TimeoutError:
            return b""
        if self._source is not None and addr[0] != self._source:
            return b""
        return data

    def close(self) -> None:
        self._sock.close()


class _TcpTransport:
    def __init__(self, ep: Endpoint) -> None:
        self._sock = socket.create_connection((ep.host, ep.port), timeout=2.0)
        self._sock.settimeout(0.1)

    def read(self) -> bytes:
        try:
            data = self._sock.recv(65536)
        except TimeoutError:
            return b""
        if not data:
            raise ConnectionError("peer closed the connection")
        return data

    def close(self) -> None:
        self._sock.close()


def _open(ep: Endpoint) -> _Transport:
    if ep.scheme in ("serial", "pty"):
        return _SerialTransport(ep)
    if ep.scheme == "udp":
        return _UdpTransport(ep)
    if ep.scheme == "tcp":
        return _TcpTransport(ep)
    raise ValueError(f"INS endpoint scheme {ep.scheme!r} not supported")


class InsReader:
    """Reads the INS endpoint in a daemon thread, parses, and calls the handlers until :meth:`stop`."""

    def __init__(
        self,
        endpoint: Endpoint,
        protocol: str,
        on_raw: RawHandler,
        on_solution: SolutionHandler,
        clock: HostClock,
    ) -> None:
        self.endpoint = endpoint
        self.protocol = protocol
        self.parser = make_parser(protocol)
        self._on_raw = on_raw
        self._on_solution = on_solution
        self._clock = clock
        self._stop = threading.Event()
        self.chunks = 0
        self.bytes = 0
        self.solutions = 0
        self.disconnects = 0
        self.parse_errors = 0
        self.connected = False
        self.last_error: str | None = None
        self._transport: _Transport | None = None
        self._try_open()  # a UDP port or a device present at start opens now; else retried
        self._thread = threading.Thread(target=self._run, name="ins", daemon=True)

    @property
    def udp_port(self) -> int | None:
        return getattr(self._transport, "port", None)

    @property
    def rejected(self) -> int:
        return rejected_count(self.parser) + self.parse_errors

    def start(self) -> None:
        self._thread.start()

    def _try_open(self) -> None:
        try:
            self._transport = _open(self.endpoint)
            self.connected = True
        except (OSError, serial.SerialException) as e:
            self._transport = None
            self.connected = False
            self.last_error = f"INS {self.endpoint.url}: {e}"

    def _run(self) -> None:
        now = self._clock.now_ns
        next_open = 0.0
        while not self._stop.is_set():
            if self._transport is None:
                if time.monotonic() < next_open:
                    self._stop.wait(0.05)
                    continue
                self._try_open()
                next_open = time.monotonic() + REOPEN_INTERVAL_S
                continue
            try:
                chunk = self._transport.read()
            except (OSError, serial.SerialException) as e:
                self.disconnects += 1
                self.last_error = f"INS {self.endpoint.url}: {e}"
                self.connected = False
                with contextlib.suppress(OSError, serial.SerialException):
                    self._transport.close()
                self._transport = None
                next_open = time.monotonic() + REOPEN_INTERVAL_S
                continue
            if not chunk:
                continue
            t = now()
            self.chunks += 1
            self.bytes += len(chunk)
            self._on_raw(t, chunk)
            try:
                for _frame, sol in self.parser.feed(chunk, reference_ns=t):
                    self.solutions += 1
                    self._on_solution(t, sol)
            except ValueError as e:  # a parser that gives up on a chunk: the raw bytes are kept
                self.parse_errors += 1
                self.last_error = f"INS {self.endpoint.url}: {e}"

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self._transport is not None:
            with contextlib.suppress(OSError, serial.SerialException):
                self._transport.close()
