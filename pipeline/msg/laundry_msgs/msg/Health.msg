# Health of one node, published by the framework once a second on <namespace>/_health/<node id>.
builtin_interfaces/Time stamp
string node             # node id
string host             # graph host the node runs on (empty when the graph has no hosts)
string status           # operator status code: "ok", "starting", or an operator-defined code ("no_bin", ...)
string detail           # human-readable detail of the status
uint32 pid
uint32 restarts         # restarts so far (filled in by the launcher's view)
KeyStats[] keys
