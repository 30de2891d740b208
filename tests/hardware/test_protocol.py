"""Frame encoding/decoding, CRC-8 and the protocol's small codecs (pure, no I/O)."""

import random
import string

import pytest

from napari_skinps.hardware.protocol import (
    MAX_LINE_BYTES,
    ChecksumError,
    Frame,
    FrameError,
    check_colour,
    check_exposure_us,
    check_index,
    crc8,
    decode_frame,
    encode_frame,
    format_leds,
    next_seq,
    parse_fields,
    parse_leds,
)

TOKEN_CHARS = string.ascii_letters + string.digits + "=.,:-_/+#"


def random_frame(rng: random.Random) -> Frame:
    seq = rng.choice([None, *range(256)])
    verb = rng.choice(["ID", "LED", "ALLOFF", "EXPOSE", "TRIGGER", "STATUS", "ACK", "NAK", "EVT", "X"])
    args = tuple("".join(rng.choices(TOKEN_CHARS, k=rng.randint(1, 8))) for _ in range(rng.randint(0, 6)))
    return Frame(seq, verb, args)


def test_crc8_matches_published_check_value():
    # CRC-8/SMBUS (poly 0x07, init 0, no reflection, no xorout): check value 0xF4 in the CRC RevEng catalogue.
    assert crc8(b"123456789") == 0xF4
    assert crc8(b"") == 0x00


def test_encode_known_frame_layout():
    line = encode_frame(7, "LED", 0, "R", "ON")
    assert line == b"7 LED 0 R ON*%02X\n" % crc8(b"7 LED 0 R ON")
    assert encode_frame(None, "NAK", 1, "CHECKSUM").startswith(b"? NAK 1 CHECKSUM*")


def test_round_trip_many_random_frames():
    rng = random.Random(20261214)
    for _ in range(2000):
        frame = random_frame(rng)
        line = encode_frame(frame.seq, frame.verb, *frame.args)
        assert line.endswith(b"\n") and len(line) <= MAX_LINE_BYTES
        assert decode_frame(line) == frame
        assert decode_frame(line.rstrip(b"\n") + b"\r\n") == frame  # terminals send CR LF


def test_every_single_byte_corruption_is_rejected():
    rng = random.Random(5)
    for _ in range(300):
        frame = random_frame(rng)
        line = bytearray(encode_frame(frame.seq, frame.verb, *frame.args))
        pos = rng.randrange(len(line) - 1)  # any byte but the newline
        line[pos] = rng.choice([b for b in range(256) if b != line[pos] and b not in b"\r\n"])
        with pytest.raises(FrameError):
            decode_frame(bytes(line))


def test_every_single_bit_flip_is_rejected():
    line = encode_frame(42, "EXPOSE", "G", 8000)
    for pos in range(len(line) - 1):
        for bit in range(8):
            corrupted = bytearray(line)
            corrupted[pos] ^= 1 << bit
            if corrupted[pos] in b"\r\n":
                continue
            with pytest.raises(FrameError):
                decode_frame(bytes(corrupted))


def test_checksum_error_is_a_frame_error_and_names_both_values():
    line = encode_frame(3, "STATUS")
    bad = line[:-3] + b"%02X\n" % ((crc8(b"3 STATUS") + 1) % 256)
    with pytest.raises(ChecksumError, match="checksum mismatch: line says"):
        decode_frame(bad)


@pytest.mark.parametrize("line, match", [
    (b"1 ID\n", "no '\\*CC' checksum trailer"),
    (b"1 ID*G1\n", "not two hex digits"),
    (b"1 ID*1\n", "trailer"),
    (b"1 \xffID*00\n", "non-ASCII"),
    (b"x" * (MAX_LINE_BYTES + 1), "longer than MAX_LINE_BYTES"),
])
def test_malformed_lines_are_rejected(line, match):
    with pytest.raises(FrameError, match=match):
        decode_frame(line)


@pytest.mark.parametrize("body", [b"256 ID", b"-1 ID", b"ID", b"1  ID", b"a ID"])
def test_bad_bodies_with_valid_checksum_are_rejected(body):
    with pytest.raises(FrameError):
        decode_frame(body + b"*%02X\n" % crc8(body))


@pytest.mark.parametrize("seq, verb, args", [(256, "ID", ()), (-1, "ID", ()), (1, "A B", ()),
                                             (1, "LED", ("a*b",)), (1, "LED", ("",)), (1, "X", ("y" * 200,))])
def test_encode_rejects_what_cannot_be_decoded(seq, verb, args):
    with pytest.raises(FrameError):
        encode_frame(seq, verb, *args)


def test_next_seq_skips_the_event_number():
    seqs = [1]
    for _ in range(600):
        seqs.append(next_seq(seqs[-1]))
    assert 0 not in seqs and max(seqs) == 255 and seqs[255] == 1


def test_leds_field_round_trip_and_example():
    assert format_leds({(0, "red"), (2, "blue")}) == "1040"
    assert format_leds({(3, "white"), (3, "green")}) == "000A"
    rng = random.Random(1)
    for _ in range(200):
        lit = {(rng.randrange(4), rng.choice(["red", "green", "blue", "white"])) for _ in range(rng.randint(0, 6))}
        assert parse_leds(format_leds(lit)) == lit
    with pytest.raises(ValueError, match="hex digits"):
        parse_leds("10Z0")


def test_parse_fields():
    assert parse_fields(["N=3", "C=R", "bare", "X=a=b"]) == {"N": "3", "C": "R", "X": "a=b"}


def test_validators_name_the_argument():
    assert check_colour("R") == "red" and check_colour("Blue") == "blue"
    assert check_index(3) == 3 and check_exposure_us(8000) == 8000
    with pytest.raises(ValueError, match=r"colour must be one of .*got 'purple'"):
        check_colour("purple")
    with pytest.raises(ValueError, match=r"index must be an int in 0…3.*got 4"):
        check_index(4)
    with pytest.raises(ValueError, match=r"index must be .*got True"):
        check_index(True)
    with pytest.raises(ValueError, match=r"exposure_us must be an int .*got 2.5 \(round"):
        check_exposure_us(2.5)
    with pytest.raises(ValueError, match="exposure_us"):
        check_exposure_us(0)


def test_example_session_in_docs_decodes():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text(encoding="utf-8")
    lines = [line[2:] for line in doc.splitlines() if line[:2] in ("> ", "< ") and "*" in line]
    assert len(lines) >= 20
    frames = [decode_frame(line.encode("ascii")) for line in lines]
    assert frames[0] == Frame(1, "ID") and frames[1].args[:2] == ("ID", "SKINPS-LED")


def test_analyser_states_and_the_nopol_code():
    from napari_skinps.hardware.protocol import (ANALYSER_LETTERS, ANALYSER_STATES, REQUEST_VERBS, RETRYABLE_CODES,
                                                 ErrorCode, check_analyser_state)

    assert [check_analyser_state(s) for s in ("parallel", "CROSSED", "PAR", "cross")] == \
        ["parallel", "crossed", "parallel", "crossed"]
    for bad in ("none", "NONE", "half", 1, None):
        with pytest.raises(ValueError, match="analyser state must be one of"):
            check_analyser_state(bad)
    assert {ANALYSER_LETTERS[v] for v in ANALYSER_STATES.values()} == set(ANALYSER_STATES)
    assert ErrorCode.NOPOL == 8 and max(ErrorCode) == ErrorCode.NOPOL  # the next free code, not retryable
    assert ErrorCode.NOPOL not in RETRYABLE_CODES and "POL" in REQUEST_VERBS
    for line, frame in [(b"3 POL PAR*%02X\n" % crc8(b"3 POL PAR"), Frame(3, "POL", ("PAR",))),
                        (b"3 ACK POL CROSS*%02X\n" % crc8(b"3 ACK POL CROSS"), Frame(3, "ACK", ("POL", "CROSS"))),
                        (b"4 NAK 8 NOPOL no analyser fitted*%02X\n" % crc8(b"4 NAK 8 NOPOL no analyser fitted"),
                         Frame(4, "NAK", ("8", "NOPOL", "no", "analyser", "fitted")))]:
        assert decode_frame(line) == frame
        assert encode_frame(frame.seq, frame.verb, *frame.args) == line
    ident = decode_frame(encode_frame(1, "ACK", "ID", "SKINPS-LED", "1.1.0", "PROTO=1", "LEDS=4", "POL=1"))
    assert parse_fields(ident.args[3:]) == {"PROTO": "1", "LEDS": "4", "POL": "1"}
