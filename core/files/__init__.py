"""Files: atomic writes, Q-table files and checkpoint files. A leaf: it imports only the
state and action sets (core.spaces) from the rest of core."""
