"""Stage ``rows``: the rows' geometry, measured once per field and passed down.

``direction``: the one structure tensor, the global (Hough) and local row direction.
``spacing``: the row spacing estimator. ``geometry``: sampling a mask along points and chords.
``scale``: ``--row-spacing``, the scale rule, the resample factor and ``FieldScale`` (metres per
net px, through which every option in metres becomes px). ``blocks``: separate blocks of rows.
"""
