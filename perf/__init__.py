"""Measurement helpers that the benchmark entry points share."""
