"""Benchmarks: each module has ``run() -> str`` returning a printed table (see `cell bench`)."""
