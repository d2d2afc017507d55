"""Benchmarks that print numbers: ``hil bench controllers``."""
