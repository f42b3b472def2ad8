# Load for `laundry chaos graphs/chaos-load.yaml --duration 600`: a 100 Hz counter chain and a
# 300 KB image stream at 30 Hz, all reliable, recorded by the chaos run.
name: chaos-load
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {rate_hz: 100}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {x: src/value}
  - id: sink
    operator: pipeline.examples:Sink
    inputs: {x: scale/y}
  - id: cam
    operator: pipeline.examples:BytesSource
    params: {size_bytes: 307200, rate_hz: 30}
