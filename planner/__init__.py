"""formflight planner: terrain maps, formation footprint clearance, sparse A* and path smoothing.

Pure numerics; never imports the simulator, JSBSim or pymavlink.
"""
