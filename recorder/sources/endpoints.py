"""Source endpoints given as URLs: ``udp://HOST:PORT[?source=ADDR]``, ``tcp://HOST:PORT``,
``serial:///dev/ttyUSB0?baud=460800`` and ``pty:///dev/pts/N`` (a pseudo-terminal, opened like a
serial port)."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from recorder.errors import RecorderError

SCHEMES = ("udp", "tcp", "serial", "pty")
DEFAULT_BAUD = 460_800


class EndpointError(RecorderError):
    """A source URL that cannot be used (names the URL and the part that is wrong)."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed source URL: scheme, host/port or device path and baud, optional source filter."""

    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = DEFAULT_BAUD
    source: str | None = None
    """Only accept datagrams from this address (UDP)."""

    @property
    def url(self) -> str:
        """The endpoint written back as a URL (for the configuration record)."""
        if self.scheme in ("serial", "pty"):
            return f"{self.scheme}://{self.path}?baud={self.baud}"
        q = f"?source={self.source}" if self.source else ""
        return f"{self.scheme}://{self.host}:{self.port}{q}"


def parse_endpoint(url: str, *, default_port: int | None = None) -> Endpoint:
    """Parse a source URL; raise :class:`EndpointError` naming what is wrong."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in SCHEMES:
        raise EndpointError(f"{url!r}: scheme {scheme or '(none)'!r} not one of {', '.join(SCHEMES)}")
    query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
    unknown = set(query) - {"baud", "source"}
    if unknown:
        raise EndpointError(f"{url!r}: unknown option(s) {', '.join(sorted(unknown))}")
    if scheme in ("serial", "pty"):
        path = parts.path or parts.netloc
        if not path:
            raise EndpointError(f"{url!r}: no device path (e.g. serial:///dev/ttyUSB0?baud=460800)")
        try:
            baud = int(query.get("baud", DEFAULT_BAUD))
        except ValueError:
            raise EndpointError(f"{url!r}: baud {query['baud']!r} is not an integer") from None
        return Endpoint(scheme, path=path, baud=baud)
    try:
        port = parts.port if parts.port is not None else default_port
    except ValueError:
        raise EndpointError(f"{url!r}: port is not a number 0..65535") from None
    if port is None:
        raise EndpointError(f"{url!r}: no port")
    host = parts.hostname or ("0.0.0.0" if scheme == "udp" else "")
    if not host:
        raise EndpointError(f"{url!r}: no host")
    source = query.get("source")
    if source is not None:
        try:
            ipaddress.IPv4Address(source)
        except ValueError:
            raise EndpointError(
                f"{url!r}: source {source!r} is not an IPv4 address (e.g. 192.168.1.201)"
            ) from None
    return Endpoint(scheme, host=host, port=port, source=source)
