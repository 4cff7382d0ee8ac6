"""Pure geometry for fiberslice: splines, families, parts, slices, fields, medial axes.

Nothing here knows about printers or G-code. Units are mm and radians throughout.
"""
