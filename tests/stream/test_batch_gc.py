"""The batch decoder pauses the cyclic collector only for its own work, errors included."""

from __future__ import annotations

import gc

import pytest

from arfsec.errors import StreamError
from arfsec.stream import decode_stream, decode_track, encode_stream
from tests.stream.helpers import CONFIG, blend, joint


def test_collector_state_is_restored() -> None:
    data = encode_stream([CONFIG, *(blend(t) for t in range(50)), joint(60)])
    assert gc.isenabled()
    track = decode_track(data)
    assert gc.isenabled()
    assert track.to_units() == decode_stream(data).units
    assert gc.isenabled()
    with pytest.raises(StreamError):
        decode_track(data[:-3])
    assert gc.isenabled()
    gc.disable()
    try:
        decode_track(data).to_units()
        assert not gc.isenabled()  # a caller's choice to keep it off is kept
    finally:
        gc.enable()
