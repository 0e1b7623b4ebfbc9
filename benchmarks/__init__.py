"""Benchmarks: print figures and write results/benchmarks.json; never asserted in tests."""
