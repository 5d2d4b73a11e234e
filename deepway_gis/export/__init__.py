"""Stage ``export``: what users open and load. ``formats``: the registry of output formats and
the file-name sanitiser; ``vector``: GeoJSON, KML, Shapefile, GeoPackage; ``mission``: MAVLink
WPL, QGroundControl .plan, Nav2; ``styles``: QGIS styles; ``preview``: PNG previews."""
