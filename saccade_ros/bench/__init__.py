"""Benchmark support shared by the scripts: results as data (results.py)."""
