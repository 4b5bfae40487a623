"""The benchmarks: the paper reproduction, the comparison, ``evaluate``, videos, speed, throughput and gains."""
