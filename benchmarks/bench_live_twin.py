"""A real drive on a loaded host: ``canopycorr simulate`` streams, ``canopycorr record`` captures.

Both cores are held by busy loops from the first packet on (as on a field laptop running a
viewer). The live file's replay is compared with the replay of the simulator's own file of the
same drive: same trees, reference times within 1 ms, attitude changes within 0.05 deg, mean
position changes within 5 mm; the simulator must stream the drive within its length + 1.5 s.

    python -m benchmarks live_twin            # 30 s of site2, seed 4 (the issue's drive)
    python -m benchmarks.bench_live_twin --duration 10
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.live_run import stream_into_recorder
from recorder.sim import SimConfig, write_drive
from replay.engine import ReplayConfig, run_replay
from replay.results import results_table
from replay.source import DriveSource

PORTS = {"lidar": 42368, "position": 48308, "ins": 48500}
LIMITS = {"t_ref": 1e-3, "d_roll_deg": 0.05, "d_pitch_deg": 0.05, "d_yaw_deg": 0.05}
LIMITS.update({c: 0.005 for c in ("mean_abs_dx_m", "mean_abs_dy_m", "mean_abs_dz_m")})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--site", default="site2")
    p.add_argument("--seed", type=int, default=4)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--busy", type=int, default=2, help="busy-loop processes while streaming")
    a = p.parse_args()
    config = SimConfig(site=a.site, duration_s=a.duration, seed=a.seed)
    with tempfile.TemporaryDirectory() as tmp:
        twin, live = Path(tmp) / "sim.mcap", Path(tmp) / "live.mcap"

        def simulate_file() -> None:  # while the simulator precomputes its own
            t0 = time.monotonic()
            write_drive(config, twin)
            print(f"simulator file: {a.duration:g} s of {a.site} written in {time.monotonic() - t0:.1f} s")

        run = stream_into_recorder(
            PORTS,
            ["--out", str(live), "--ins-protocol", "inertiallabs", "--quiet"],
            ["--site", a.site, "--duration", str(a.duration), "--seed", str(a.seed)],
            duration_s=a.duration,
            busy=a.busy,
            meanwhile=simulate_file,
        )
        rec_out, lines, out = run.rec_out, run.sim_err, run.sim_out
        print("recorder:", " | ".join(rec_out.strip().splitlines()[-4:]))
        print("".join(line for line in lines if "canopycorr simulate" in line).strip())
        print(out.strip())
        paced = re.search(r"in ([\d.]+) s \(drive ([\d.]+) s", out)
        wall, drive = (float(paced.group(1)), float(paced.group(2))) if paced else (float("nan"),) * 2
        cfg = ReplayConfig(models=("rigid",), workers=0, nominal_spacing_m=config.spacing_m)
        want = results_table(run_replay(DriveSource.open(twin), cfg).outcomes)
        got = results_table(run_replay(DriveSource.open(live), cfg).outcomes)
    same = got["tree_id"].to_list() == want["tree_id"].to_list()
    print(
        f"trees: simulator file {want['tree_id'].n_unique()} ({want.height} rows), "
        f"live {got['tree_id'].n_unique()} ({got.height} rows), same trees: {same}"
    )
    ok = same and wall <= drive + 1.5
    for col, limit in LIMITS.items():
        diff = (
            float(np.abs(got[col].to_numpy() - want[col].to_numpy()).max()) if same and got.height else np.nan
        )
        ok &= diff <= limit
        print(f"  max |live - simulator| {col:<14} {diff:.3g} (limit {limit:g})")
    print(
        f"streamed {drive:.1f} s of drive in {wall:.2f} s (limit {drive + 1.5:.1f} s): "
        f"{'PASS' if ok else 'FAIL'}"
    )


if __name__ == "__main__":
    main()
