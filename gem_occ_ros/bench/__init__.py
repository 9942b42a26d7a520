"""Benchmark commands of ``gem-occ bench`` (one module per command)."""
