"""MSP parser: its whole-frame fast path (feed, next_frame) against feed_byte, the framing's one definition."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from learner.onboard.msp import MSP_PORT_INBUF_SIZE, MspFrame, MspParser, MspVersion, encode

PARSERS = {
    "fc": lambda: MspParser(),
    "client": lambda: MspParser(directions=">!", max_payload=0xFFFF, jumbo=True),
    "small": lambda: MspParser(directions="<>!", max_payload=8, jumbo=False),
}


@st.composite
def frame_bytes(draw) -> bytes:
    version = draw(st.sampled_from(list(MspVersion)))
    direction = draw(st.sampled_from("<>!"))
    payload = draw(st.binary(max_size=draw(st.sampled_from([16, MSP_PORT_INBUF_SIZE + 8, 300]))))
    if version == MspVersion.V1:
        frame = MspFrame(draw(st.integers(0, 254)), payload, direction, version)
    else:
        frame = MspFrame(draw(st.integers(0, 0xFFFF)), payload, direction, version, draw(st.integers(0, 255)))
    raw = bytearray(encode(frame))
    if draw(st.booleans()):  # corrupt a byte, or cut the frame short
        i = draw(st.integers(0, len(raw) - 1))
        if draw(st.booleans()):
            raw[i] ^= draw(st.integers(1, 255))
        else:
            del raw[i:]
    return bytes(raw)


segments = st.one_of(
    frame_bytes(),
    st.binary(max_size=40),
    st.sampled_from([b"$", b"$M", b"$M<", b"$M>", b"$X", b"$$M<", b"$M<\xff", b"$M<\x06\xff"]),
)
streams = st.lists(segments, max_size=12).map(b"".join)


def byte_by_byte(parser: MspParser, data: bytes) -> list[MspFrame]:
    return [f for f in map(parser.feed_byte, data) if f is not None]


@settings(max_examples=400)
@given(st.sampled_from(sorted(PARSERS)), streams, st.lists(st.integers(0, 2000), max_size=5), streams)
def test_feed_in_any_chunks_equals_feed_byte(kind: str, data: bytes, cuts: list[int], tail: bytes) -> None:
    reference, fast = PARSERS[kind](), PARSERS[kind]()
    expected = byte_by_byte(reference, data)
    got, last = [], 0
    for cut in [*sorted(c for c in cuts if c <= len(data)), len(data)]:
        got += fast.feed(data[last:cut])
        last = cut
    assert got == expected
    assert fast.idle == reference.idle
    # Whatever partial frame each holds, both must go on the same way.
    assert byte_by_byte(fast, tail) == byte_by_byte(reference, tail)


@settings(max_examples=200)
@given(st.sampled_from(sorted(PARSERS)), streams)
def test_next_frame_one_at_a_time_equals_feed_byte(kind: str, data: bytes) -> None:
    # The FC's serial task takes one frame per run and keeps the bytes after it for the next run.
    reference, fast = PARSERS[kind](), PARSERS[kind]()
    expected = byte_by_byte(reference, data)
    buf, got = bytearray(data), []
    while buf:
        frame, used = fast.next_frame(buf)
        assert 0 < used <= len(buf)
        del buf[:used]
        if frame is not None:
            got.append(frame)
    assert got == expected
    assert fast.idle == reference.idle
