"""MSP codec: wire bytes as Betaflight 3.5 writes them, and its parser's recovery, as properties."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from learner.onboard.msp import MSP_PORT_INBUF_SIZE, MspFrame, MspParser, MspVersion, crc8_dvb_s2, encode


def client_parser() -> MspParser:
    return MspParser(directions="<>!", max_payload=0xFFFF, jumbo=True)


@st.composite
def frames(draw, max_payload: int = 600) -> MspFrame:
    version = draw(st.sampled_from(list(MspVersion)))
    direction = draw(st.sampled_from("<>!"))
    payload = draw(st.binary(max_size=max_payload))
    if version == MspVersion.V1:
        return MspFrame(draw(st.integers(0, 254)), payload, direction, version)
    return MspFrame(draw(st.integers(0, 0xFFFF)), payload, direction, version, draw(st.integers(0, 255)))


def test_known_wire_bytes() -> None:
    # MSP_API_VERSION request, the first thing every configurator sends.
    assert encode(MspFrame(1)) == bytes.fromhex("244d3c000101")
    # The SET_RAW_RC acknowledgement: empty reply, xor of 0x00 ^ 0xC8.
    assert encode(MspFrame(200, b"", ">")) == bytes.fromhex("244d3e00c8c8")
    assert encode(MspFrame(7, b"", "!")) == bytes.fromhex("244d21000707")
    # CRC-8/DVB-S2 check value.
    assert crc8_dvb_s2(0, b"123456789") == 0xBC
    # v2 native: flags 0, cmd 0x1234, size 1, payload 0xAA.
    body = bytes.fromhex("00341201 00aa".replace(" ", ""))
    assert encode(MspFrame(0x1234, b"\xaa", "<", MspVersion.V2)) == b"$X<" + body + bytes((crc8_dvb_s2(0, body),))


def test_jumbo_layouts() -> None:
    v1 = encode(MspFrame(116, bytes(range(256)) + b"x" * 44, ">"))
    assert v1[:7] == b"$M>\xff\x74" + (300).to_bytes(2, "little")
    assert len(v1) == 3 + 4 + 300 + 1
    # Betaflight 3.5 puts a v2-over-v1 jumbo size after the v2 header (msp_serial.c header buffer order).
    v21 = encode(MspFrame(0x0102, b"y" * 260, ">", MspVersion.V2_OVER_V1))
    assert v21[3:5] == b"\xff\xff"
    assert v21[5:10] == bytes((0,)) + (0x0102).to_bytes(2, "little") + (260).to_bytes(2, "little")
    assert v21[10:12] == (266).to_bytes(2, "little")
    for raw in (v1, v21):
        assert client_parser().feed(raw)[0].payload[-1:] in (b"x", b"y")


@given(frames())
def test_round_trip(frame: MspFrame) -> None:
    assert client_parser().feed(encode(frame)) == [frame]


@given(frames(), st.lists(st.integers(0, 700), max_size=6))
def test_split_anywhere(frame: MspFrame, cuts: list[int]) -> None:
    raw = encode(frame)
    parser = client_parser()
    out, last = [], 0
    for cut in sorted(c % (len(raw) + 1) for c in cuts):
        out += parser.feed(raw[last:cut])
        last = cut
    out += parser.feed(raw[last:])
    assert out == [frame]


@given(st.binary(max_size=2000))
@settings(max_examples=300)
def test_no_byte_stream_raises(data: bytes) -> None:
    for parser in (MspParser(), client_parser()):
        for frame in parser.feed(data):
            assert isinstance(frame, MspFrame)


@given(st.binary(max_size=400), frames(max_payload=MSP_PORT_INBUF_SIZE))
def test_frames_after_garbage_parse(garbage: bytes, frame: MspFrame) -> None:
    # Any garbage, then enough idle-line bytes to end whatever frame it started (192 + headers, twice over),
    # then a good frame: the good frame is the last thing parsed, on the FC side and on the client side.
    frame = MspFrame(frame.cmd, frame.payload, "<", frame.version, frame.flags)
    for parser in (MspParser(), client_parser()):
        parsed = parser.feed(garbage + bytes(500) + encode(frame))
        assert parsed[-1] == frame


@given(st.binary(max_size=300).map(lambda b: b.replace(b"$", b"")), frames(max_payload=MSP_PORT_INBUF_SIZE))
def test_garbage_without_dollar_is_skipped(garbage: bytes, frame: MspFrame) -> None:
    frame = MspFrame(frame.cmd, frame.payload, "<", frame.version, frame.flags)
    assert MspParser().feed(garbage + encode(frame)) == [frame]


@given(frames(max_payload=MSP_PORT_INBUF_SIZE), st.integers(1, 255))
def test_bad_checksum_is_dropped_silently(frame: MspFrame, flip: int) -> None:
    frame = MspFrame(frame.cmd, frame.payload, "<", frame.version, frame.flags)
    raw = bytearray(encode(frame))
    raw[-1] ^= flip
    good = encode(MspFrame(101))
    assert MspParser().feed(bytes(raw) + good) == [MspFrame(101)]


def test_fc_side_limits() -> None:
    fc = MspParser()
    # 193-byte payload: over MSP_PORT_INBUF_SIZE, dropped at the header, so the next frame still parses.
    assert fc.feed(b"$M<" + bytes((193, 1)) + encode(MspFrame(2))) == [MspFrame(2)]
    assert fc.feed(encode(MspFrame(200, bytes(192)))) == [MspFrame(200, bytes(192))]
    # 3.5 takes requests only, no jumbo requests, and replies are not commands.
    assert fc.feed(encode(MspFrame(200, bytes(300)))) == []
    assert fc.feed(encode(MspFrame(1, b"", ">")) + encode(MspFrame(1, b"", "!"))) == []
    # A v2-over-v1 frame too short to hold a v2 header is dropped.
    assert fc.feed(b"$M<\x03\xff\x00\x00\x00\xfc") == []
    assert fc.idle
    # "$$M<" loses the frame on a real board: the second '$' ends the first header, 'M' is then noise.
    assert fc.feed(b"$" + encode(MspFrame(1))) == []
