"""The controller process: its fixed-rate loop over the drive bus, velocity estimation, timing."""
