# The default graph: what `laundry run` and `make demo` launch.
# Nodes are added here as their operators land (camera, segmentation, wrinkles, hems, registration,
# grasp selection, controller, driver), so `laundry run` always runs the most complete graph that exists.
name: laundry
namespace: laundry
nodes:
  - id: counter
    operator: pipeline.examples:Counter
    params: {rate_hz: 10}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {x: counter/value}
