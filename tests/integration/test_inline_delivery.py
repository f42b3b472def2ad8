"""Inline delivery (pipeline.runtime.INLINE): messages on a ``block`` input handled on Zenoh's thread
when nothing else runs, handlers still one at a time, in order, none lost; a slow handler's input
goes back to the worker thread."""

import json

import pytest

from pipeline.testing import RunningGraph, wait_for


def graph(out, handler_ms, count):
    return f"""\
name: inline
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {{rate_hz: 200, count: {count}}}
    restart: never
  - id: sink
    operator: pipeline.examples:Exclusive
    inputs: {{x: src/value}}
    params: {{path: "{out}", handler_ms: {handler_ms}, count: {count}}}
    restart: never
"""


@pytest.mark.parametrize("handler_ms, inline_expected", [(0.0, True), (20.0, False)])
def test_block_input_in_order_exclusive_and_inline_only_while_fast(tmp_path, handler_ms, inline_expected):
    out = tmp_path / "sink.json"
    count = 300 if handler_ms == 0 else 60
    with RunningGraph(tmp_path, graph(out, handler_ms, count)) as run:
        wait_for(out.exists, 120, what="the sink's report")
        run.stop()
    r = json.loads(out.read_text())
    assert r["values"] == [float(i) for i in range(count)]     # every message, in order
    assert r["overlaps"] == 0                                   # never two handlers at once
    assert r["ticks"] > 0
    if inline_expected:
        assert r["off_main"] > count // 2, r["off_main"]
    else:
        # the first few may go inline until the moving average of the handler time passes 5 ms
        assert r["off_main"] < 15, r["off_main"]
