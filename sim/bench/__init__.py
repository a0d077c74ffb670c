"""Benchmarks a lab runs on its own machine: decision latency of the planners."""
