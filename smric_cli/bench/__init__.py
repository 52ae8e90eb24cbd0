"""Benchmarks of smric's simulation against the C reference workload (``smric bench``)."""
