"""Constants the ``laundry`` parser needs, kept free of heavy imports (every verb builds the parser)."""

COMPRESSION_NAMES = ("none", "lz4", "zstd")
# Chosen by measurement (`laundry bench record`, README of this package): lz4 keeps up with a
# 30 Hz 640x480 depth stream with headroom and shrinks sensor-like depth to a third; zstd is ~3x
# slower on such frames and cannot keep up on a shared core.
DEFAULT_COMPRESSION = "lz4"
