"""Simulator speed: a 60 s drive at 300 RPM, every byte of it, against packing alone.

``python -m benchmarks.bench_sim [--duration 60] [--site site3] [--rpm 300]``. Runs on one core.
Measured in the same run:

* the full simulation: terrain tuning, orchard, per-firing ray casting, packets, position
  packets, INS frames, merged in host order (``SimulatedDrive.events()``);
* baseline 1: filling and serialising the same number of 1206-byte packets with numpy and
  nothing else (the floor for any packet generator in Python);
* baseline 2: velodyne-decoder decoding the simulated packets (what a reader pays per packet);
* the streaming INS parsers on the simulated INS bytes (64-byte chunks) against a bare loop
  that only unpacks and checksums each OPVT frame / splits each NMEA sentence.

Printed: seconds, x real time (target >= 5x, i.e. <= 12 s for 60 s) and the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time

import numpy as np


def _pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_sim", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--site", default="site3")
    parser.add_argument("--rpm", type=float, default=300.0)
    args = parser.parse_args()
    _pin_one_core()

    import velodyne_decoder as vd

    from recorder.sim import SimConfig, SimulatedDrive
    from recorder.sim.lidar import PACKET_DTYPE

    config = SimConfig(site=args.site, duration_s=args.duration, rpm=args.rpm, seed=1)
    t0 = time.perf_counter()
    c0 = time.process_time()
    drive = SimulatedDrive(config)
    counts: dict[str, int] = {}
    lidar: list[bytes] = []
    last_print = t0
    for ev in drive.events():
        counts[ev.kind] = counts.get(ev.kind, 0) + 1
        if ev.kind == "lidar":
            lidar.append(ev.payload)
        now = time.perf_counter()
        if now - last_print > 1.0:
            last_print = now
            print(f"\r  simulating ... {len(lidar)} packets", end="", flush=True)
    t_sim = time.perf_counter() - t0
    cpu_sim = time.process_time() - c0
    print("\r" + " " * 40 + "\r", end="")
    n = len(lidar)

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    for p0 in range(0, n, 150):
        k = min(150, n - p0)
        pk = np.zeros(k, dtype=PACKET_DTYPE)
        pk["blocks"]["flag"] = 0xEEFF
        pk["blocks"]["azimuth"] = rng.integers(0, 36000, (k, 12))
        pk["blocks"]["channels"]["distance"] = rng.integers(0, 65535, (k, 12, 32))
        pk["blocks"]["channels"]["reflectivity"] = rng.integers(0, 255, (k, 12, 32))
        pk["timestamp"] = np.arange(p0, p0 + k)
        raw = pk.tobytes()
        _ = [raw[i * 1206 : (i + 1) * 1206] for i in range(k)]
    t_pack = time.perf_counter() - t0

    t0 = time.perf_counter()
    dec = vd.StreamDecoder(vd.Config(model=vd.Model.VLP16))
    points = 0
    for i, payload in enumerate(lidar):
        r = dec.decode(i * 1.327e-3, payload)
        if r is not None:
            points += len(r[1])
    t_dec = time.perf_counter() - t0

    ins = _parser_rates(args.duration)

    print(f"simulated drive: {args.duration:g} s on {args.site} at {args.rpm:g} RPM, one core")
    print(f"  events: {counts}  ({points} decoded points)")
    print(f"  simulation        {t_sim:7.2f} s   {args.duration / t_sim:6.1f} x real time  (target >= 5x)")
    print(f"  simulation (CPU)  {cpu_sim:7.2f} s   {args.duration / cpu_sim:6.1f} x real time")
    print(f"  baseline pack     {t_pack:7.2f} s   simulation / pack   = {t_sim / t_pack:6.1f}")
    print(f"  baseline decode   {t_dec:7.2f} s   simulation / decode = {t_sim / t_dec:6.1f}")
    for name, (rate, base) in ins.items():
        print(
            f"  {name:<12} parser {rate:9.0f} epochs/s   bare loop {base:9.0f}/s   ratio {base / rate:5.1f}"
        )


def _parser_rates(duration: float) -> dict[str, tuple[float, float]]:
    """Streaming INS parsers on the simulated bytes (fed in 64-byte chunks) vs bare unpacking."""
    import struct

    from recorder.protocols.inertiallabs import FrameParser
    from recorder.protocols.nmea import NmeaParser
    from recorder.sim import SimConfig, SimulatedDrive

    out = {}
    for protocol in ("inertiallabs", "nmea"):
        sd = SimulatedDrive(SimConfig(site="flat", duration_s=min(duration, 60.0), ins_protocol=protocol))
        data = b"".join(s.payload for s in sd.ins_samples) * 5
        n = len(sd.ins_samples) * 5
        parser = FrameParser() if protocol == "inertiallabs" else NmeaParser()
        t0 = time.perf_counter()
        got = 0
        for i in range(0, len(data), 64):
            got += sum(1 for _ in parser.feed(data[i : i + 64], reference_ns=sd.clocks.start_ns))
        rate = got / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        if protocol == "inertiallabs":
            unpack = struct.Struct("<2sBBH92sH").unpack_from
            view = memoryview(data)
            for k in range(n):  # what any reader must do: the checksum and one unpack per frame
                fields = unpack(data, k * 100)
                _ = sum(view[k * 100 + 2 : k * 100 + 98]) & 0xFFFF == fields[-1]
        else:
            for line in data.split(b"\r\n"):  # split each sentence into fields, no checksum
                line.split(b",")
            n = data.count(b"$PASHR")
        base = n / (time.perf_counter() - t0)
        out[protocol] = (rate, base)
    return out


if __name__ == "__main__":
    main()
