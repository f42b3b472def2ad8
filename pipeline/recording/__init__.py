"""MCAP recording, inspection, recovery and replay of a graph's Zenoh traffic (issue 3).

- ``writer``: the core that turns (key, type, CDR bytes, times, attachment) into MCAP files that
  others can read (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages), with crash-safe chunking,
  splitting, gap counting and a clean stop on a full disk;
- ``recorder``: the process that subscribes to ``<ns>/**`` and feeds the writer from a thread;
- ``fileinfo``: ``laundry info`` and the recovery of truncated files;
- ``replay``: publishes a recording on its keys with its original spacing, and
  ``compare`` checks a re-run against the recording;
- ``launch``: the launcher extras; ``cli``: the verbs; ``bench``: ``laundry bench record``.
"""
