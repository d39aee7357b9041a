"""Floors and peers of tools/bench_suite.py."""
