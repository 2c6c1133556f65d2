"""Synthetic captures for tests and benchmarks (hand-held pairs, registration scenes)."""
