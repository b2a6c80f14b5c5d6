"""Simulated orchard drive: real VLP-16 and INS-GNSS bytes on three clocks, plus the ground truth.

``SimulatedDrive(SimConfig(site="site3", duration_s=20, seed=1)).events()`` yields the datagrams a
VLP-16 (data and position packets) and an Inertial Labs INS (OPVT frames or NMEA) would send during
the drive, in host receive order; ``.truth`` answers where everything really was. ``write_drive``
records a drive through the recorder's MCAP writer with the truth in the same file.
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
