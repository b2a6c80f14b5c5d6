"""Record a simulated drive to MCAP through the recorder's writer, with its truth in the same file.

The events go through :class:`recorder.writer.DriveWriter` exactly as live sensors would (receive
time = host clock); INS bytes are decoded by the same protocol parsers as a live recording. The
truth goes in as metadata records (the simulation config, which rebuilds everything, and a tree
table) and as ``/truth/pose`` (base_link in the world at :data:`TRUTH_RATE_HZ`, stamped in true UTC).
The recording's ``created_utc`` is the simulated start, so the same config writes the same file.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
from pathlib import Path

import numpy as np

from canopycorr.frames import LIDAR_FRAME
from recorder import logformat as lf
from recorder.protocols.inertiallabs import FrameParser
from recorder.protocols.nmea import NmeaParser
from recorder.sim.config import SimConfig
from recorder.sim.drive import KIND_INS, KIND_LIDAR, KIND_POSITION, SimulatedDrive
from recorder.writer import DriveWriter

TRUTH_RATE_HZ = 200.0
SOURCE = "simulation"


def drive_metadata(drive: SimulatedDrive) -> dict[str, dict[str, str]]:
    """Every metadata record of a simulated drive."""
    cfg = drive.config
    mount = cfg.body_T_lidar.as_matrix()
    sim = cfg.to_metadata()
    sim["tree_spacing_m"] = repr(cfg.spacing_m)
    return {
        lf.METADATA_RECORDING: {
            lf.KEY_SOURCE: SOURCE,
            lf.KEY_SITE: cfg.site,
            # the simulated start, not the wall clock: the same config gives the same file
            lf.KEY_CREATED_UTC: dt.datetime.fromtimestamp(
                cfg.start_utc_ns // 1_000_000_000, dt.UTC
            ).isoformat(),
        },
        lf.METADATA_LIDAR: {
            lf.KEY_MODEL: "VLP16",
            lf.KEY_FRAME_ID: LIDAR_FRAME,
            lf.KEY_RETURN_MODE: cfg.return_mode,
            lf.KEY_RPM: repr(cfg.rpm),
        },
        lf.METADATA_INS: {
            lf.KEY_PROTOCOL: cfg.ins_protocol,
            lf.KEY_ATTITUDE_CONVENTION: lf.ATTITUDE_CONVENTION,
        },
        lf.METADATA_MOUNT: {
            lf.KEY_BASE_LINK_T_VELODYNE: json.dumps(mount.tolist()),
            lf.KEY_NOZZLE_DISTANCES_M: json.dumps(list(cfg.distances_m)),
        },
        lf.METADATA_SIMULATION: sim,
        lf.METADATA_TRUTH: drive.truth.to_metadata(),
    }


def write_drive(config: SimConfig, path: str | os.PathLike[str], *, progress: bool = False) -> Path:
    """Simulate ``config`` and write it to ``path`` (MCAP); returns the path."""
    drive = SimulatedDrive(config)
    out = Path(path)
    t_truth_ns = drive.clocks.start_ns + np.arange(
        0, round(config.duration_s * 1e9) + 1, round(1e9 / TRUTH_RATE_HZ), dtype=np.int64
    )
    rot, pos = _truth_poses(drive, t_truth_ns)
    parser: FrameParser | NmeaParser = (
        FrameParser() if config.ins_protocol == "inertiallabs" else NmeaParser()
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(config.duration_s, 1), unit="s", desc=f"simulate {config.site}", leave=False)
    k_truth = 0
    last_shown = 0.0
    # chunks close by size only, never by wall time: the same config writes the same bytes on a busy host
    with DriveWriter(out, metadata=drive_metadata(drive), flush_interval_s=math.inf) as writer:
        for ev in drive.events():
            while k_truth < len(t_truth_ns) and t_truth_ns[k_truth] <= ev.host_time_ns:
                writer.write_truth_pose(int(t_truth_ns[k_truth]), rot[k_truth], pos[k_truth])
                k_truth += 1
            if ev.kind == KIND_LIDAR:
                writer.write_lidar_packet(ev.host_time_ns, ev.payload, ev.device_time_ns)
            elif ev.kind == KIND_POSITION:
                writer.write_position_packet(ev.host_time_ns, ev.payload, ev.device_time_ns)
            elif ev.kind == KIND_INS:
                writer.write_ins_raw(ev.host_time_ns, ev.payload, config.ins_protocol)
                for _frame, sol in parser.feed(ev.payload, reference_ns=ev.host_time_ns):
                    writer.write_ins_solution(ev.host_time_ns, sol)
            if bar is not None:
                t = (ev.host_time_ns - drive.clocks.start_ns) * 1e-9
                if t - last_shown >= 0.5:
                    bar.update(round(t - last_shown, 1))
                    last_shown = round(t, 1)
        while k_truth < len(t_truth_ns):
            writer.write_truth_pose(int(t_truth_ns[k_truth]), rot[k_truth], pos[k_truth])
            k_truth += 1
    if bar is not None:
        bar.close()
    return out


def _truth_poses(drive: SimulatedDrive, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t_rel = (t_ns - drive.clocks.start_ns) * 1e-9
    return drive.drive.poses_world(t_rel)
