"""Replaying recorded flights: motion-capture logs aligned to a scenario and measured like a run.
"""
