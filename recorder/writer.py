"""``DriveWriter``: the one MCAP writer every source (live, pcap, bag, simulator) goes through.

What it guarantees:

* one ``velodyne_msgs/msg/VelodyneScan`` per rotation (cut where the block-0 azimuth wraps past
  ``cut_azimuth_deg``, after a receive gap, or at ``max_scan_packets``), each packet with its own
  receive stamp;
* ``log_time`` = host receive time, ``publish_time`` and header stamps = device time in UTC;
* chunks closed, written and fsynced at least every ``flush_interval_s``, so a ``kill -9`` or a
  power cut loses at most that much;
* write errors (disk full, I/O errors) are counted and reported, never raised: the writer stops
  writing and the file stays readable up to the last flush (recover mode).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Literal

import numpy as np
from mcap.writer import CompressionType, Writer
from numpy.typing import ArrayLike

from canopycorr.frames import LIDAR_FRAME
from recorder import logformat as lf
from recorder.clock import (
    TOP_OF_HOUR_US_MAX,
    ClockOffset,
    OffsetEstimator,
    resolve_ms_of_week,
    resolve_top_of_hour,
    vlp16_device_time_ns,
)
from recorder.devicetime import position_device_time
from recorder.records import InsSolution

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
DEVICE_LIDAR = "vlp16"
PacketOutcome = Literal["written", "malformed", "failed"]
DEVICE_INS = "ins"


def software_version() -> str:
    """The installed canopycorr version (or ``unknown`` when run from a bare source tree)."""
    try:
        return version("canopycorr")
    except PackageNotFoundError:
        return "unknown"


class DriveWriter:
    """Writes one drive to an MCAP file in the canopycorr log format (thread-safe)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        flush_interval_s: float = 1.0,
        fsync: bool = True,
        cut_azimuth_deg: float = 0.0,
        max_scan_gap_s: float = 0.5,
        max_scan_packets: int = 4000,
        lidar_frame_id: str = LIDAR_FRAME,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r} not one of {sorted(COMPRESSIONS)}")
        if flush_interval_s <= 0:
            raise ValueError(f"flush_interval_s must be positive, got {flush_interval_s}")
        self.path = Path(path)
        self._lock = threading.RLock()
        self._fsync = fsync
        self._flush_interval_s = flush_interval_s
        self._cut = round(cut_azimuth_deg * 100) % 36000
        self._max_scan_gap_ns = int(max_scan_gap_s * 1e9)
        self._max_scan_packets = max_scan_packets  # bounds memory if the azimuth never wraps
        self._lidar_frame_id = lidar_frame_id
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._mcap = Writer(
            self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression], enable_data_crcs=True
        )
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.message_counts: dict[str, int] = {}
        self.rotations_written = 0
        self.write_errors = 0
        self.dropped_after_error = 0
        self.last_error: str | None = None
        self._failed = False
        self._closed = False
        self._last_flush = time.monotonic()
        self._bytes_flushed = 0
        self.flush_count = 0
        # the open rotation
        self._scan_stamps: list[int] = []
        self._scan_packets: list[bytes] = []
        self._scan_device_ns = 0
        self._scan_last_key = -1
        self._scan_last_receive_ns = 0
        self.offsets = {DEVICE_LIDAR: OffsetEstimator(DEVICE_LIDAR), DEVICE_INS: OffsetEstimator(DEVICE_INS)}
        # GPS time minus receive time of the last PPS-locked position packet ($GPRMC hour and date)
        self._gps_minus_receive_ns: int | None = None
        self._guarded(
            lambda: self._mcap.start(profile=lf.PROFILE, library=f"canopycorr {software_version()}")
        )
        recording = {
            lf.KEY_SOFTWARE_VERSION: software_version(),
            lf.KEY_CREATED_UTC: dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        meta = dict(metadata or {})
        recording.update(meta.pop(lf.METADATA_RECORDING, {}))
        recording[lf.KEY_LOG_FORMAT_VERSION] = lf.LOG_FORMAT_VERSION
        self.add_metadata(lf.METADATA_RECORDING, recording)
        for name, values in meta.items():
            self.add_metadata(name, values)
        self.flush()

    # --- context manager -------------------------------------------------------------------------
    def __enter__(self) -> DriveWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # --- state -------------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def failed(self) -> bool:
        """True once a write error stopped the writer (the file is readable up to the last flush)."""
        return self._failed

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the file so far (flushed chunks and records)."""
        if self._closed or self._failed:
            return self._bytes_flushed
        try:
            return self._file.tell()
        except (OSError, ValueError):
            return self._bytes_flushed

    def clock_offsets(self) -> dict[str, ClockOffset]:
        """Current device-minus-host offset estimates for the devices seen so far."""
        out = {}
        for name, est in self.offsets.items():
            e = est.estimate()
            if e is not None:
                out[name] = e
        return out

    # --- low level -------------------------------------------------------------------------------
    def _guarded(self, op: Callable[[], object]) -> bool:
        """Run a write; on OSError count it, remember it and stop writing (never raise)."""
        if self._failed or self._closed:
            self.dropped_after_error += 1
            return False
        try:
            op()
            return True
        except OSError as e:
            self._failed = True
            self.write_errors += 1
            self.last_error = f"{self.path}: {e.strerror or e}"
            return False

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        schema = lf.TOPIC_SCHEMAS[topic]
        sid = self._schemas.get(schema)
        if sid is None:
            sid = self._mcap.register_schema(
                name=schema, encoding=lf.SCHEMA_ENCODING, data=lf.MSGDEFS[schema].encode()
            )
            self._schemas[schema] = sid
        cid = self._mcap.register_channel(topic=topic, message_encoding=lf.MESSAGE_ENCODING, schema_id=sid)
        self._channels[topic] = cid
        self._sequence[topic] = 0
        self.message_counts.setdefault(topic, 0)
        return cid

    def _write(self, topic: str, log_time_ns: int, publish_time_ns: int, data: bytes) -> bool:
        def op() -> None:
            cid = self._channel(topic)
            seq = self._sequence[topic]
            self._mcap.add_message(
                channel_id=cid,
                log_time=int(log_time_ns),
                data=data,
                publish_time=max(0, int(publish_time_ns)),
                sequence=seq & 0xFFFFFFFF,
            )
            self._sequence[topic] = seq + 1
            self.message_counts[topic] += 1

        ok = self._guarded(op)
        if ok:
            self._maybe_flush()
        return ok

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self._flush_locked()

    def _flush_locked(self) -> None:
        def op() -> None:
            self._mcap.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
            self._bytes_flushed = self._file.tell()
            self.flush_count += 1

        self._guarded(op)
        self._last_flush = time.monotonic()

    def _gps_ref(self, receive_ns: int) -> int:
        """A receive time moved onto GPS time by the last locked position packet (else as it is)."""
        off = self._gps_minus_receive_ns
        return receive_ns if off is None else receive_ns + off

    # --- lidar -----------------------------------------------------------------------------------
    def write_lidar_packet(self, receive_ns: int, payload: bytes, device_ns: int | None = None) -> bool:
        """Add one 1206-byte data packet to the open rotation; a rotation is written when it completes.

        A packet of the wrong size cannot be a VelodynePacket: it goes to ``/recorder/malformed``
        (kept, not lost) and False is returned.
        """
        with self._lock:
            if len(payload) != lf.VLP16_DATA_SIZE:
                self._write_malformed_locked(receive_ns, payload, lf.PROTOCOL_VLP16_DATA)
                return False
            key = (lf.vlp16_first_azimuth(payload) - self._cut) % 36000
            if self._scan_packets and (
                key < self._scan_last_key
                or receive_ns - self._scan_last_receive_ns > self._max_scan_gap_ns
                or len(self._scan_packets) >= self._max_scan_packets
            ):
                self._emit_scan_locked()
            if device_ns is None:
                device_ns = vlp16_device_time_ns(lf.vlp16_top_of_hour_us(payload), self._gps_ref(receive_ns))
            self.offsets[DEVICE_LIDAR].update(device_ns, receive_ns)
            if not self._scan_packets:
                self._scan_device_ns = device_ns
            self._scan_stamps.append(int(receive_ns))
            self._scan_packets.append(bytes(payload))
            self._scan_last_key = key
            self._scan_last_receive_ns = receive_ns
            return True

    def _emit_scan_locked(self) -> None:
        if not self._scan_packets:
            return
        data = lf.encode_velodyne_scan(
            self._scan_device_ns, self._scan_stamps, self._scan_packets, self._lidar_frame_id
        )
        log_time = self._scan_stamps[-1]
        self._scan_stamps = []
        self._scan_packets = []
        self._scan_last_key = -1
        if self._write(lf.TOPIC_VELODYNE_PACKETS, log_time, self._scan_device_ns, data):
            self.rotations_written += 1

    def write_velodyne_scan(
        self,
        log_time_ns: int,
        stamp_ns: int,
        packet_stamps_ns: Sequence[int],
        packets: Sequence[bytes],
    ) -> bool:
        """Write a rotation that is already assembled (e.g. from a ROS bag), as it is.

        Closes the open rotation first, so scans stay in order.
        """
        with self._lock:
            self._emit_scan_locked()
            for t, p in zip(packet_stamps_ns, packets, strict=True):
                toh = lf.vlp16_top_of_hour_us(p)
                if toh < TOP_OF_HOUR_US_MAX:  # a corrupt stamp says nothing about the offset
                    self.offsets[DEVICE_LIDAR].update(resolve_top_of_hour(toh, int(t)), int(t))
            data = lf.encode_velodyne_scan(stamp_ns, packet_stamps_ns, packets, self._lidar_frame_id)
            ok = self._write(lf.TOPIC_VELODYNE_PACKETS, log_time_ns, stamp_ns, data)
            if ok:
                self.rotations_written += 1
            return ok

    @property
    def open_rotation_packets(self) -> int:
        return len(self._scan_packets)

    def write_position_packet(self, receive_ns: int, payload: bytes, device_ns: int | None = None) -> bool:
        """One 512-byte position packet as ``/velodyne_position`` (wrong size: ``/recorder/malformed``)."""
        with self._lock:
            if len(payload) != lf.VLP16_POSITION_SIZE:
                self._write_malformed_locked(receive_ns, payload, lf.PROTOCOL_VLP16_POSITION)
                return False
            _state, gps_ns = position_device_time(payload)
            if gps_ns is not None:
                self._gps_minus_receive_ns = gps_ns - receive_ns
            if device_ns is None:
                device_ns = gps_ns or vlp16_device_time_ns(
                    lf.vlp16_position_top_of_hour_us(payload), receive_ns
                )
            data = lf.encode_raw_packet(
                device_ns, receive_ns, lf.PROTOCOL_VLP16_POSITION, payload, self._lidar_frame_id
            )
            return self._write(lf.TOPIC_VELODYNE_POSITION, receive_ns, device_ns, data)

    def write_vlp16(self, protocol: str, receive_ns: int, payload: bytes) -> PacketOutcome:
        """Validate a received VLP-16 datagram and write it where it belongs.

        ``protocol`` is :data:`~recorder.logformat.PROTOCOL_VLP16_DATA` or ``..._POSITION``. A packet
        that fails validation (size, block flags) goes to ``/recorder/malformed``, kept, not lost.
        Returns ``"written"``, ``"malformed"`` or ``"failed"`` (a write error stopped the writer).
        """
        if protocol == lf.PROTOCOL_VLP16_DATA:
            check, write = lf.check_vlp16_data_packet, self.write_lidar_packet
        elif protocol == lf.PROTOCOL_VLP16_POSITION:
            check, write = lf.check_vlp16_position_packet, self.write_position_packet
        else:
            raise ValueError(f"not a VLP-16 stream: {protocol!r}")
        if check(payload) is not None:
            self.write_malformed(receive_ns, payload, protocol)
            return "malformed"
        return "written" if write(receive_ns, payload) else "failed"

    # --- INS -------------------------------------------------------------------------------------
    def write_ins_raw(self, receive_ns: int, payload: bytes, protocol: str) -> bool:
        """Raw INS bytes as received (a binary frame, an NMEA sentence or a chunk of either)."""
        with self._lock:
            data = lf.encode_raw_packet(receive_ns, receive_ns, protocol, payload, lf.INS_FRAME)
            return self._write(lf.TOPIC_INS_RAW, receive_ns, receive_ns, data)

    def write_ins_solution(self, receive_ns: int, solution: InsSolution) -> bool:
        """A decoded solution: ``/ins/solution`` plus ``/ins/imu`` and ``/ins/fix`` for viewers."""
        with self._lock:
            if self._gps_minus_receive_ns is not None and solution.gps_ms_of_week >= 0:
                # a bare ms-of-week takes its week from the LiDAR's GPS date, not the host clock
                week_ref = self._gps_ref(receive_ns)
                solution = replace(
                    solution, device_time_ns=resolve_ms_of_week(solution.gps_ms_of_week, week_ref)
                )
            t = solution.device_time_ns
            self.offsets[DEVICE_INS].update(t, receive_ns)
            ok = self._write(lf.TOPIC_INS_SOLUTION, receive_ns, t, lf.encode_ins_solution(solution))
            ok &= self._write(lf.TOPIC_INS_IMU, receive_ns, t, lf.encode_imu_from_solution(solution))
            ok &= self._write(lf.TOPIC_INS_FIX, receive_ns, t, lf.encode_navsatfix_from_solution(solution))
            return ok

    # --- other topics ----------------------------------------------------------------------------
    def write_truth_pose(
        self, t_ns: int, rotation: ArrayLike, translation: Sequence[float] | ArrayLike
    ) -> bool:
        """Ground-truth base_link pose in ``world`` (simulated drives): ``R_world_body``, position."""
        with self._lock:
            data = lf.encode_pose_stamped(
                t_ns, np.asarray(rotation, dtype=np.float64), np.asarray(translation)
            )
            return self._write(lf.TOPIC_TRUTH_POSE, t_ns, t_ns, data)

    def write_stats(self, receive_ns: int, stats: lf.RecorderStats) -> bool:
        """One ``/recorder/stats`` message."""
        with self._lock:
            return self._write(
                lf.TOPIC_RECORDER_STATS, receive_ns, receive_ns, lf.encode_recorder_stats(stats)
            )

    def write_status(self, receive_ns: int, status: lf.RecorderStatus) -> bool:
        """One ``/recorder/status`` message (the field state and its warnings)."""
        with self._lock:
            return self._write(
                lf.TOPIC_RECORDER_STATUS, receive_ns, receive_ns, lf.encode_recorder_status(status)
            )

    def write_prescription(self, sent_ns: int, msg: lf.PrescriptionMsg) -> bool:
        """One ``/prescription``: log time when it was sent (host), publish time the arrival (device)."""
        with self._lock:
            return self._write(lf.TOPIC_PRESCRIPTION, sent_ns, msg.stamp_ns, lf.encode_prescription(msg))

    def write_malformed(self, receive_ns: int, payload: bytes, stream: str) -> bool:
        """Keep bytes that failed validation (``stream`` names where they came from)."""
        with self._lock:
            return self._write_malformed_locked(receive_ns, payload, stream)

    def _write_malformed_locked(self, receive_ns: int, payload: bytes, stream: str) -> bool:
        data = lf.encode_raw_packet(receive_ns, receive_ns, stream, payload, "")
        return self._write(lf.TOPIC_RECORDER_MALFORMED, receive_ns, receive_ns, data)

    def add_metadata(self, name: str, values: Mapping[str, str]) -> bool:
        """A metadata record; every value must be a str (structured values as JSON strings)."""
        bad = [k for k, v in values.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise TypeError(f"metadata {name!r}: values of {bad} are not str (encode structures as JSON)")
        with self._lock:
            return self._guarded(lambda: self._mcap.add_metadata(name, dict(values)))

    # --- flushing and closing ----------------------------------------------------------------------
    def tick(self, host_ns: int) -> None:
        """Periodic call from a live session: close a rotation the sensor stopped feeding, flush on time."""
        with self._lock:
            if self._closed:
                return
            if self._scan_packets and host_ns - self._scan_last_receive_ns > self._max_scan_gap_ns:
                self._emit_scan_locked()
            self._maybe_flush()

    def flush(self) -> None:
        """Close the open chunk, write it and fsync (the open rotation stays open)."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def close_metadata(self) -> dict[str, str]:
        """The ``canopycorr.close`` record: counts per topic, clock offsets, write errors."""
        return {
            lf.KEY_MESSAGE_COUNTS: json.dumps(self.message_counts, sort_keys=True),
            lf.KEY_CLOCK_OFFSETS: json.dumps({k: v.as_dict() for k, v in self.clock_offsets().items()}),
            lf.KEY_WRITE_ERRORS: str(self.write_errors),
            lf.KEY_LAST_ERROR: self.last_error or "",
        }

    def close(self) -> None:
        """Write the open rotation, the close metadata and the summary; close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._emit_scan_locked()
            if not self._failed:
                self._guarded(lambda: self._mcap.add_metadata(lf.METADATA_CLOSE, self.close_metadata()))

                def finish() -> None:
                    self._mcap.finish()
                    self._file.flush()
                    if self._fsync:
                        os.fsync(self._file.fileno())
                    self._bytes_flushed = self._file.tell()

                self._guarded(finish)
            self._closed = True
            try:
                self._file.close()
            except OSError as e:
                self.write_errors += 1
                self.last_error = f"{self.path}: {e.strerror or e}"
