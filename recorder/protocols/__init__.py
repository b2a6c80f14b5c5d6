"""Byte-exact sensor protocols: encoders (for the simulator and fixtures) and streaming decoders.

* :mod:`recorder.protocols.vlp16` - VLP-16 1206-byte data packet fields (sizes, offsets, ids).
* :mod:`recorder.protocols.position` - VLP-16 512-byte position (telemetry) packet.
* :mod:`recorder.protocols.inertiallabs` - Inertial Labs binary frames, OPVT (0x52) output.
* :mod:`recorder.protocols.nmea` - NMEA 0183 checksum, ``$PASHR``/``$GPGGA``/``$GPRMC``/``$GPHDT``.

Layouts follow the project's sensor notes (docs/sensors.md). Decoders never raise on a corrupt
stream: streaming parsers skip to the next frame and count what they dropped; one-shot decoders of a
single packet raise :class:`ProtocolError` naming the field and offset.
"""

from __future__ import annotations

from recorder.errors import RecorderError


class ProtocolError(RecorderError):
    """A packet or frame that does not follow its protocol; the message names the field and offset."""
