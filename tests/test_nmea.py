"""The compass byte parser on whole, fragmented, concatenated and corrupted input."""

from __future__ import annotations

import functools
import operator
import random

from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.drivers.nmea import HeadingParser, make_sentence, nmea_checksum


def test_known_sentences():
    p = HeadingParser()
    # HDG with a variation (the NMEA reference example), HDT, and a plain line.
    out = p.feed(b"$HEHDT,274.07,T*19\r\n$HCHDG,101.1,,,7.1,W*3C\r\n271.5\r\n")
    assert [(r.sentence, r.kind, round(r.heading_deg, 2)) for r in out] == [
        ("HDT", "true", 274.07), ("HDG", "true", 94.0), ("plain", "plain", 271.5)]
    assert nmea_checksum(b"HEHDT,274.07,T") == functools.reduce(operator.xor,
                                                                 b"HEHDT,274.07,T") == 0x19


def test_bad_checksum_garbage_and_overlong_lines_are_dropped_and_resynced():
    p = HeadingParser()
    good = make_sentence("HEHDT,10.0,T")
    bad = good.replace(b"10.0", b"11.0")  # checksum now wrong
    junk = bytes(range(256)) + b"x" * 500
    out = p.feed(junk + bad + b"$HEHD" + good + b"\n361.0\n-5\nabc\n" + good)
    assert [r.heading_deg for r in out] == [10.0, 10.0]
    assert p.rejected >= 4


def test_missing_checksum_is_refused_unless_allowed():
    assert HeadingParser().feed(b"$HEHDT,12.5,T\r\n") == []
    assert HeadingParser(require_checksum=False).feed(b"$HEHDT,12.5,T\r\n")[0].heading_deg == 12.5


headings = st.floats(min_value=0, max_value=359.9, allow_nan=False).map(lambda h: round(h, 1))


def sentence_for(kind, h):
    if kind == "HDT":
        return make_sentence(f"HEHDT,{h:.1f},T")
    if kind == "HDG":
        return make_sentence(f"HCHDG,{h:.1f},0.0,E,0.0,E")
    return f"{h:.1f}\r\n".encode()


@settings(max_examples=200, deadline=None)
@given(items=st.lists(st.tuples(st.sampled_from(["HDT", "HDG", "plain"]), headings),
                      min_size=1, max_size=20),
       cuts=st.lists(st.integers(min_value=1, max_value=40), max_size=60))
def test_every_valid_sentence_survives_any_fragmentation(items, cuts):
    stream = b"".join(sentence_for(k, h) for k, h in items)
    p = HeadingParser()
    out, pos = [], 0
    for c in cuts:
        out += p.feed(stream[pos:pos + c])
        pos += c
    out += p.feed(stream[pos:])
    assert [round(r.heading_deg, 1) for r in out] == [h % 360.0 for _, h in items]


@settings(max_examples=300, deadline=None)
@given(items=st.lists(headings, min_size=1, max_size=10), seed=st.integers(0, 2**32),
       noise=st.binary(max_size=30))
def test_corruption_never_yields_an_invalid_reading(items, seed, noise):
    rng = random.Random(seed)
    sentences = [make_sentence(f"HEHDT,{h:.1f},T") for h in items]
    corrupted = []
    expect = []
    for s, h in zip(sentences, items, strict=True):
        if rng.random() < 0.5:
            b = bytearray(s)
            i = rng.randrange(1, b.index(b"*"))  # flip a bit between '$' and '*'

            b[i] ^= 1 << rng.randrange(7)
            corrupted.append(bytes(b))
        else:
            corrupted.append(s)
            expect.append(h)
    stream = b"".join(c + (noise if rng.random() < 0.3 else b"") for c in corrupted)
    out = HeadingParser().feed(stream)
    # A flipped bit always breaks the XOR checksum: only untouched sentences remain,
    # plus, at most, plain numeric lines the noise happened to spell.
    nmea = [r for r in out if r.sentence == "HDT"]
    assert [round(r.heading_deg, 1) for r in nmea] == [h % 360.0 for h in expect]
    assert all(0.0 <= r.heading_deg < 360.0 for r in out)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400))
def test_arbitrary_bytes_never_raise(data):
    for r in HeadingParser().feed(data):
        assert 0.0 <= r.heading_deg < 360.0


def test_plain_line_bounds():
    p = HeadingParser()
    assert [r.heading_deg for r in p.feed(b"0\n360\n359.99\n360.5\n1000\n")] == [0.0, 0.0,
                                                                                 359.99]
    assert p.feed(b"12.3") == []  # no line end yet: nothing
    assert p.feed(b"\r\n")[0].heading_deg == 12.3
