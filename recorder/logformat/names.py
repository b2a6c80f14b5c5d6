"""Names of the drive log format: topics, schema names, encodings, protocols, metadata keys.

The one home of these constants; everything that writes or reads a drive names things from here
(also re-exported by :mod:`recorder.logformat`).
"""

from __future__ import annotations

LOG_FORMAT_VERSION = "1.3"
"""Version of this format; bumped on any change to topics, message definitions or metadata keys."""

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"

# --- topics ---------------------------------------------------------------------------------------
TOPIC_VELODYNE_PACKETS = "/velodyne_packets"
TOPIC_VELODYNE_POSITION = "/velodyne_position"
TOPIC_INS_RAW = "/ins/raw"
TOPIC_INS_SOLUTION = "/ins/solution"
TOPIC_INS_IMU = "/ins/imu"
TOPIC_INS_FIX = "/ins/fix"
TOPIC_RECORDER_STATS = "/recorder/stats"
TOPIC_RECORDER_STATUS = "/recorder/status"
TOPIC_RECORDER_MALFORMED = "/recorder/malformed"
TOPIC_TRUTH_POSE = "/truth/pose"
TOPIC_PRESCRIPTION = "/prescription"

# --- schema names ---------------------------------------------------------------------------------
SCHEMA_VELODYNE_SCAN = "velodyne_msgs/msg/VelodyneScan"
SCHEMA_VELODYNE_PACKET = "velodyne_msgs/msg/VelodynePacket"
SCHEMA_IMU = "sensor_msgs/msg/Imu"
SCHEMA_NAVSATFIX = "sensor_msgs/msg/NavSatFix"
SCHEMA_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
SCHEMA_RAW_PACKET = "canopycorr_msgs/msg/RawPacket"
SCHEMA_INS_SOLUTION = "canopycorr_msgs/msg/InsSolution"
SCHEMA_RECORDER_STATS = "canopycorr_msgs/msg/RecorderStats"
SCHEMA_RECORDER_STATUS = "canopycorr_msgs/msg/RecorderStatus"
SCHEMA_PRESCRIPTION = "canopycorr_msgs/msg/Prescription"

# --- raw stream / protocol names (RawPacket.protocol) ------------------------------------------------
PROTOCOL_VLP16_POSITION = "vlp16_position"
PROTOCOL_VLP16_DATA = "vlp16_data"
PROTOCOL_INERTIALLABS = "inertiallabs"
PROTOCOL_NMEA = "nmea"
INS_PROTOCOLS = (PROTOCOL_INERTIALLABS, PROTOCOL_NMEA)

# --- field status (RecorderStatus.fix) ------------------------------------------------------------
FIX_RTK_FIXED = "rtk_fixed"
FIX_RTK_FLOAT = "rtk_float"
FIX_DGPS = "dgps"
FIX_SINGLE = "single"
FIX_NONE = "none"
FIX_OTHER = "other"
FIX_UNKNOWN = "unknown"
FIX_STATES = (FIX_RTK_FIXED, FIX_RTK_FLOAT, FIX_DGPS, FIX_SINGLE, FIX_NONE, FIX_OTHER, FIX_UNKNOWN)
"""GNSS fix states of ``/recorder/status``, best first; ``unknown`` when the protocol does not say."""

# --- metadata record names and keys ---------------------------------------------------------------
METADATA_RECORDING = "canopycorr.recording"
"""Keys: log_format_version, software_version, source, site, created_utc, config (JSON)."""
METADATA_LIDAR = "canopycorr.lidar"
"""Keys: model, frame_id, return_mode, model_source, product_id (imports), rpm (when known)."""
METADATA_INS = "canopycorr.ins"
"""Keys: protocol, frame_id, attitude_convention."""
METADATA_MOUNT = "canopycorr.mount"
"""Keys: base_link_T_velodyne (JSON 4x4 row-major), nozzle_distances_m (JSON list)."""
METADATA_SIMULATION = "canopycorr.simulation"
METADATA_TRUTH = "canopycorr.truth"
METADATA_PRESCRIPTION = "canopycorr.prescription"
"""Written by ``record --correct`` (since 1.3): keys ``settings`` (JSON: model, distances, slice,
sections, rate table, lead, engine, target)."""
KEY_SETTINGS = "settings"
METADATA_CLOSE = "canopycorr.close"
"""Written by ``DriveWriter.close``: counts per topic, clock offsets, write errors (JSON values)."""
METADATA_REPAIR = "canopycorr.repair"
"""Written by ``recorder.reading.repair_drive``: the source file and where its read stopped."""

KEY_LOG_FORMAT_VERSION = "log_format_version"
KEY_SOFTWARE_VERSION = "software_version"
KEY_SOURCE = "source"
KEY_SITE = "site"
KEY_CREATED_UTC = "created_utc"
KEY_CONFIG = "config"
KEY_MODEL = "model"
KEY_FRAME_ID = "frame_id"
KEY_RETURN_MODE = "return_mode"
KEY_RPM = "rpm"
KEY_PROTOCOL = "protocol"
KEY_ATTITUDE_CONVENTION = "attitude_convention"
KEY_BASE_LINK_T_VELODYNE = "base_link_T_velodyne"
KEY_NOZZLE_DISTANCES_M = "nozzle_distances_m"
KEY_MESSAGE_COUNTS = "message_counts"
KEY_CLOCK_OFFSETS = "clock_offsets"
KEY_WRITE_ERRORS = "write_errors"
KEY_LAST_ERROR = "last_error"
KEY_MODEL_SOURCE = "model_source"
KEY_PRODUCT_ID = "product_id"
KEY_REPAIR_SOURCE = "source"
KEY_REPAIR_STOPPED = "stopped"

ATTITUDE_CONVENTION = (
    "yaw deg clockwise from true north 0..360, pitch deg positive nose up, roll deg positive right "
    "side down; R_world_body = Rz(90-yaw) Ry(-pitch) Rx(roll), world ENU, body FLU"
)

TOPIC_SCHEMAS: dict[str, str] = {
    TOPIC_VELODYNE_PACKETS: SCHEMA_VELODYNE_SCAN,
    TOPIC_VELODYNE_POSITION: SCHEMA_RAW_PACKET,
    TOPIC_INS_RAW: SCHEMA_RAW_PACKET,
    TOPIC_INS_SOLUTION: SCHEMA_INS_SOLUTION,
    TOPIC_INS_IMU: SCHEMA_IMU,
    TOPIC_INS_FIX: SCHEMA_NAVSATFIX,
    TOPIC_RECORDER_STATS: SCHEMA_RECORDER_STATS,
    TOPIC_RECORDER_STATUS: SCHEMA_RECORDER_STATUS,
    TOPIC_RECORDER_MALFORMED: SCHEMA_RAW_PACKET,
    TOPIC_TRUTH_POSE: SCHEMA_POSE_STAMPED,
    TOPIC_PRESCRIPTION: SCHEMA_PRESCRIPTION,
}
"""The schema each topic of the format carries."""
