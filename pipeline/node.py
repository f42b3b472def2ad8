"""The operator API (``from pipeline.node import Operator, Input, Output, Param``): declare inputs, outputs and params; handle inputs; publish; timers; a stop hook.

An operator is a class::

    class Scale(Operator):
        \"\"\"Multiplies a float stream.\"\"\"
        inputs = {"x": Input("std_msgs/msg/Float64", queue=4, policy="block")}
        outputs = {"y": Output("std_msgs/msg/Float64")}
        params = {"gain": Param(float, 2.0, "factor applied to x")}

        def on_input(self, name, msg, meta):
            self.publish("y", msgs.make("std_msgs/msg/Float64", data=msg.data * self.params.gain))

The framework (``pipeline.runtime``) runs each operator in its own process, decodes inputs from
Zenoh, calls ``on_input`` one message at a time (handlers and timers never run concurrently; a
fast handler of a ``block`` input may run on Zenoh's receiving thread, see ``pipeline.runtime.INLINE``), and encodes
what ``publish`` is given. ``setup`` runs once before inputs arrive, ``stop`` once at shutdown.
Inputs that belong together (depth with its camera_info) are declared with ``Input.pair_with``:
the runtime hands them over together (``pipeline.pairing``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable

POLICIES = ("latest", "block")


@dataclass(frozen=True)
class Input:
    """An input port. ``policy``: ``latest`` keeps the newest ``queue`` messages and counts what it
    drops (sensor streams: a slow node sees fresh data); ``block`` holds the publisher back when the
    queue is full, so nothing is lost (commands, recordings).

    ``pair_with`` names inputs that belong with this one (depth with its camera_info): each message
    of this input is handed to ``on_input`` with theirs in ``meta.paired``, by ``pair_by``
    ``latest`` (their newest) or ``stamp`` (the one of the same ``header.stamp``, within
    ``pair_slop_s``), and waits for them when they have not arrived yet (``pipeline.pairing``).

    ``optional``: the node does its work without this input too (a source that also listens, such
    as a simulated world following the arm). A node whose inputs are all optional is a source:
    ``laundry replay --graph`` lets a recording of its outputs stand in for it."""

    type: str
    queue: int = 1
    policy: str = "latest"
    doc: str = ""
    pair_with: tuple[str, ...] = ()
    pair_by: str = "latest"
    pair_slop_s: float = 0.0
    optional: bool = False

    def __post_init__(self):
        from .pairing import PAIR_BY

        if self.policy not in POLICIES:
            raise ValueError(f"Input policy must be one of {POLICIES}, not {self.policy!r}")
        if self.queue < 1:
            raise ValueError("Input queue must be at least 1")
        if isinstance(self.pair_with, str):
            object.__setattr__(self, "pair_with", (self.pair_with,))
        if self.pair_by not in PAIR_BY:
            raise ValueError(f"Input pair_by must be one of {PAIR_BY}, not {self.pair_by!r}")


@dataclass(frozen=True)
class Output:
    """An output port, published on ``<namespace>/<node id>/<name>`` unless ``key`` names another
    key under the namespace (for shared keys such as ``tf``). ``reliable`` streams use Zenoh's
    blocking congestion control (never dropped); others may be dropped under load."""

    type: str
    doc: str = ""
    key: str | None = None
    reliable: bool = True


@dataclass(frozen=True)
class Param:
    """A typed parameter with a default; ``unit`` is documentation (metres, seconds, ...)."""

    type: type
    default: Any
    doc: str = ""
    unit: str = ""
    choices: tuple | None = None

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to this param's type, or raise ``TypeError``/``ValueError``."""
        t = self.type
        if t is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if t is bool and not isinstance(value, bool):
            raise TypeError(f"expected bool, got {type(value).__name__} {value!r}")
        if t in (int, float) and isinstance(value, bool):
            raise TypeError(f"expected {t.__name__}, got bool {value!r}")
        if t is list and isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, t):
            raise TypeError(f"expected {t.__name__}, got {type(value).__name__} {value!r}")
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"must be one of {list(self.choices)}, got {value!r}")
        return value


@dataclass
class Meta:
    """What arrived with a message besides its body."""

    key: str
    seq: int | None          # publisher's sequence number (from the Zenoh attachment)
    stamp_ns: int | None     # header.stamp of the message, when it has one
    recv_ns: int             # wall-clock receive time
    publisher: int | None = None  # publisher epoch id (changes when the publisher restarts)
    paired: dict[str, Any] | None = None  # the partner messages of a paired input (Input.pair_with)


class Operator:
    """Base class of every operator. Subclasses set ``inputs``, ``outputs`` and ``params``."""

    inputs: dict[str, Input] = {}
    outputs: dict[str, Output] = {}
    params: dict[str, Param] = {}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        from .pairing import check_declaration

        check_declaration(cls.inputs, cls.__name__)

    # Filled in by the runtime before setup():
    node_id: str
    log: logging.Logger

    def __init__(self, node_id: str, params: dict[str, Any], runtime: Any = None):
        self.node_id = node_id
        self.log = logging.getLogger(node_id)
        spec = type(self).params
        values = {name: p.default for name, p in spec.items()}
        values.update(params)
        # Attribute access on the instance shadows the class-level spec dict on purpose.
        self.params = SimpleNamespace(**values)  # type: ignore[assignment]
        self._runtime = runtime

    # --- hooks ---------------------------------------------------------------------------------
    def setup(self) -> None:
        """Called once, before any input is delivered."""

    def on_input(self, name: str, msg: Any, meta: Meta) -> None:
        """Called for each message on input ``name``, never while another handler or timer runs."""

    def stop(self) -> None:
        """Called once at shutdown."""

    # --- actions -------------------------------------------------------------------------------
    def publish(self, output: str, msg: Any) -> None:
        """Encode ``msg`` as the output's declared type and publish it."""
        self._runtime.publish(output, msg)

    def add_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` every ``period_s`` seconds from the worker thread (never during a handler)."""
        self._runtime.add_timer(period_s, callback)

    def set_status(self, code: str, detail: str = "") -> None:
        """Report what the operator is doing (``ok``, or a reason such as ``no_bin``); shown in health."""
        self._runtime.set_status(code, detail)

    def request_stop(self) -> None:
        """Ask the runtime to stop this node cleanly (e.g. a source that has run out of data)."""
        self._runtime.request_stop()


@dataclass
class OperatorSpec:
    """What an operator class declares, as the graph validator sees it."""

    cls: type
    inputs: dict[str, Input] = field(default_factory=dict)
    outputs: dict[str, Output] = field(default_factory=dict)
    params: dict[str, Param] = field(default_factory=dict)

    @classmethod
    def of(cls, op_cls: type) -> "OperatorSpec":
        return cls(op_cls, dict(op_cls.inputs), dict(op_cls.outputs), dict(op_cls.params))


def load_operator(path: str) -> type:
    """Import ``module:Class`` and check it is an Operator subclass."""
    import importlib

    if ":" not in path:
        raise ValueError(f"operator {path!r} is not of the form module:Class")
    mod_name, _, cls_name = path.partition(":")
    module = importlib.import_module(mod_name)
    try:
        op = getattr(module, cls_name)
    except AttributeError:
        raise ValueError(f"module {mod_name!r} has no {cls_name!r}") from None
    if not (isinstance(op, type) and issubclass(op, Operator)):
        raise ValueError(f"{path!r} is not an Operator subclass")
    return op
