"""Stage ``plan``: the collision-free path through the ordered waypoints (``astar``: numba A*
on the rows grown by the clearance, lanes driven on their centre line)."""
