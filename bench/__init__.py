"""Benchmarks (not product code): they print tables; `bench.fleet` is the fleet simulation."""
