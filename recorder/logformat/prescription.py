"""``/prescription``: one spray prescription of a live correction, its record and CDR codec.

A live ``record --correct`` sends each prescription to the sprayer as a datagram and hands the
same record to the recording session, which writes it here (log time = the host time it was
sent). The record is plain numbers and strings, so the recorder stays free of the replay code
that computes it.
"""

from __future__ import annotations

from dataclasses import dataclass

from recorder.cdr import F64, I64, U32, CdrReader, CdrWriter, LogFormatError
from recorder.logformat.names import SCHEMA_PRESCRIPTION


@dataclass(frozen=True)
class PrescriptionMsg:
    """One prescription: a slice of the row, one nozzle distance, a rate per height section.

    Times: ``stamp_ns`` the predicted nozzle arrival on device time (UTC ns); ``t_arrive_ns`` the
    same on the host clock, ``sent_ns`` when it was sent (host), ``lead_ms`` their difference;
    ``pose_age_ms`` the age of the newest INS sample used at sending. The four section arrays
    have one entry per height section, lowest first.
    """

    stamp_ns: int
    row_start_m: float
    row_end_m: float
    distance_m: float
    model: str
    slice_index: int
    t_arrive_ns: int
    sent_ns: int
    lead_ms: float
    pose_age_ms: float
    z_min_m: tuple[float, ...]
    z_max_m: tuple[float, ...]
    rate_pct: tuple[float, ...]
    density_pts_m2: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.rate_pct)
        if not len(self.z_min_m) == len(self.z_max_m) == len(self.density_pts_m2) == n:
            raise LogFormatError(
                f"prescription of slice {self.slice_index}: the section arrays differ in length "
                f"(z_min_m {len(self.z_min_m)}, z_max_m {len(self.z_max_m)}, rate_pct {n}, "
                f"density_pts_m2 {len(self.density_pts_m2)})"
            )


def encode_prescription(msg: PrescriptionMsg, frame_id: str = "") -> bytes:
    """``canopycorr_msgs/msg/Prescription`` (definition in :mod:`recorder.logformat.schemas`)."""
    out = CdrWriter()
    out.header(msg.stamp_ns, frame_id)
    for v in (msg.row_start_m, msg.row_end_m, msg.distance_m):
        out.pack(F64, 8, float(v))
    out.string(msg.model)
    for n in (msg.slice_index, msg.t_arrive_ns, msg.sent_ns):
        out.pack(I64, 8, int(n))
    out.pack(F64, 8, float(msg.lead_ms))
    out.pack(F64, 8, float(msg.pose_age_ms))
    for values in (msg.z_min_m, msg.z_max_m, msg.rate_pct, msg.density_pts_m2):
        out.pack(U32, 4, len(values))
        if values:  # an empty sequence has no element to align (as the ROS 2 serializer)
            out.f64s(values)
    return out.done()


def decode_prescription(data: bytes) -> PrescriptionMsg:
    """Inverse of :func:`encode_prescription`."""
    r = CdrReader(data, SCHEMA_PRESCRIPTION)
    stamp_ns, _ = r.header()
    start, end, distance = (r.unpack(F64, 8, name)[0] for name in ("row_start_m", "row_end_m", "distance_m"))
    model = r.string("model")
    index, arrive, sent = (r.unpack(I64, 8, name)[0] for name in ("slice_index", "t_arrive_ns", "sent_ns"))
    (lead,) = r.unpack(F64, 8, "lead_ms")
    (age,) = r.unpack(F64, 8, "pose_age_ms")
    arrays = []
    for name in ("z_min_m", "z_max_m", "rate_pct", "density_pts_m2"):
        (n,) = r.unpack(U32, 4, f"{name}.length")
        arrays.append(tuple(r.f64s(n, name)) if n else ())
    return PrescriptionMsg(stamp_ns, start, end, distance, model, index, arrive, sent, lead, age, *arrays)
