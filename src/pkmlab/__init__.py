"""pkmlab: model, simulate and control parallel robots at very high accelerations.

Reference: A. Chemori, G. Sartori Natal, F. Pierrot, "Control of Parallel Robots:
Towards Very High Accelerations", SSD 2013. Equation numbers in docstrings are the paper's.
"""

__version__ = "0.1.0"
