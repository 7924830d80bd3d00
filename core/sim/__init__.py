"""Section 6.1 and Eqn 9: the pymunk field (N fields tiled in one Space), start situations, the top view."""
