"""Stage ``order``: lanes and their driving order. ``corridors``: lanes as the mask's free
corridors between neighbouring rows, detections matched to their ends, the route (the
default); ``lanes``: the paper's refinement, A/B groups and A-B-B-A order, with the compiled
DBSCAN (``cluster``); ``order_detections`` runs the one ``Config.ordering`` names."""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..types import Detections, OrderedWaypoints

ORDERINGS = ("corridors", "clusters")


def order_detections(mask: np.ndarray, detections: Detections, config: Config,
                     spacing_px: float | None = None, corridors=None) -> tuple[OrderedWaypoints, object]:
    """The ordering ``config.ordering`` names (the one call every planner uses): "corridors"
    (``order.corridors.order_corridors``: lanes from the mask's free corridors, detections
    matched to their ends) or "clusters" (``order.lanes.order_field``: the paper's Hough angle,
    DBSCAN and A/B groups). Returns the waypoints in driving order and the lanes' ``LaneMap``.
    corridors: the mask's ``corridors.prepare_corridors``, started already, or None: found
    here."""
    if config.ordering == "corridors":
        from .corridors import order_corridors

        return order_corridors(mask, detections, config, spacing_px=spacing_px, prepared=corridors)
    from .lanes import order_field

    return order_field(mask, detections, config, spacing_px)
