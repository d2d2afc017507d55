"""Telemetry of the controller service: key expressions, payload layouts, the Zenoh session."""
