"""Benchmarks behind ``agc bench``: each prints figures and, last, one JSON line."""
