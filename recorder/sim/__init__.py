"""Simulated orchard drive: real VLP-16 and INS-GNSS bytes on three clocks, plus the ground truth.

``SimulatedDrive(SimConfig(site="site3", duration_s=20, seed=1)).events()`` yields the datagrams a
VLP-16 (data and position packets) and an Inertial Labs INS (OPVT frames or NMEA) would send during
the drive, in host receive order; ``.truth`` answers where everything really was. ``write_drive``
records a drive through the recorder's MCAP writer with the truth in the same file.

The pieces, one module each:

* :mod:`~recorder.sim.config` - :class:`SimConfig` (frozen, JSON round trip into MCAP metadata).
* :mod:`~recorder.sim.terrain` - the height field in the row frame and the site presets.
* :mod:`~recorder.sim.vehicle` - the four-wheeled rigid body on the terrain, its speed profile,
  and the tuning that makes the presets meet the study's attitude table.
* :mod:`~recorder.sim.world` - trees (trunk + leaf clusters with gaps), trellis poles and wires,
  grass, the neighbouring row; leaf voxels built in tiles along the row.
* :mod:`~recorder.sim.raycast` - vectorised ray casting (ground by Newton steps, cylinders,
  wires, Woodcock tracking through the leaves, partial leaf returns).
* :mod:`~recorder.sim.lidar` - VLP-16 timing and packet bytes; :mod:`~recorder.sim.ins` - INS
  samples and their OPVT / NMEA bytes; :mod:`~recorder.sim.clocks` - the clocks.
* :mod:`~recorder.sim.truth` - :class:`GroundTruth`; :mod:`~recorder.sim.drive` - the event
  stream; :mod:`~recorder.sim.record` - MCAP; :mod:`~recorder.sim.stream` - UDP / pty playback;
  :mod:`~recorder.sim.cli` - ``canopycorr simulate``.

Same config and seed, same bytes: every random draw comes from a generator seeded by
(seed, purpose, index).
"""

from recorder.sim.config import ClockConfig, NoiseConfig, SimConfig, SimConfigError
from recorder.sim.drive import SensorEvent, SimulatedDrive
from recorder.sim.record import write_drive
from recorder.sim.truth import GroundTruth, TrueTree, TruthError

__all__ = [
    "ClockConfig",
    "GroundTruth",
    "NoiseConfig",
    "SensorEvent",
    "SimConfig",
    "SimConfigError",
    "SimulatedDrive",
    "TrueTree",
    "TruthError",
    "write_drive",
]
