"""The wire codec past its header: random bodies behind a valid header of every message type.

tests/msgs/test_wire.py feeds random whole payloads (which stop at the magic) and corrupted valid messages;
here every example gets past magic, version, type and length, so the body readers themselves are fuzzed.
"""

from hypothesis import given, settings
from hypothesis import strategies as st

from msgs import wire
from msgs.errors import DecodeError


@settings(max_examples=2000, deadline=None)
@given(st.sampled_from(sorted(wire.TYPE_IDS.items(), key=lambda kv: kv[1])), st.binary(max_size=600))
def test_random_body_behind_a_valid_header_raises_only_decode_error(kind_and_id, body):
    kind, type_id = kind_and_id
    payload = wire.HEADER.pack(wire.MAGIC, wire.VERSION, type_id, len(body)) + body
    try:
        message = wire.decode(payload, expect=kind)
    except DecodeError:
        return
    # Whatever decodes is a well-formed message of that type that encodes back to the same bytes.
    assert type(message) is kind
    assert wire.encode(message) == payload


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 255), st.integers(0, 2**32 - 1), st.binary(max_size=64))
def test_an_unknown_type_or_a_wrong_length_field_is_always_rejected(type_id, length, body):
    payload = wire.HEADER.pack(wire.MAGIC, wire.VERSION, type_id, length) + body
    try:
        wire.decode(payload)
    except DecodeError:
        return
    assert type_id in wire.TYPE_IDS.values() and length == len(body)
