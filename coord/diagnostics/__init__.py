"""Timings and solver diagnostics: the controller bench, block costs, QP and NLP profiles."""
