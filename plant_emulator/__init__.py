"""The plant-emulator process: it hosts each joint's emulated drive (the protocol's emulated side,
from :mod:`drivers`) on the arm it integrates (models in :mod:`hil_common.models`), and injects
the emulator's faults."""
