"""Sweeps, the result store, statistics, reports, figures, benchmarks and profiles."""
