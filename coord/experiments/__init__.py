"""Experiments: files and their resolution into keyed episodes, running them, sweeps, executors
and the result store."""
