"""Thin libsumo layer: scenario generation and a supervised worker pool (imports no JAX)."""
