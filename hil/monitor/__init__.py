"""The live view of a rig (``hil monitor``): what it shows (:mod:`hil.monitor.model`,
:mod:`hil.monitor.view`, both pure), where it comes from (:mod:`hil.monitor.feed`, Zenoh) and
who is alive (:mod:`hil.monitor.discovery`, liveliness tokens)."""
