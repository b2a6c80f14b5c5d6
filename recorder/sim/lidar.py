"""Simulated Velodyne VLP-16: firing timing, rays from the true pose, 1206-byte data packets.

Timing follows docs/sensors.md: a laser fires every 2.304 us, a sequence of 16 firings takes
55.296 us, a single-return packet holds 12 blocks of 2 sequences (1327.104 us), a dual-return
packet 6 block pairs of the same sequences (663.552 us; even block last return, odd block
strongest, or second strongest when both are the same target). Each firing sequence uses the
vehicle's true pose at its own time, each laser adds its 2.304 us of travel, and each firing its
own azimuth from the spinning motor, so motion within a rotation is real.

One approximation, kept on purpose: the 16 firings of a sequence share the sequence's body
rotation (each still gets its own origin, moved by the velocity over its 2.304 us steps, and its
own azimuth). The last firing is 34.6 us after the first; at the steepest preset's largest body
rate (about 8.5 deg/s on site3) that moves a point at 10 m by 0.05 mm, far below the 2 mm range
step, and saves a rotation per firing.

The sensor geometry is velodyne-decoder's: ``x = r cos(el) cos(az)``, ``y = -r cos(el) sin(az)``,
``z = r sin(el)`` plus the per-laser focal offset ``41.91 mm * tan(-el)`` on z, so a decoded point
lies where the simulated ray hit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from recorder.protocols.vlp16 import DATA_SIZE as DATA_PACKET_SIZE
from recorder.protocols.vlp16 import PRODUCT_ID_VLP16, RETURN_MODE_BYTE
from recorder.sim.clocks import Clocks
from recorder.sim.config import SimConfig
from recorder.sim.raycast import REFLECTIVITY, cast_components
from recorder.sim.vehicle import Drive
from recorder.sim.world import Orchard

FloatArray = NDArray[np.float64]
LASER_ELEVATION_DEG = np.array(
    [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15], dtype=np.float64
)
FIRING_S = 2.304e-6
SEQUENCE_S = 55.296e-6
SEQUENCES_SINGLE = 24
SEQUENCES_DUAL = 12
FOCAL_OFFSET_M = 0.04191
DISTANCE_UNIT_M = 0.002
BLOCK_FLAG = 0xEEFF  # ff ee read as a little-endian uint16

_CHANNEL = np.dtype([("distance", "<u2"), ("reflectivity", "u1")])
_BLOCK = np.dtype([("flag", "<u2"), ("azimuth", "<u2"), ("channels", _CHANNEL, (32,))])
PACKET_DTYPE = np.dtype([("blocks", _BLOCK, (12,)), ("timestamp", "<u4"), ("mode", "u1"), ("product", "u1")])
assert PACKET_DTYPE.itemsize == DATA_PACKET_SIZE

_EL = np.deg2rad(LASER_ELEVATION_DEG)
_COS_EL, _SIN_EL = np.cos(_EL), np.sin(_EL)
_ORIGIN_Z = FOCAL_OFFSET_M * np.tan(-_EL)


def packet_period_s(return_mode: str) -> float:
    """Time between data packets: 24 sequences single return, 12 dual."""
    return (SEQUENCES_DUAL if return_mode == "dual" else SEQUENCES_SINGLE) * SEQUENCE_S


class Vlp16:
    """Generates the data packets of a drive in order, batch by batch."""

    def __init__(self, config: SimConfig, drive: Drive, orchard: Orchard, clocks: Clocks) -> None:
        self.config = config
        self.drive = drive
        self.orchard = orchard
        self.clocks = clocks
        self.period_s = packet_period_s(config.return_mode)
        self.sequences = SEQUENCES_DUAL if config.return_mode == "dual" else SEQUENCES_SINGLE
        self.omega_deg_s = config.rpm * 6.0
        rng = np.random.default_rng([config.seed, 41])
        self.t_first = float(rng.uniform(0.0, self.period_s))
        self.n_packets = int(np.floor((config.duration_s - self.t_first) / self.period_s)) + 1
        mount = config.body_T_lidar
        self.r_bl, self.t_bl = mount.rotation, mount.translation
        step = np.deg2rad(self.omega_deg_s * FIRING_S * np.arange(16))
        self._cos_step, self._sin_step = np.cos(step), np.sin(step)

    def packet_times(self, p0: int, p1: int) -> FloatArray:
        """Simulation times of the first firing of packets p0..p1-1."""
        return self.t_first + self.period_s * np.arange(p0, p1, dtype=np.float64)

    def azimuth_deg(self, t_rel: FloatArray) -> FloatArray:
        """True azimuth of the spinning head at ``t_rel``, [0, 360)."""
        return np.mod(
            self.config.azimuth0_deg + self.omega_deg_s * np.asarray(t_rel, dtype=np.float64), 360.0
        )

    def ray_components(
        self, p0: int, p1: int
    ) -> tuple[
        tuple[FloatArray, FloatArray, FloatArray],
        tuple[FloatArray, FloatArray, FloatArray],
        FloatArray,
        FloatArray,
    ]:
        """Row-frame origins and directions of every firing of packets p0..p1-1, as contiguous
        (x, y, z) arrays of P*K*16 firings (packet, sequence, laser order).

        Also returns the firing times (P,K,16) and the azimuth of each sequence's first firing in
        degrees (P,K).
        """
        tp = self.packet_times(p0, p1)
        k = self.sequences
        t_seq = tp[:, None] + SEQUENCE_S * np.arange(k)
        t_fire = t_seq[..., None] + FIRING_S * np.arange(16)
        az = self.azimuth_deg(t_seq)
        az_r = np.deg2rad(az).reshape(-1, 1)
        flat_t = t_seq.reshape(-1)
        r_rb, p_b = self.drive.poses_row(flat_t)
        r_rl = r_rb @ self.r_bl
        p_l = p_b + r_rb @ self.t_bl
        if len(flat_t) > 1:
            vel = np.gradient(p_l, flat_t, axis=0)
        else:
            _, p_b2 = self.drive.poses_row(flat_t + 1e-4)
            vel = (p_b2 + r_rb @ self.t_bl - p_l) / 1e-4
        # direction in the sensor frame (cos el cos az, -cos el sin az, sin el), rotated per
        # sequence; each laser's azimuth is the sequence's plus its 2.304 us of spin. Computed
        # laser-major (16, sequences), where numpy's inner loops run long, then laid out
        # sequence-major.
        c0, s0 = np.cos(az_r).reshape(1, -1), np.sin(az_r).reshape(1, -1)
        cos_step, sin_step = self._cos_step[:, None], self._sin_step[:, None]
        cos_el, sin_el, origin_z = _COS_EL[:, None], _SIN_EL[:, None], _ORIGIN_Z[:, None]
        ca = (c0 * cos_step - s0 * sin_step) * cos_el
        sa = (s0 * cos_step + c0 * sin_step) * cos_el
        dt = (FIRING_S * np.arange(16))[:, None]
        dirs, origins = [], []
        for axis in range(3):
            r0, r1, r2 = (np.ascontiguousarray(r_rl[:, axis, c]).reshape(1, -1) for c in range(3))
            p_a = np.ascontiguousarray(p_l[:, axis]).reshape(1, -1)
            v_a = np.ascontiguousarray(vel[:, axis]).reshape(1, -1)
            dirs.append((ca * r0 - sa * r1 + sin_el * r2).T.reshape(-1))
            origins.append((p_a + r2 * origin_z + v_a * dt).T.reshape(-1))
        return (origins[0], origins[1], origins[2]), (dirs[0], dirs[1], dirs[2]), t_fire, az

    def rays(self, p0: int, p1: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`ray_components` as (P,K,16,3) origin and direction arrays."""
        o3, d3, t_fire, az = self.ray_components(p0, p1)
        shape = (*t_fire.shape, 3)
        return np.stack(o3, -1).reshape(shape), np.stack(d3, -1).reshape(shape), t_fire, az

    def packets(self, p0: int, p1: int) -> tuple[FloatArray, NDArray[np.void]]:
        """(packet times, structured packet array of dtype :data:`PACKET_DTYPE`) for p0..p1-1."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, 42, p0])
        o3, d3, t_fire, az = self.ray_components(p0, p1)
        n_p = t_fire.shape[0]
        hits = cast_components(self.orchard, o3, d3, rng, cfg.max_range_m, group=16)
        noise = cfg.noise
        refl_table = np.zeros(8)
        for mat, value in REFLECTIVITY.items():
            refl_table[mat] = value
        t1, t2 = hits.t1.copy(), hits.t2.copy()
        r1 = refl_table[hits.m1] * hits.e1
        r2 = refl_table[hits.m2] * hits.e2
        has1, has2_i = np.nonzero(np.isfinite(t1))[0], np.nonzero(np.isfinite(t2))[0]
        if noise.range_noise_m > 0:
            t1[has1] += rng.normal(0.0, noise.range_noise_m, len(has1))
            t2[has2_i] += rng.normal(0.0, noise.range_noise_m, len(has2_i))
        if noise.reflectivity_noise > 0:
            r1[has1] += rng.normal(0.0, noise.reflectivity_noise, len(has1))
            r2[has2_i] += rng.normal(0.0, noise.reflectivity_noise, len(has2_i))
        has2 = np.isfinite(t2)
        drop = rng.random(t1.shape) < noise.dropout_rate

        def last() -> tuple[FloatArray, FloatArray]:
            return np.where(has2, t2, t1), np.where(has2, r2, r1)

        def strongest() -> tuple[FloatArray, FloatArray]:
            second = has2 & (r2 > r1)
            return np.where(second, t2, t1), np.where(second, r2, r1)

        def quantise(t: FloatArray, r: FloatArray) -> tuple[NDArray[np.uint16], NDArray[np.uint8]]:
            ok = np.isfinite(t) & (t >= cfg.min_range_m) & (t <= cfg.max_range_m) & ~drop
            raw = np.where(ok, np.round(np.where(ok, t, 0.0) / DISTANCE_UNIT_M), 0).astype(np.uint16)
            refl = np.where(ok, np.clip(np.round(r), 1, 255), 0).astype(np.uint8)
            return raw, refl

        pk = np.zeros(n_p, dtype=PACKET_DTYPE)
        blocks = pk["blocks"]
        blocks["flag"] = BLOCK_FLAG
        if cfg.return_mode == "dual":
            # odd block: the strongest return, or the second strongest when the strongest is the
            # last (already in the even block). With two returns that is the first one either
            # way; with one return both blocks hold it.
            dl, rl = quantise(*last())
            do, ro = quantise(t1, r1)
            dist = np.stack([dl.reshape(n_p, 6, 32), do.reshape(n_p, 6, 32)], 2).reshape(n_p, 12, 32)
            refl = np.stack([rl.reshape(n_p, 6, 32), ro.reshape(n_p, 6, 32)], 2).reshape(n_p, 12, 32)
            block_az = np.repeat(az[:, 0::2], 2, axis=1)
        else:
            dd, rr = quantise(*(last() if cfg.return_mode == "last" else strongest()))
            dist, refl = dd.reshape(n_p, 12, 32), rr.reshape(n_p, 12, 32)
            block_az = az[:, 0::2]
        blocks["azimuth"] = np.round(block_az * 100.0).astype(np.int64) % 36000
        blocks["channels"]["distance"] = dist
        blocks["channels"]["reflectivity"] = refl
        tp = self.packet_times(p0, p1)
        pk["timestamp"] = self.clocks.toh_us(tp).astype(np.uint32)
        pk["mode"] = RETURN_MODE_BYTE[cfg.return_mode]
        pk["product"] = PRODUCT_ID_VLP16
        return tp, pk
