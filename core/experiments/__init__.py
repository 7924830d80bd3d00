"""Sections 5.3, 6 and 7: grid world, controllers, evaluation, Figs 6-9, Tables 1 and 2, delay, sim2real, gamma, sweeps."""
