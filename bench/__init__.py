"""Benchmarks (not tests): each module writes its table into docs/."""
