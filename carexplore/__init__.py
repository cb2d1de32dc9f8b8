"""carexplore: information-theoretic exploration with a simulated 1/10-scale car.

Reproduces and extends Zhang, Henderson, Sze, Karaman, "FSMI: Fast computation of Shannon
Mutual Information for information-theoretic mapping" (ICRA 2019).
"""

__version__ = "0.1.0"
