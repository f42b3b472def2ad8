# One input message a node has finished handling, published on <namespace>/_ack/<node id> when the
# node runs under a replay barrier (`laundry replay --graph --rate 0`), so that the replayer sends
# the next message only once every live consumer, and what they fed, has handled this one.
string node             # node id
string key              # input key of the handled message
uint64 epoch            # publisher epoch of the handled message (Zenoh attachment)
uint64 seq              # its sequence number
uint64 out_epoch        # this node's publisher epoch
string[] out_keys       # this node's output keys
uint64[] out_seqs       # the last sequence number put on each, once the handler returned
