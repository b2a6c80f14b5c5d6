"""Imports of recorded captures into drives: pcap/pcapng (+ INS CSV) and ROS 2 bags."""
