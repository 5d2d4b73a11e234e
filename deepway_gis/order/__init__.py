"""Stage ``order``: refined waypoints, A/B groups, lanes by free corridor and the driving
order (``lanes``), with the compiled DBSCAN (``cluster``)."""
