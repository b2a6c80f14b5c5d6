"""ROS 2 message definitions (concatenated ``ros2msg`` text) of every schema the format writes.

Written into each MCAP schema record, so rosbags, Foxglove and ROS 2 tools read a drive unaided.
"""

from __future__ import annotations

from recorder.logformat.names import (
    SCHEMA_IMU,
    SCHEMA_INS_SOLUTION,
    SCHEMA_NAVSATFIX,
    SCHEMA_POSE_STAMPED,
    SCHEMA_PRESCRIPTION,
    SCHEMA_RAW_PACKET,
    SCHEMA_RECORDER_STATS,
    SCHEMA_RECORDER_STATUS,
    SCHEMA_VELODYNE_PACKET,
    SCHEMA_VELODYNE_SCAN,
)

# --- message definitions (ROS 2 concatenated msgdef) ----------------------------------------------
_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_QUATERNION = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
_VPACKET_BODY = "builtin_interfaces/Time stamp\nuint8[1206] data\n"

MSGDEF_VELODYNE_PACKET = _VPACKET_BODY + _SEP + _TIME
MSGDEF_VELODYNE_SCAN = (
    "std_msgs/Header header\nVelodynePacket[] packets\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: velodyne_msgs/VelodynePacket\n"
    + _VPACKET_BODY
)
MSGDEF_IMU = (
    "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + _QUATERNION
    + _SEP
    + _VECTOR3
)
MSGDEF_NAVSATFIX = (
    "uint8 COVARIANCE_TYPE_UNKNOWN=0\nuint8 COVARIANCE_TYPE_APPROXIMATED=1\n"
    "uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\nuint8 COVARIANCE_TYPE_KNOWN=3\n"
    "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\n"
    "float64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: sensor_msgs/NavSatStatus\n"
    "int8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\nint8 STATUS_GBAS_FIX=2\n"
    "uint16 SERVICE_GPS=1\nuint16 SERVICE_GLONASS=2\nuint16 SERVICE_COMPASS=4\nuint16 SERVICE_GALILEO=8\n"
    "int8 status\nuint16 service\n"
)
MSGDEF_POSE_STAMPED = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    + _SEP
    + _POINT
    + _SEP
    + _QUATERNION
)
MSGDEF_RAW_PACKET = (
    "std_msgs/Header header\nbuiltin_interfaces/Time receive_stamp\nstring protocol\nuint8[] data\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
)
MSGDEF_INS_SOLUTION = (
    "std_msgs/Header header\nint64 device_time_ns\nint64 gps_ms_of_week\nfloat64 roll_deg\n"
    "float64 pitch_deg\nfloat64 yaw_deg\nfloat64 latitude_deg\nfloat64 longitude_deg\nfloat64 altitude_m\n"
    "float64[3] velocity_enu_mps\nint32 status\nfloat64 roll_std_deg\nfloat64 pitch_std_deg\n"
    "float64 yaw_std_deg\nfloat64[3] position_std_m\n" + _SEP + _HEADER + _SEP + _TIME
)
MSGDEF_RECORDER_STATS = (
    "std_msgs/Header header\nfloat64 uptime_s\nuint64 bytes_written\nuint64 rotations_written\n"
    "uint64 write_errors\nStreamStats[] streams\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: canopycorr_msgs/StreamStats\n"
    "string name\nuint64 received\nuint64 written\nuint64 malformed\nuint64 dropped\nuint64 disconnects\n"
    "float64 rate_hz\n"
    "bool offset_valid\nfloat64 clock_offset_s\nfloat64 clock_offset_jitter_s\n"
)

MSGDEF_RECORDER_STATUS = (
    "std_msgs/Header header\nstring fix\nint32 position_type\nint32 satellites\nint32 ins_status\n"
    "int32 pps_status\nfloat64 speed_mps\nint64 disk_free_bytes\nfloat64 disk_minutes_left\n"
    "string[] warnings\n" + _SEP + _HEADER + _SEP + _TIME
)

MSGDEF_PRESCRIPTION = (
    "std_msgs/Header header\nfloat64 row_start_m\nfloat64 row_end_m\nfloat64 distance_m\nstring model\n"
    "int64 slice_index\nint64 t_arrive_ns\nint64 sent_ns\nfloat64 lead_ms\nfloat64 pose_age_ms\n"
    "float64[] z_min_m\nfloat64[] z_max_m\nfloat64[] rate_pct\nfloat64[] density_pts_m2\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
)

MSGDEFS: dict[str, str] = {
    SCHEMA_VELODYNE_SCAN: MSGDEF_VELODYNE_SCAN,
    SCHEMA_VELODYNE_PACKET: MSGDEF_VELODYNE_PACKET,
    SCHEMA_IMU: MSGDEF_IMU,
    SCHEMA_NAVSATFIX: MSGDEF_NAVSATFIX,
    SCHEMA_POSE_STAMPED: MSGDEF_POSE_STAMPED,
    SCHEMA_RAW_PACKET: MSGDEF_RAW_PACKET,
    SCHEMA_INS_SOLUTION: MSGDEF_INS_SOLUTION,
    SCHEMA_RECORDER_STATS: MSGDEF_RECORDER_STATS,
    SCHEMA_RECORDER_STATUS: MSGDEF_RECORDER_STATUS,
    SCHEMA_PRESCRIPTION: MSGDEF_PRESCRIPTION,
}
