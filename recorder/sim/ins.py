"""Simulated INS-GNSS: the true base_link pose sampled on GPS time, with noise, bias and RTK error.

Samples fall on whole multiples of the output period in GPS time (20 ms at 50 Hz). Attitude gets a
constant bias plus white noise; position a first-order Gauss-Markov RTK error per axis; velocity
white noise. Output: Inertial Labs OPVT frames (one per sample) or NMEA (``$GPRMC``, ``$PASHR``,
``$GPGGA`` per sample, in that order, so a parser completes the epoch on the ``$GPGGA``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from canopycorr.frames import matrix_to_attitude
from canopycorr.geodesy import LocalTangentPlane
from recorder.clock import utc_ns_to_gps_time
from recorder.protocols import nmea
from recorder.protocols.inertiallabs import ImuExtras, encode_opvt
from recorder.records import InsSolution
from recorder.sim.clocks import Clocks
from recorder.sim.config import SimConfig
from recorder.sim.vehicle import Drive

FloatArray = NDArray[np.float64]
STATUS_OK = 0
RTK_FIXED = 4
#: OPVT GNSS info (block 0x36) of a converged RTK fix: info 1 position type 5 (RTK narrow-int,
#: i.e. fixed), info 2 bits 0-1 = 0 (solution computed), as recorder.fieldstatus reads them.
SIM_GNSS_INFO1 = 0x05
SIM_GNSS_INFO2 = 0x1C
_G = 9.80665


@dataclass(frozen=True)
class InsSample:
    """One emitted INS sample: simulation time, the solution as sent, the extras, the bytes."""

    t_rel: float
    solution: InsSolution
    payload: bytes


def sample_times_ns(config: SimConfig) -> NDArray[np.int64]:
    """UTC ns of every INS sample of the drive (whole periods of GPS time)."""
    period = round(1e9 / config.ins_rate_hz)
    start = int(config.start_utc_ns)
    end = start + round(config.duration_s * 1e9)
    first = -(-start // period) * period
    return np.arange(first, end + 1, period, dtype=np.int64)


def _skew_inv(m: FloatArray) -> FloatArray:
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
    )


def simulate_ins(
    config: SimConfig, drive: Drive, clocks: Clocks, origin: LocalTangentPlane
) -> list[InsSample]:
    """Every INS sample of the drive, noise included, encoded in the configured protocol."""
    t_ns = sample_times_ns(config)
    t_rel = ((t_ns - clocks.start_ns) * 1e-9).astype(np.float64)
    rot, pos = drive.poses_world(t_rel)
    h = 0.005
    rot_a, pos_a = drive.poses_world(t_rel + h)
    rot_b, pos_b = drive.poses_world(t_rel - h)
    vel = (pos_a - pos_b) / (2 * h)
    acc = (pos_a - 2 * pos + pos_b) / (h * h)
    omega = _skew_inv(np.swapaxes(rot, -1, -2) @ (rot_a - rot_b)) / (2 * h)  # body rates rad/s
    specific = np.einsum("nji,nj->ni", rot, acc + np.array([0.0, 0.0, _G])) / _G  # body FLU, g
    roll, pitch, yaw = matrix_to_attitude(rot)

    n = len(t_ns)
    noise = config.noise
    rng = np.random.default_rng([config.seed, 51])
    bias = np.asarray(noise.attitude_bias_deg)
    roll = roll + bias[0] + rng.normal(0.0, noise.attitude_noise_deg, n)
    pitch = pitch + bias[1] + rng.normal(0.0, noise.attitude_noise_deg, n)
    yaw = np.mod(yaw + bias[2] + rng.normal(0.0, noise.heading_noise_deg, n), 360.0)
    a = np.exp(-(1.0 / config.ins_rate_hz) / noise.rtk_correlation_s)
    w = rng.normal(0.0, 1.0, (n, 3)) * noise.rtk_error_m * np.sqrt(1 - a * a) * [1.0, 1.0, 2.0]
    err = np.zeros((n, 3))
    e = rng.normal(0.0, noise.rtk_error_m, 3) * [1.0, 1.0, 2.0]
    for k in range(n):
        e = a * e + w[k]
        err[k] = e
    lat, lon, alt = origin.to_lla(pos + err)
    vel = vel + rng.normal(0.0, noise.velocity_noise_mps, (n, 3))

    out = []
    for k in range(n):
        week_ms = utc_ns_to_gps_time(int(t_ns[k]), config.clock.leap_seconds)[1]
        sol = InsSolution(
            device_time_ns=int(t_ns[k]),
            roll_deg=float(roll[k]),
            pitch_deg=float(pitch[k]),
            yaw_deg=float(yaw[k]),
            latitude_deg=float(lat[k]),
            longitude_deg=float(lon[k]),
            altitude_m=float(alt[k]),
            velocity_enu_mps=(float(vel[k, 0]), float(vel[k, 1]), float(vel[k, 2])),
            gps_ms_of_week=int(week_ms),
            status=STATUS_OK if config.ins_protocol == "inertiallabs" else RTK_FIXED,
        )
        if config.ins_protocol == "inertiallabs":
            # the INS reports FRD-style sensor axes: x forward, y right, z down
            gyro = np.rad2deg(omega[k]) * [1.0, -1.0, -1.0]
            accel = specific[k] * [1.0, -1.0, -1.0]
            extras = ImuExtras(
                gyro_dps=(float(gyro[0]), float(gyro[1]), float(gyro[2])),
                accel_g=(float(accel[0]), float(accel[1]), float(accel[2])),
                new_gps=1 if k % max(1, round(config.ins_rate_hz / 10)) == 0 else 0,
                # GNSS info 1 type 5 (RTK narrow-int: fixed), info 2 solution computed (bits 0-1 = 0)
                gnss_info1=SIM_GNSS_INFO1,
                gnss_info2=SIM_GNSS_INFO2,
            )
            payload = encode_opvt(sol, extras)
        else:
            speed = float(np.hypot(vel[k, 0], vel[k, 1]))
            course = float(np.rad2deg(np.arctan2(vel[k, 0], vel[k, 1])) % 360.0)
            payload = (
                nmea.encode_gprmc(sol.device_time_ns, sol.latitude_deg, sol.longitude_deg, speed, course)
                + nmea.encode_pashr(sol.device_time_ns, sol.yaw_deg, sol.roll_deg, sol.pitch_deg)
                + nmea.encode_gpgga(
                    sol.device_time_ns,
                    sol.latitude_deg,
                    sol.longitude_deg,
                    sol.altitude_m,
                    geoid_separation_m=config.geoid_separation_m,
                )
            )
        out.append(InsSample(float(t_rel[k]), sol, payload))
    return out
