"""Paper checks and studies built on runs: claims, sweeps and Monte Carlo, scenario generators and
scaling.
"""
