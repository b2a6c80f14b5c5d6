"""The live prescriber: each complete slice, for each nozzle, sent just in time before it arrives.

A :class:`~replay.stages.BandStage` on the live engine. For every complete
:class:`~replay.slices.SliceCloud` (and every empty slice between two, so the sprayer also hears
when to close its valves) and every nozzle distance ``d``:

1. the arrival is predicted from the timeline's newest settled odometer reading and speed: the
   nozzle reaches the slice's start ``s`` when the track distance is ``s + d``;
2. the send is scheduled at that arrival minus the lead minus :data:`SEND_MARGIN_S`, on the host
   clock (device time + the lower envelope of the INS's ``receive - device``);
3. at the due time the job takes the newest INS samples (straight from the recorder's loop, not
   behind the queue), predicts the arrival again and the pose at it
   (:func:`canopycorr.prescription.predict_pose`, velocities fitted over the newest
   :data:`~canopycorr.prescription.PREDICT_WINDOW` samples: 1 cm position steps over 20 ms alone
   would be 0.5 m/s of noise),
   computes the prescription (:func:`replay.prescribe.prescribe_slice`), stamps ``sent_ns``,
   sends the datagram and hands the record to the recording session (``/prescription``).

A job looks again half way to its due time until it is near, so a change of speed is seen in
time; a prescription that cannot make its lead is sent at once and counted late. While the INS
is silent (:data:`INS_SILENT_S`) or the vehicle stands, a job waits. When the recording ends,
the prescriptions not yet due are not sent (no pose will come for them): counted as ``unsent``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from canopycorr.correction import MODEL_RIGID, Pose
from canopycorr.frames import attitude_to_matrix
from canopycorr.prescription import PREDICT_WINDOW, Prescription, predict_pose
from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from replay.band import BandScan
from replay.live_feed import LiveFeed
from replay.live_timeline import LiveTimeline
from replay.prescribe import PrescriptionConfig, prescribe_slice
from replay.prescription_sender import SendScheduler, UdpSender, datagram
from replay.slices import SliceAccumulator, SliceCloud, SlicePart

#: Sent this long (s) before the lead is due, for the wake-up and the work of sending.
SEND_MARGIN_S = 0.070
#: A job looks at the newest samples half way to its predicted due time, again and again until
#: the due time is within this long (s); then it waits for it exactly (within
#: :data:`WAKE_TOLERANCE_S`), predicts once more and sends.
PREPARE_S = 0.050
WAKE_TOLERANCE_S = 0.001
#: At the due time a pose older than :data:`POSE_FRESH_S` waits for the next INS sample (50 Hz),
#: polling every :data:`POSE_POLL_S`, at most :data:`POSE_WAIT_S`: the send margin less what the
#: work of sending may take, so the lead is still kept.
POSE_FRESH_S = 0.015
POSE_POLL_S = 0.002
POSE_WAIT_S = SEND_MARGIN_S - 0.015
#: Below this speed (m/s) no arrival is predicted: the job looks again after :data:`RETRY_S`.
MIN_SPEED_MPS = 0.1
RETRY_S = 0.02
#: With no INS sample for this long (s, five samples at 50 Hz) no prescription is sent: it waits
#: for the INS (a pose older than this is no pose to spray by).
INS_SILENT_S = 0.1
#: Live, a slice is complete once the sensor is this far (m) past its end. A later scan reached
#: at most 1.10 m back on the simulated drives; the offline twin waits 1.5 m
#: (:data:`replay.slices.REACH_M`); live the nozzle at 2.44 m then still has 1 m (0.8 s) to go.
#: A point that comes too late for its slice is counted (``points_late``), not used.
LIVE_REACH_M = 1.2
_NS = 1_000_000_000


@dataclass(frozen=True)
class Odometer:
    """The newest settled odometer reading: device time (s), distance (m), ENU position, speed."""

    t_s: float
    distance_m: float
    position: np.ndarray
    speed_mps: float


@dataclass
class LiveCounts:
    """What the prescriber sent: counts per distance, lead and pose age of each, late ones."""

    lead_s: float
    sent: dict[float, int] = field(default_factory=dict)
    late: int = 0
    empty: int = 0
    unsent: int = 0
    waited_again: int = 0
    lead_ms: list[float] = field(default_factory=list)
    pose_age_ms: list[float] = field(default_factory=list)
    compute_ms: list[float] = field(default_factory=list)  # from the decision to send to sending

    @property
    def total(self) -> int:
        return sum(self.sent.values())


class LivePrescriber:
    """Slices in (from the engine's thread), prescriptions out just in time (the sender's thread)."""

    def __init__(
        self,
        config: PrescriptionConfig,
        model: str,
        feed: LiveFeed,
        timeline: LiveTimeline,
        clock: Callable[[], int],
        scheduler: SendScheduler,
        *,
        sender: UdpSender | None = None,
        submit: Callable[[lf.PrescriptionMsg], None] | None = None,
        reach_m: float = LIVE_REACH_M,
    ) -> None:
        self.config = config
        self.model = model
        self.feed = feed
        self.timeline = timeline
        self.clock = clock
        self.scheduler = scheduler
        self.sender = sender
        self.submit = submit
        self.accumulator = SliceAccumulator(config.slice_m, reach_m=reach_m)
        self.counts = LiveCounts(config.lead_s)
        self._odometer: Odometer | None = None
        self._next_index: int | None = None

    # --- the engine's side ---------------------------------------------------------------------------
    def add(self, band: BandScan, timeline: InsTimeline) -> None:
        clouds = self.accumulator.add(band, timeline)
        self._publish_odometer()
        for cloud in clouds:
            self._schedule(cloud)

    def finish(self, timeline: InsTimeline) -> None:
        self._publish_odometer()
        for cloud in self.accumulator.finish():
            self._schedule(cloud)

    def _publish_odometer(self) -> None:
        if len(self.timeline) == 0:
            return
        t, d, p = self.timeline.odometer()
        self._odometer = Odometer(t, d, p, self.timeline.speed_mps())  # one reference, swapped whole

    def _schedule(self, cloud: SliceCloud) -> None:
        """The slice and the empty ones before it since the last; each nozzle's send scheduled."""
        cloud = in_world(cloud) if self.model == MODEL_RIGID else cloud
        start = cloud.index if self._next_index is None else self._next_index
        for index in range(start, cloud.index + 1):
            slice_ = cloud if index == cloud.index else SliceCloud(index, *self._span(index), ())
            now = self.clock()
            for d in self.config.distances_m:
                self.scheduler.at(next_look(now, self._due_ns(slice_.row_start_m + d)), self._job(slice_, d))
        self._next_index = max(cloud.index + 1, start)

    def _span(self, index: int) -> tuple[float, float]:
        return index * self.config.slice_m, (index + 1) * self.config.slice_m

    # --- timing --------------------------------------------------------------------------------------
    def host_ns(self, t_s: float) -> int:
        """Device time (s) on the host clock (ns): plus the INS's lower receive envelope."""
        offset = self.feed.host_minus_device_ns or 0
        return round(t_s * _NS) + offset

    def _due_ns(self, target_m: float) -> int:
        odo = self._odometer
        if odo is None or odo.speed_mps < MIN_SPEED_MPS:
            return self.clock()
        t_arrive = odo.t_s + (target_m - odo.distance_m) / odo.speed_mps
        return self.host_ns(t_arrive) - round((self.config.lead_s + SEND_MARGIN_S) * _NS)

    def newest_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The newest :data:`~canopycorr.prescription.PREDICT_WINDOW` INS samples: times (s),
        rotations, ENU positions (None before two samples or an ENU origin)."""
        items = self.feed.latest[-PREDICT_WINDOW:]
        origin = self.timeline.origin
        if len(items) < 2 or origin is None:
            return None
        sols = [item.solution for item in items]
        t = np.array([s.device_time_ns / _NS for s in sols])
        if np.any(np.diff(t) <= 0):
            return None
        att = np.array([(s.roll_deg, s.pitch_deg, s.yaw_deg) for s in sols])
        geo = np.array([(s.latitude_deg, s.longitude_deg, s.altitude_m) for s in sols])
        rot = attitude_to_matrix(att[:, 0], att[:, 1], att[:, 2])
        return t, rot, origin.to_enu(geo[:, 0], geo[:, 1], geo[:, 2])

    def arrival_s(self, target_m: float, t_new: float, p_new: np.ndarray) -> float | None:
        """Device time the track distance reaches ``target_m``, from the newest sample (None: standing)."""
        odo = self._odometer
        if odo is None or odo.speed_mps < MIN_SPEED_MPS:
            return None
        ahead = float(np.linalg.norm(p_new - odo.position)) if t_new > odo.t_s else 0.0
        return t_new + (target_m - (odo.distance_m + ahead)) / odo.speed_mps

    # --- the sender's side ---------------------------------------------------------------------------
    def _job(self, cloud: SliceCloud, distance_m: float) -> Callable[[bool], int | None]:
        def run(final: bool) -> int | None:
            if final:  # the recording ended before this one was due
                self.counts.unsent += 1
                return None
            now = self.clock()
            retry = now + round(RETRY_S * _NS)
            samples = self.newest_samples()
            if samples is None or now - self.host_ns(float(samples[0][-1])) > INS_SILENT_S * _NS:
                return retry  # no fresh INS: wait for it
            t, rot, pos = samples
            t_arrive = self.arrival_s(cloud.row_start_m + distance_m, float(t[-1]), pos[-1])
            if t_arrive is None:  # standing
                return retry
            due = self.host_ns(t_arrive) - round((self.config.lead_s + SEND_MARGIN_S) * _NS)
            if due > now + round(WAKE_TOLERANCE_S * _NS):
                self.counts.waited_again += 1
                return next_look(now, due)  # not yet: look again, at the due time at the latest
            wait_until = due + round(POSE_WAIT_S * _NS)
            if now - self.host_ns(float(t[-1])) > POSE_FRESH_S * _NS and now < wait_until:
                return min(wait_until, now + round(POSE_POLL_S * _NS))  # the next INS sample is near
            pose = predict_pose(t, rot, pos, t_arrive, window=PREDICT_WINDOW)
            presc = prescribe_slice(
                cloud, distance_m, self.model, pose, t_arrive, self.config, pose_time_s=float(t[-1])
            )
            self._send(cloud, presc, now)
            return None

        return run

    def _send(self, cloud: SliceCloud, presc: Prescription, decided_ns: int) -> None:
        t_arrive_ns = self.host_ns(presc.t_arrive_s)
        pose_ns = self.host_ns(presc.pose_time_s)
        sections = presc.sections
        sent_ns = self.clock()
        msg = lf.PrescriptionMsg(
            stamp_ns=round(presc.t_arrive_s * _NS),
            row_start_m=presc.row_start_m,
            row_end_m=presc.row_end_m,
            distance_m=presc.distance_m,
            model=presc.model,
            slice_index=cloud.index,
            t_arrive_ns=t_arrive_ns,
            sent_ns=sent_ns,
            lead_ms=(t_arrive_ns - sent_ns) / 1e6,
            pose_age_ms=(sent_ns - pose_ns) / 1e6,
            z_min_m=tuple(s.z_min_m for s in sections),
            z_max_m=tuple(s.z_max_m for s in sections),
            rate_pct=tuple(s.rate_pct for s in sections),
            density_pts_m2=tuple(s.density_pts_m2 for s in sections),
        )
        if self.sender is not None:
            self.sender.send(datagram(msg))
        if self.submit is not None:
            self.submit(msg)
        c = self.counts
        c.sent[presc.distance_m] = c.sent.get(presc.distance_m, 0) + 1
        c.late += msg.lead_ms < 1e3 * c.lead_s
        c.empty += not cloud.parts
        c.lead_ms.append(msg.lead_ms)
        c.pose_age_ms.append(msg.pose_age_ms)
        c.compute_ms.append((sent_ns - decided_ns) / 1e6)


def in_world(cloud: SliceCloud) -> SliceCloud:
    """The slice's parts as one, in world coordinates (ENU) with an identity sensing pose.

    For the rigid model this is the same correction (``nozzle_T_world @ world_T_body_sense @ p``)
    with one transform at sending instead of one per scan: done once, when the slice completes,
    it keeps the work at sending (and so the pose's age) small. Not for ``none``, ``so3`` or
    ``paper``, which use the sensing attitude itself.
    """
    if len(cloud.parts) == 0:
        return cloud
    world = np.concatenate(
        [p.points_body @ p.pose_sense.rotation.T + p.pose_sense.translation for p in cloud.parts]
    )
    times = np.concatenate([p.times_s for p in cloud.parts])
    part = SlicePart(Pose(cloud.parts[0].pose_sense.time_s), world, times)
    return SliceCloud(cloud.index, cloud.row_start_m, cloud.row_end_m, (part,))


def next_look(now_ns: int, due_ns: int) -> int:
    """When a job looks again: at its due time once that is within :data:`PREPARE_S`, else half
    way there (at least :data:`PREPARE_S` on), so a change of speed is seen in time."""
    ahead = due_ns - now_ns
    prepare = round(PREPARE_S * _NS)
    if ahead <= prepare:
        return due_ns
    return now_ns + max(prepare, ahead // 2)


def percentiles(values: list[float]) -> tuple[float, float, float]:
    """(p50, p99, max) of ``values`` (NaN when empty)."""
    if not values:
        return math.nan, math.nan, math.nan
    a = np.asarray(values)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())
