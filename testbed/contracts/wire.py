"""Wire format: msgpack envelopes with a schema per message kind.

Envelope: ``{"v": 1, "kind": str, "src": str, "seq": int, "step": int|None, "t": float|None,
"body": map}``. numpy arrays travel as ``{"dtype": str, "shape": [int], "data": bytes}``
(never pickle). ``decode`` validates everything (version, kind, field types, array dtype and
shape, finiteness, size) and raises ``DecodeError`` with a short reason; it never raises
anything else. Arrays with one entry per generator (``GEN_DIM``) and generator names are
checked against the run's generators when the decoder is given them (``gens``); without,
every such dimension of a message must have the same length, and the role checks it
against its scenario.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import msgpack
import numpy as np

from fedgrid.plant.modes import SOURCE_CODE  # who computed an ESS set-point (the laws registry extends it)

VERSION = 1
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024  # the largest any message may be: a model set (the default ChebyKAN's update is ~30 kB)


class DecodeError(ValueError):
    """A payload that is not a valid message; ``reason`` is a short category for counters."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


class Message(NamedTuple):
    kind: str
    src: str
    seq: int
    step: int | None
    t: float | None
    body: dict


# --- field types ------------------------------------------------------------------------------

class FloatField:
    """A finite float."""

    def check(self, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise DecodeError("wrong_type", f"expected a number, got {type(v).__name__}")
        if not math.isfinite(v):
            raise DecodeError("not_finite", "non-finite number")
        return float(v)


class IntField:
    def __init__(self, lo: int = 0):
        self.lo = lo

    def check(self, v):
        if isinstance(v, bool) or not isinstance(v, int) or v < self.lo:
            raise DecodeError("wrong_type", f"expected an integer >= {self.lo}")
        return v


class StrField:
    def __init__(self, choices=None, max_len: int = 64):
        """``choices``: the allowed strings (a dict is kept as is, a live view: the control
        laws' sources, which a user's law extends when it is resolved)."""
        self.choices = None if choices is None else choices if isinstance(choices, dict) else frozenset(choices)
        self.max_len = max_len

    def check(self, v):
        if not isinstance(v, str) or len(v) > self.max_len:
            raise DecodeError("wrong_type", "expected a short string")
        if self.choices is not None and v not in self.choices:
            raise DecodeError("bad_value", f"{v!r} not one of {sorted(self.choices)}")
        return v


GEN_DIM = "gen"  # an array dimension with one entry per generator of the run (in the case's order)


class GenField(StrField):
    """A generator's name (one of the run's when the decoder knows them, see ``decode``)."""

    def __init__(self):
        super().__init__(max_len=32)


class ArrayField:
    """A numpy array of ``dtype`` whose shape matches ``shape``: per dimension a length, None
    (any length) or ``GEN_DIM`` (the run's generator count, checked by ``decode``)."""

    def __init__(self, dtype: str, shape: tuple[int | None, ...]):
        self.dtype = np.dtype(dtype)
        self.shape = shape

    def check(self, v):
        if not isinstance(v, dict) or set(v) != {"dtype", "shape", "data"}:
            raise DecodeError("wrong_type", "expected an array {dtype, shape, data}")
        if v["dtype"] != self.dtype.str and v["dtype"] != self.dtype.name:
            raise DecodeError("bad_array", f"dtype {v['dtype']!r}, expected {self.dtype.name}")
        shape = v["shape"]
        if (not isinstance(shape, list) or len(shape) != len(self.shape)
                or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in shape)
                or any(want is not None and want != GEN_DIM and s != want for s, want in zip(shape, self.shape))):
            raise DecodeError("bad_array", f"shape {shape!r}, expected {self.shape}")
        data = v["data"]
        if not isinstance(data, bytes) or len(data) != math.prod(shape) * self.dtype.itemsize:
            raise DecodeError("bad_array", "data length does not match the shape")
        arr = np.frombuffer(data, dtype=self.dtype).reshape(shape)
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise DecodeError("not_finite", "non-finite array element")
        return arr

    def gen_sizes(self, arr: np.ndarray) -> list[int]:
        """The lengths of ``arr``'s generator dimensions."""
        return [s for s, want in zip(arr.shape, self.shape) if want == GEN_DIM]


class ParamsField:
    """Model parameters: a map of names to float64 arrays of any shape (bounded in count and size)."""

    MAX_ENTRIES = 64
    MAX_ELEMENTS = 1_000_000

    def check(self, v):
        if not isinstance(v, dict) or not 0 < len(v) <= self.MAX_ENTRIES:
            raise DecodeError("wrong_type", "params must be a non-empty map of arrays")
        out = {}
        for name, arr in v.items():
            if not isinstance(name, str) or len(name) > 128:
                raise DecodeError("wrong_type", "parameter names must be short strings")
            if not isinstance(arr, dict) or not isinstance(arr.get("shape"), list):
                raise DecodeError("wrong_type", f"parameter {name!r} is not an array")
            if math.prod(s if isinstance(s, int) and not isinstance(s, bool) else -1 for s in arr["shape"]) > self.MAX_ELEMENTS:
                raise DecodeError("oversize", f"parameter {name!r}")
            out[name] = ArrayField("float64", tuple(None for _ in arr["shape"])).check(arr)
        return out


class ModelsField:
    """Per-client (or per-group) models: a non-empty list of ``params`` maps, at most
    ``MAX_MODELS`` of them (each bounded as ``ParamsField``; the whole message by the 4 MiB cap)."""

    MAX_MODELS = 256

    def check(self, v):
        if not isinstance(v, list) or not 0 < len(v) <= self.MAX_MODELS:
            raise DecodeError("wrong_type", "models must be a non-empty list of parameter maps")
        return [_PARAMS.check(m) for m in v]


class AssignField:
    """Which model each client runs: a map of generator names to indices into ``models``
    (the names checked against the run's generators and the indices against ``models`` by
    ``decode``)."""

    def check(self, v):
        if not isinstance(v, dict) or not 0 < len(v) <= ModelsField.MAX_MODELS:
            raise DecodeError("wrong_type", "assign must be a non-empty map of generators to model indices")
        for gen, j in v.items():
            GEN.check(gen)
            IntField().check(j)
        return v


class StatsField:
    """A small map of names to scalars (telemetry counters), at most ``MAX_ENTRIES``.

    The cap follows the largest telemetry a run makes, the plant's: per generator its
    snapshot (5: ``w:``, ``dev:``, ``pu:``, ``src:``, ``wan:``), the receive and malformed
    counters of its ``act/<gen>`` topic (2), and with link faults on every WAN link up to 5
    outcome counters on each of its two emulated links (``<gen>->center`` pmu,
    ``center-><gen>`` cmd): 17, plus ~20 of the plant and its node. That is 187 entries on IEEE
    39, 799 on NPCC (46 machines), 2193 at 128 machines (56 kB, within telemetry's 64 kB
    ``MAX_BYTES``). The former cap of 512 refused the plant's telemetry from 29 machines on
    with every WAN link faulty (NPCC's measured: 520 after 1 s), and telemetry is the
    heartbeat the watchdog judges hangs by."""

    MAX_ENTRIES = 2560

    def check(self, v):
        if not isinstance(v, dict) or len(v) > self.MAX_ENTRIES:
            raise DecodeError("wrong_type", "stats must be a small map")
        for key, val in v.items():
            if not isinstance(key, str) or not (val is None or isinstance(val, (int, float, str, bool))):
                raise DecodeError("wrong_type", "stats values must be scalars")
            if isinstance(val, float) and not math.isfinite(val):
                raise DecodeError("not_finite", f"stats[{key!r}]")
        return v


class NamesField:
    """A list of at most ``MAX`` short strings (role names)."""

    MAX = 512

    def check(self, v):
        if not isinstance(v, list) or len(v) > self.MAX:
            raise DecodeError("wrong_type", "expected a list of names")
        return [_NAME.check(x) for x in v]


class ChildrenField:
    """A launcher's processes, by role name: ``{role: {serial, pid, rc, state, frozen}}``
    (``serial``: the ``launch`` that started it; ``rc``: its exit code, negative the
    signal that ended it, None while it runs; ``state``: the kernel's state letter there, ""
    if gone; ``frozen``: a cgroup freezer holds it)."""

    KEYS = frozenset({"serial", "pid", "rc", "state", "frozen"})
    _RC, _STATE = IntField(-255), StrField(max_len=1)

    def check(self, v):
        if not isinstance(v, dict) or len(v) > NamesField.MAX:
            raise DecodeError("wrong_type", "children must be a map of roles")
        for role, child in v.items():
            _NAME.check(role)
            if not isinstance(child, dict) or child.keys() != self.KEYS:
                raise DecodeError("bad_body", f"child {str(role)[:32]!r}: keys {sorted(self.KEYS)}")
            _COUNT.check(child["serial"])
            _COUNT.check(child["pid"])
            if child["rc"] is not None:
                self._RC.check(child["rc"])
            self._STATE.check(child["state"])
            if not isinstance(child["frozen"], bool):
                raise DecodeError("wrong_type", "frozen must be a boolean")
        return v


def pack_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.name, "shape": list(a.shape), "data": a.tobytes()}


GEN = GenField()
_PARAMS = ParamsField()

SCHEMAS: dict[str, dict[str, Any]] = {
    # plant -> everyone: are you there? / everyone -> plant: here I am
    "sync": {},
    "ready": {"role": StrField()},
    # plant -> agent Gi: the PMU at Gi for step k (topo: the topology version)
    "pmu": {"gen": GEN, "delta": FloatField(), "omega": FloatField(), "topo": IntField()},
    # plant (phasor data concentrator) -> center: every PMU of step k, aligned; valid[i] = 0
    # where the PMU of generator i did not arrive, age[i] > 0 where it arrived that many
    # steps late (the entry is then the measurement of step k - age[i])
    "pdc": {"delta": ArrayField("float64", (GEN_DIM,)), "omega": ArrayField("float64", (GEN_DIM,)),
            "valid": ArrayField("uint8", (GEN_DIM,)), "age": ArrayField("int64", (GEN_DIM,)), "topo": IntField()},
    # plant -> center: the breaker state after a switching event, version-numbered, and the
    # set-point delta* in force (also the answer to ``get grid``, for a (re)started process)
    "grid": {"version": IntField(), "tripped": ArrayField("int64", (None, 2)),
             "faults": ArrayField("float64", (None, 3)), "delta_star": ArrayField("float64", (GEN_DIM,))},
    # center -> agent Gi (and the plant for G1): the CPFL set-point and the label P_a,i
    "cmd": {"gen": GEN, "p_u": FloatField(), "p_a": FloatField(), "stale": IntField()},
    # agent Gi -> plant: the ESS set-point for step k and who computed it
    "act": {"gen": GEN, "p_u": FloatField(), "source": StrField(SOURCE_CODE)},
    # block collection (the training run simulated offline, streamed in blocks of steps
    # step .. step + n - 1, one topology version per block): the plant's PMU blocks, the
    # center's labels for them, and each agent's acknowledgement that it recorded the block
    "pmu_block": {"gen": GEN, "delta": ArrayField("float64", (None,)), "omega": ArrayField("float64", (None,)),
                  "topo": IntField()},
    "pdc_block": {"delta": ArrayField("float64", (None, GEN_DIM)), "omega": ArrayField("float64", (None, GEN_DIM)),
                  "topo": IntField()},
    "cmd_block": {"gen": GEN, "p_a": ArrayField("float64", (None,)), "p_u": ArrayField("float64", (None,))},
    "ack": {"gen": GEN, "n": IntField(1)},
    # plant -> everyone: the run is over
    "end": {"reason": StrField(max_len=200)},
    # aggregator -> agents: the global model of a round (done: training is over); with a
    # per-client strategy also the distinct per-client models and which client runs which
    "fl_global": {"round": IntField(), "params": ParamsField(), "done": IntField(), "models": ModelsField(),
                  "assign": AssignField()},
    # agent Gi -> aggregator: its locally trained model for a round (and, under Ditto, its personal model)
    "fl_update": {"gen": GEN, "round": IntField(1), "params": ParamsField(), "n_samples": IntField(),
                  "loss": FloatField(), "personal": ParamsField()},
    # any process -> observers: counters and state, numbers only
    "telemetry": {"role": StrField(), "stats": StatsField()},
    # plant and orchestrator -> observers: an event of the run as it happens (events.jsonl's lines)
    "event": {"kind": StrField(max_len=40), "what": StrField(max_len=400)},
    # orchestrator -> a launcher on another host (testbed host): start ``role`` for a phase
    # (training run ``training_run``, the resolved scenario's YAML), or send it ``signal``
    "launch": {"op": StrField(("start", "signal")), "serial": IntField(1), "role": StrField(),
               "phase": StrField(("collect", "train", "execute")), "training_run": IntField(),
               "clock": StrField(("", "lockstep", "realtime")), "signal": IntField(),
               "scenario": StrField(max_len=512 * 1024)},
    # a launcher -> observers: the roles it serves, the last launch it carried out, its processes
    "launched": {"serves": NamesField(), "served": IntField(), "children": ChildrenField()},
}


# per kind: the largest payload (bytes, the whole envelope) a receiver decodes; larger is refused
# (``oversize``) before it is unpacked, by the largest cap among the kinds its topic may carry.
# A control message is a few scalars (an ``act`` is ~100 bytes): 1 kB, so that a sender with a
# valid credential cannot make a receiver unpack a 4 MiB map on a control topic. Frames with one
# entry per generator (pdc ~25 bytes per generator, grid's delta*): 64 kB, about 2000 machines.
# Blocks of collection (``BLOCK_STEPS`` = 250 steps x 2 x 8 bytes per generator): 1 MiB,
# about 250 machines. Telemetry (up to ``StatsField.MAX_ENTRIES`` scalars; the plant's, the
# largest, is ~20 kB on NPCC's 46 machines with every WAN link faulty): 64 kB. Models: the 4 MiB
# cap (a per-client model set of NPCC's 45 clients, ~27 kB each with the default ChebyKAN, is ~1.2 MB).
# A ``launch`` carries the resolved scenario (a few kB; at most 512 kB): 1 MiB; a launcher's
# ``launched`` report, ~100 bytes per process: 64 kB.
_SMALL, _FRAME, _BLOCK = 1024, 64 * 1024, 1024 * 1024
MAX_BYTES: dict[str, int] = {
    "sync": _SMALL, "ready": _SMALL, "pmu": _SMALL, "cmd": _SMALL, "act": _SMALL, "ack": _SMALL, "end": _SMALL,
    "event": _SMALL, "pdc": _FRAME, "grid": _FRAME, "telemetry": _FRAME,
    "pmu_block": _BLOCK, "pdc_block": _BLOCK, "cmd_block": _BLOCK,
    "fl_global": MAX_PAYLOAD_BYTES, "fl_update": MAX_PAYLOAD_BYTES,
    "launch": _BLOCK, "launched": _FRAME,
}
assert MAX_BYTES.keys() == SCHEMAS.keys()


def max_bytes(kinds: frozenset[str] | None) -> int:
    """The largest payload accepted on a topic that carries ``kinds`` (None: any kind)."""
    return MAX_PAYLOAD_BYTES if kinds is None else max((MAX_BYTES[k] for k in kinds), default=_SMALL)


# per kind: the fields a body may leave out (absent: the message is what it was before they
# existed), and the groups of them that come together or not at all
OPTIONAL: dict[str, frozenset[str]] = {"fl_global": frozenset({"models", "assign"}), "fl_update": frozenset({"personal"})}
TOGETHER: dict[str, frozenset[str]] = {"fl_global": frozenset({"models", "assign"})}

# per kind: the fields with generator dimensions, and the generator names
_GEN_ARRAYS = {kind: tuple((k, f) for k, f in schema.items() if isinstance(f, ArrayField) and GEN_DIM in f.shape)
               for kind, schema in SCHEMAS.items()}
_GEN_KEYS = {kind: tuple(k for k, f in schema.items() if isinstance(f, GenField)) for kind, schema in SCHEMAS.items()}
_ENVELOPE_KEYS = {"v", "kind", "src", "seq", "step", "t", "body"}
_SRC, _COUNT, _FLOAT = StrField(), IntField(), FloatField()
_NAME = StrField()


def _default(obj):
    if isinstance(obj, np.ndarray):
        return pack_array(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def encode(kind: str, src: str, seq: int, step: int | None, t: float | None, body: dict) -> bytes:
    """The envelope as msgpack; numpy arrays in ``body`` become ``{dtype, shape, data}``."""
    return _PACKER.pack({"v": VERSION, "kind": kind, "src": src, "seq": seq, "step": step, "t": t, "body": body})


_PACKER = msgpack.Packer(use_bin_type=True, default=_default)


def decode(payload: bytes, allowed_kinds: frozenset[str] | None = None, gens: tuple[str, ...] | None = None) -> Message:
    """Validate and decode one payload; raises DecodeError only. ``gens``: the run's
    generators (the length of every generator dimension, the names a ``gen`` field may
    hold); without them every generator dimension of the message must have one length."""
    if len(payload) > max_bytes(allowed_kinds):
        raise DecodeError("oversize", f"{len(payload)} bytes")
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # noqa: BLE001 (msgpack raises several types for garbage)
        raise DecodeError("not_msgpack", type(exc).__name__) from None
    if not isinstance(raw, dict):
        raise DecodeError("not_envelope", "payload is not a map")
    if raw.get("v") != VERSION:
        raise DecodeError("bad_version", repr(raw.get("v"))[:20])
    if raw.keys() != _ENVELOPE_KEYS:
        raise DecodeError("not_envelope", "wrong envelope keys")
    kind = raw["kind"]
    if not isinstance(kind, str) or kind not in SCHEMAS:
        raise DecodeError("unknown_kind", repr(kind)[:20])
    if allowed_kinds is not None and kind not in allowed_kinds:
        raise DecodeError("wrong_kind", f"{kind} not expected on this topic")
    if len(payload) > MAX_BYTES[kind]:
        raise DecodeError("oversize", f"{len(payload)} bytes for {kind} (at most {MAX_BYTES[kind]})")
    src = _SRC.check(raw["src"])
    seq = _COUNT.check(raw["seq"])
    step = None if raw["step"] is None else _COUNT.check(raw["step"])
    t = None if raw["t"] is None else _FLOAT.check(raw["t"])
    body = raw["body"]
    if not isinstance(body, dict):
        raise DecodeError("wrong_type", "body is not a map")
    schema = SCHEMAS[kind]
    optional = OPTIONAL.get(kind, frozenset())
    together = TOGETHER.get(kind, frozenset())
    if (not schema.keys() - optional <= body.keys() <= schema.keys()
            or (together & body.keys() and not together <= body.keys())):
        raise DecodeError("bad_body", f"{kind} body keys {sorted(map(str, body))[:8]}")
    out = {key: field.check(body[key]) for key, field in schema.items() if key in body}
    if "assign" in out:
        if any(j >= len(out["models"]) for j in out["assign"].values()):
            raise DecodeError("bad_value", "assign names a model index beyond models")
        if gens is not None and not out["assign"].keys() <= set(gens):
            raise DecodeError("bad_value", "assign names a client that is not a generator of the run")
    n = None if gens is None else len(gens)
    for key, f in _GEN_ARRAYS[kind]:
        for size in f.gen_sizes(out[key]):
            if n is None:
                n = size
            elif size != n:
                raise DecodeError("bad_array", f"{key}: {size} generators, expected {n}")
    if gens is not None:
        for key in _GEN_KEYS[kind]:
            if out[key] not in gens:
                raise DecodeError("bad_value", f"{out[key][:32]!r} is not a generator of the run")
    return Message(kind, src, seq, step, t, out)
