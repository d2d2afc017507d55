"""Fault injection and the fault-scenario suite (issue [safety]).

- :mod:`hil_common.fault_spec`: one textual form of a fault (``--fault KIND:key=value,…`` or a
  ``[[fault]]`` table of a scenario file), shared by the emulator and the bus proxy.
- :mod:`hil.faults.proxy`: a bus-level fault proxy between two CAN channels; its fault kinds
  are in :mod:`hil.faults.bus_faults`.
- :mod:`hil.faults.scenarios`, :mod:`hil.faults.runner`: the scenarios ``hil faults run`` runs.
"""
