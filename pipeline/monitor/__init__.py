"""Live monitoring and recording review in Rerun (issue 4).

- ``mapping``: the core: each message type logged as the archetype a user expects, entity paths
  mirroring the Zenoh keys, timelines ``stamp`` (``header.stamp``) and ``log_time``.
- ``blueprint``: the viewer layout derived from the graph, one column per stage in topological order.
- ``slots``: keep-latest slots per key (DROP semantics) with skip counts.
- ``monitor``: the monitor process (Zenoh -> slots -> one logging thread -> Rerun sink).
- ``launch``: ``laundry run --rerun MODE`` hook; ``cli``: ``laundry monitor`` and ``laundry view``.
- ``view``: MCAP -> Rerun through the same mapping; ``bench``: throughput with and without monitor.
- ``fakes``: small operators publishing every type the monitor maps (tests, bench, demos).
"""
