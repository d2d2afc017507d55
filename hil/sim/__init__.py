"""Offline simulation of the closed loop (``hil simulate``), its metrics and plots."""
