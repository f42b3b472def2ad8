"""Live monitoring and recording review in Rerun (issue 4).

Use::

    laundry run GRAPH --rerun spawn              # native viewer (needs a display)
    laundry run GRAPH --rerun save runs/x.rrd    # headless: write an .rrd, open it later with `rerun x.rrd`
    laundry run GRAPH --rerun serve 9876         # gRPC server on 127.0.0.1:9876; `rerun --connect rerun+http://127.0.0.1:9876/proxy`
    laundry run GRAPH --rerun connect URL        # stream to a viewer / server already running
    laundry monitor [--run DIR | --connect ENDPOINT] [--rerun MODE [ARG]]   # attach from another terminal
    laundry view FILE.mcap [--save OUT.rrd]      # a recording, mapped exactly like the live view
    laundry bench monitor                        # sink throughput with and without the monitor

Settings go in the graph file's top-level ``rerun:`` mapping (``MonitorParams``): ``max_rate_hz``
(per key, default 30), ``depth_key_words`` (which float images are depths, default ``[depth]``),
``robot_urdf`` (draw the robot from joint states: a URDF path or ``panda``), ``world_frame``.

Modules:
- ``mapping``: the core: each message type logged as the archetype a user expects, entity paths
  mirroring the Zenoh keys, timelines ``stamp`` (``header.stamp``) and ``log_time``.
- ``blueprint``: the viewer layout derived from the graph, one column per stage in topological order.
- ``slots``: keep-latest slots per key (DROP semantics) with skip counts.
- ``monitor``: the monitor process (``python -m pipeline.monitor.monitor``), wiring the three below.
- ``datapath``: ``Monitor``, Zenoh -> slots -> one logging thread -> ``Mapper``; ``MonitorParams``.
- ``sinks``: the Rerun sink per mode (spawn, connect, serve, save) and the viewer / server child.
- ``governor``: giving way to a busy machine (per-key rate governor, thread priorities).
- ``launch``: ``laundry run --rerun MODE`` hook and ``default_mode``; ``cli``: ``laundry monitor``
  and ``laundry view``; ``view``: MCAP -> Rerun through the same mapping; ``bench``.
- ``robot``: joint states -> link frames over Pinocchio (the ``RobotLinks`` hook).
- ``rrd``: reading back which archetypes an .rrd holds (tests).
- ``fakes``: small operators publishing every type the monitor maps (tests, bench, demos).
"""
