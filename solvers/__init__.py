"""Numerical back-ends for small QPs, independent of `coord` (filled in by the solvers issue)."""
