"""Benchmarks: each prints its figures beside their anchors."""
