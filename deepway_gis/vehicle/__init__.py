"""The vehicle that drives a mission (issue 17): its size and turning radius (``robot``),
polyline simplification to a lateral tolerance (``simplify``) and headland turns that
respect the turning radius (``turns``)."""
