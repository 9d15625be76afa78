"""What each UAV knows: own-state estimates (navigation), the leader's broadcast (datalink), the followers' buffers.

Absent [datalink] and [navigation] the runner bypasses this package and reads the true states, as it always has.
"""

from sim.info.layer import InfoLayer, build_info, random_keys

__all__ = ["InfoLayer", "build_info", "random_keys"]
