# Per-key traffic figures of one node, published inside laundry_msgs/msg/Health.
string key              # full Zenoh key
string direction        # "in" (subscribed input) or "out" (published output)
uint64 count            # messages published (out) or received (in) since node start
float64 rate_hz         # messages per second over the last reporting window
float64 latency_ms      # median now - header.stamp over the window (in only; NaN when unknown)
uint64 dropped          # messages dropped by the input queue policy (keep latest)
uint64 missed           # gaps in the publisher's sequence numbers (lost in transport)
uint64 decode_errors    # payloads that did not decode as the declared type
