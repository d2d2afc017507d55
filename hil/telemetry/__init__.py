"""Telemetry of the controller service: key expressions, the state sample and its layout, the
messages, the pump and its sinks (Zenoh's among them), the Zenoh session."""
