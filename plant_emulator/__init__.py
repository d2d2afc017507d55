"""Arm models, integrator and (later) the emulated drives of the plant emulator process."""
