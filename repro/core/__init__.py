"""The numerical core: the scenario declarations, the paper's model, graphs and Theorem 3.1, the QP and the RTI
controller, plants, faults and metrics. Numbers in, numbers out: no file I/O, no plotting, no QP-solver imports.
"""
