"""The closed loop: a scenario's plant, controllers and solver backend wired together, and a run into a
run directory.
"""
