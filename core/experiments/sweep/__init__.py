"""Many seeds: the registry of experiments, the task grid, the CSV store, statistics, plots, and the engines."""
