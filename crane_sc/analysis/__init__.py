"""Offline studies built on the core: accuracy of the solvers (Fig. 2, 3), closed loop (Fig. 4-8), plots."""
