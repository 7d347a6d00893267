"""Benchmarks: `make bench` runs them all and prints figures; timings are never assertions."""
