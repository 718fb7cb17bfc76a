"""The wire format: round trips, and a decoder that only ever raises DecodeError (hypothesis)."""

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.protocol import kinds_for_topic


def params():
    rng = np.random.default_rng(0)
    return {"layers.0.coeffs": rng.normal(size=(4, 32, 5)), "layers.1.coeffs": rng.normal(size=(32, 1, 5))}


VALID = [
    ("pmu/G3", "pmu", {"gen": "G3", "delta": 0.1, "omega": -0.2, "topo": 1}),
    ("pdc", "pdc", {"delta": np.arange(10.0), "omega": np.zeros(10), "valid": np.ones(10, np.uint8),
                     "age": np.zeros(10, np.int64), "topo": 0}),
    ("grid", "grid", {"version": 2, "tripped": np.array([[10, 11]], np.int64), "faults": np.zeros((0, 3)),
                      "delta_star": np.zeros(10)}),
    ("cmd/G4", "cmd", {"gen": "G4", "p_u": 1.5, "p_a": -0.5, "stale": 0}),
    ("act/G5", "act", {"gen": "G5", "p_u": 0.25, "source": "dpfl"}),
    ("fl/global", "fl_global", {"round": 3, "params": params(), "done": 0}),
    ("fl/update/G6", "fl_update", {"gen": "G6", "round": 3, "params": params(), "n_samples": 1000, "loss": 0.01}),
    ("fl/model", "fl_global", {"round": 20, "params": params(), "done": 1}),
    ("pmu/G7", "pmu_block", {"gen": "G7", "delta": np.linspace(0, 1, 250), "omega": np.zeros(250), "topo": 2}),
    ("pdc", "pdc_block", {"delta": np.ones((25, 10)), "omega": np.zeros((25, 10)), "topo": 1}),
    ("cmd/G8", "cmd_block", {"gen": "G8", "p_a": np.arange(5.0), "p_u": -np.arange(5.0)}),
    ("act/G9", "ack", {"gen": "G9", "n": 250}),
    ("telemetry/plant", "telemetry", {"role": "plant", "stats": {"step": 5, "t": 0.05, "state": "stepping"}}),
    ("launch/host/b", "launch", {"op": "start", "serial": 3, "role": "agent/G3", "phase": "train", "training_run": 1,
                                 "clock": "lockstep", "signal": 0, "scenario": "name: x\n"}),
    ("launched/host/b", "launched", {"serves": ["agent/G3", "agent/G4"], "served": 3,
                                     "children": {"agent/G3": {"serial": 3, "pid": 4242, "rc": None, "state": "S",
                                                               "frozen": False},
                                                  "agent/G4": {"serial": 2, "pid": 4240, "rc": -9, "state": "",
                                                               "frozen": False}}}),
]


@pytest.mark.parametrize("topic,kind,body", VALID, ids=[v[1] for v in VALID])
def test_round_trip(topic, kind, body):
    msg = wire.decode(wire.encode(kind, "x", 7, 3, 0.03, body), kinds_for_topic(topic))
    assert (msg.kind, msg.src, msg.seq, msg.step, msg.t) == (kind, "x", 7, 3, 0.03)
    for key, value in body.items():
        got = msg.body[key]
        if isinstance(value, dict) and key == "params":
            assert all(np.array_equal(got[k], v) for k, v in value.items())
        elif isinstance(value, np.ndarray):
            assert np.array_equal(got, value) and got.dtype == value.dtype
        else:
            assert got == value


def test_params_must_be_finite_float64_arrays():
    bad = {"w": np.array([1.0, np.nan])}
    with pytest.raises(wire.DecodeError) as e:
        wire.decode(wire.encode("fl_global", "aggregator", 1, None, None, {"round": 1, "params": bad, "done": 0}))
    assert e.value.reason == "not_finite"
    as_float32 = {"w": np.ones(3, np.float32)}
    with pytest.raises(wire.DecodeError) as e:
        wire.decode(wire.encode("fl_global", "aggregator", 1, None, None, {"round": 1, "params": as_float32, "done": 0}))
    assert e.value.reason == "bad_array"


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_random_bytes_raise_only_decode_errors(data):
    try:
        wire.decode(data)
    except wire.DecodeError:
        pass


def _mutations(draw, payload: bytes):
    raw = msgpack.unpackb(payload)
    key = draw(st.sampled_from(sorted(raw)))
    junk = draw(st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=5),
                          st.binary(max_size=5), st.lists(st.integers(-9, 9), max_size=3),
                          st.dictionaries(st.text(max_size=3), st.integers(-9, 9), max_size=3)))
    if key == "body" and isinstance(raw["body"], dict) and raw["body"] and draw(st.booleans()):
        inner = draw(st.sampled_from(sorted(raw["body"])))
        raw["body"][inner] = junk
    else:
        raw[key] = junk
    return msgpack.packb(raw, use_bin_type=True)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_valid_messages_raise_only_decode_errors(data):
    topic, kind, body = data.draw(st.sampled_from(VALID))
    payload = _mutations(data.draw, wire.encode(kind, "x", 1, 1, 0.0, body))
    try:
        msg = wire.decode(payload, kinds_for_topic(topic))
    except wire.DecodeError:
        return
    assert msg.kind == kind  # a mutation that still decodes is a valid message of that kind
