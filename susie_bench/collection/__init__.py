"""Data collection: the scripted experts recorded in the formats of :mod:`susie_bench.data`.

- :mod:`susie_bench.collection.calvin`: CALVIN play data with language windows (``susie-bench collect --env calvin-X``).
- :mod:`susie_bench.collection.bridge`: bridge-like WidowX demonstrations and a hand's video clips
  (``--env bridge-like``, ``--env video``).
"""
