"""formflight guidance: formation controllers (PPFC, DSFC), leader tracking, saturation, autopilot layer.

Pure numerics over numpy arrays; never imports the simulator, JSBSim or pymavlink.
"""
