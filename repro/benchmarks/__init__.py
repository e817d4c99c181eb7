"""`repro bench` and `make bench`: timing, solver comparisons and profiles, measured side by side.
"""
