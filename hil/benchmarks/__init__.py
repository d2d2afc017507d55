"""Benchmarks that print numbers and keep them: ``hil bench controllers|fuzzy|simulate``."""
