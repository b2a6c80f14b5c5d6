"""A UDP receiver thread: large kernel buffer, kernel drop counter, optional source filter.

Each datagram is stamped on the recorder's host clock the moment ``recvmsg`` returns and handed to
a callback. Drops in the kernel (socket buffer overflow) are read from ``SO_RXQ_OVFL`` ancillary
data where the platform has it, so ``/recorder/stats`` can report them exactly.
"""

from __future__ import annotations

import socket
import struct
import threading
from collections.abc import Callable

from recorder.clock import HostClock
from recorder.sources.endpoints import Endpoint

SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
DEFAULT_RCVBUF = 32 << 20
MAX_DATAGRAM = 65535

Handler = Callable[[int, bytes], None]


class UdpReceiver:
    """Receives datagrams on ``endpoint`` in a daemon thread until :meth:`stop`."""

    def __init__(
        self,
        name: str,
        endpoint: Endpoint,
        handler: Handler,
        clock: HostClock,
        *,
        rcvbuf: int = DEFAULT_RCVBUF,
    ) -> None:
        self.name = name
        self.endpoint = endpoint
        self._handler = handler
        self._clock = clock
        self._stop = threading.Event()
        self.received = 0
        self.filtered = 0
        self.kernel_dropped = 0
        self.errors = 0
        self.last_error: str | None = None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, rcvbuf)
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.rcvbuf = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._ovfl = True
        except OSError:
            self._ovfl = False
        try:
            sock.bind((endpoint.host, endpoint.port))
        except OSError as e:
            sock.close()
            raise OSError(e.errno, f"{name}: cannot bind {endpoint.url}: {e.strerror}") from None
        sock.settimeout(0.2)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name=f"udp-{name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        sock = self._sock
        now = self._clock.now_ns
        handler = self._handler
        source = self.endpoint.source
        cmsg_size = socket.CMSG_SPACE(4)
        while not self._stop.is_set():
            try:
                data, anc, _flags, addr = sock.recvmsg(MAX_DATAGRAM, cmsg_size)
            except TimeoutError:
                continue
            except OSError as e:
                if self._stop.is_set():
                    break
                self.errors += 1
                self.last_error = f"{self.name}: {e}"
                continue
            t = now()
            for level, kind, value in anc:
                if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                    self.kernel_dropped = struct.unpack("I", value[:4])[0]
            if source is not None and addr[0] != source:
                self.filtered += 1
                continue
            self.received += 1
            handler(t, data)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()
