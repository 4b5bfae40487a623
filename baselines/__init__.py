"""Benchmark, RL training, reports and the command line (may use SB3 and torch)."""
