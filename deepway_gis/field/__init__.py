"""Stage ``field``: the raster a user brings (GeoTIFF or anything GDAL opens) and its parts.

``raster``: ``open_field`` -> ``FieldInfo`` (size, CRS, affine, ground resolution, nodata),
``read_mask`` (windowed, max-rule decimated reads), ``check_occupancy``. ``parcels``: a window
and polygon of a raster planned as one field (``FieldPart``), parcel files in any CRS.
"""
