"""Offline simulation of the closed loop (``hil simulate``), its batches and plots; what a run
is (start, time series, result) is :mod:`hil.run`, shared with the controller loop."""
