"""The plant emulator: the arm models and their integrator, the emulated drives (hil-drive here; each
protocol's emulated side is found through ``drivers.registry``), the injected faults, and the emulator
service that serves them on a bus, as its own process or co-hosted with the controller."""
