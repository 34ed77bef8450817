"""px4_bridge: the MAVLink offboard bridge to PX4 (pymavlink) and a PX4-like vehicle simulator.

Empty so far: the bridge arrives with its own issue.
"""
