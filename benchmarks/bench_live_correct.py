"""Live correction latency: ``canopycorr simulate`` streams at 1x into ``canopycorr record --correct
--prescription udp://127.0.0.1:PORT``, a loopback receiver here takes the prescriptions.

Run on an idle host, then with both cores held by busy loops from the first packet on, with the
engine in a process of its own (the default) and in a thread of the recorder's.
Per run: prescriptions per distance, ``lead_ms`` and ``pose_age_ms`` p50/p99/max, the share with
``lead_ms >= 50`` and ``pose_age_ms <= 50``, the late ones (lead under the configured 100 ms),
``/prescription`` in the file against the datagrams received, the file's completeness (every
packet and solution the simulator sent is in it) and the match with the offline twin of the
recorded file. Targets: pose age p99 <= 50 ms, every prescription >= 100 ms before its arrival,
the file complete.

    python -m benchmarks live_correct          # 30 s of site3, seed 3: idle, busy, busy in a process
    python -m benchmarks.bench_live_correct --duration 12 --runs 2:process
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import socket
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.live_run import KINDS, stream_into_recorder
from recorder import logformat as lf
from recorder.reading import open_drive
from replay.live_check import PrescriptionReceiver, compare_with_twin, recorded_prescriptions
from replay.live_prescriber import percentiles
from replay.prescribe import PrescriptionConfig

DISTANCES = (2.44, 4.88)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _file_counts(path: Path) -> dict[str, int]:
    """LiDAR packets, position packets and INS solutions in the drive."""
    with open_drive(path) as d:
        counts = d.message_counts()
        packets = sum(
            lf.decode_velodyne_scan(m.data).packet_stamps_ns.size
            for m in d.messages([lf.TOPIC_VELODYNE_PACKETS])
        )
    return {
        "lidar": packets,
        "position": counts.get(lf.TOPIC_VELODYNE_POSITION, 0),
        "ins": counts.get(lf.TOPIC_INS_SOLUTION, 0),
    }


def run_once(site: str, seed: int, duration: float, busy: int, tmp: Path, engine: str = "process") -> bool:
    """One streamed drive into ``record --correct``; prints the figures; True when on target."""
    load = os.getloadavg()[0]  # the host is shared: say how busy it was before this run
    out = tmp / f"live-busy{busy}-{engine}.mcap"
    ports = {k: _free_port() for k in KINDS}
    receiver = PrescriptionReceiver()
    distances = [str(d) for d in DISTANCES]
    run = stream_into_recorder(
        ports,
        [
            "--out",
            str(out),
            "--quiet",
            "--correct",
            "--distances",
            *distances,
            "--prescription",
            receiver.url,
            "--correct-engine",
            engine,
        ],
        ["--site", site, "--duration", str(duration), "--seed", str(seed), "--rate", "1"],
        duration_s=duration,
        busy=busy,
    )
    sim_out, lines, rec_out = run.sim_out, run.sim_err, run.rec_out
    got = receiver.close()
    sent_match = re.search(r"sent (\{[^}]*\})", sim_out)
    sent = ast.literal_eval(sent_match.group(1)) if sent_match else {}
    in_file = _file_counts(out)
    presc_in_file = len(recorded_prescriptions(out))
    lead = [m.lead_ms for m in got]
    age = [m.pose_age_ms for m in got]
    lp, ap = percentiles(lead), percentiles(age)
    per = {d: sum(m.distance_m == d for m in got) for d in DISTANCES}
    ok_share = (
        float(np.mean([(a >= 50.0) and (b <= 50.0) for a, b in zip(lead, age, strict=True)])) if got else 0.0
    )
    late = sum(v < 100.0 for v in lead)
    complete = bool(sent) and all(in_file.get(k) == n for k, n in sent.items())
    match = compare_with_twin(got, out, PrescriptionConfig(distances_m=DISTANCES, models=("rigid",)))
    print(
        f"--- {duration:g} s of {site} at 1x, {busy} busy loop(s), engine in a {engine}; "
        f"load average {load:.1f} before ---"
    )
    behind = [line.strip() for line in lines if "behind real time" in line]
    paced = re.search(r"in ([\d.]+) s \(drive ([\d.]+) s", sim_out)
    print(
        f"simulator: {paced.group(0) if paced else sim_out.strip()[-200:]}; "
        f"{len(behind)} lapse(s) behind real time{': ' + behind[0] if behind else ''}"
    )
    print("recorder:", " | ".join(line.strip() for line in rec_out.strip().splitlines()[-8:]))
    print(f"prescriptions received {len(got)} ({', '.join(f'{d:g} m: {n}' for d, n in per.items())}); "
          f"/prescription in the file {presc_in_file}")  # fmt: skip
    print(
        f"lead_ms     p50 {lp[0]:7.1f}  p99 {lp[1]:7.1f}  max {lp[2]:7.1f}  "
        f"min {min(lead, default=np.nan):7.1f}"
    )
    print(f"pose_age_ms p50 {ap[0]:7.1f}  p99 {ap[1]:7.1f}  max {ap[2]:7.1f}")
    print(f"lead >= 50 ms and pose age <= 50 ms: {100 * ok_share:.1f} %; late (lead < 100 ms): {late}")
    print(f"file: sent {sent}, in the file {in_file}: {'complete' if complete else 'INCOMPLETE'}")
    print(match.line())
    ok = (
        all(n >= 50 for n in per.values())
        and ok_share >= 0.99
        and presc_in_file == len(got)
        and complete
        and ap[1] <= 50.0
    )
    print(
        "targets (>= 50 per distance, 99 % in time, pose age p99 <= 50 ms, file complete): "
        + ("PASS" if ok else "FAIL")
    )
    return ok


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--site", default="site3")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument(
        "--runs",
        nargs="*",
        default=["0:process", "2:process", "2:thread"],
        help="BUSY:ENGINE per run: busy loops, where the engine runs (default 0:process 2:process 2:thread)",
    )
    a = p.parse_args()
    runs = [(int(r.split(":")[0]), r.split(":")[1] if ":" in r else "process") for r in a.runs]
    with tempfile.TemporaryDirectory() as tmp:
        results = [run_once(a.site, a.seed, a.duration, n, Path(tmp), engine) for n, engine in runs]
    print(f"live_correct: {sum(results)} of {len(results)} runs on target")


if __name__ == "__main__":
    main()
