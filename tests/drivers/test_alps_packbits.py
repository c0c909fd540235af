"""PackBits: round trips on random and adversarial rows; the decoder rejects 0x80 and truncation."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.alps.packbits import PackBitsError, packbits_decode, packbits_encode


def _controls(packed: bytes) -> list[int]:
    """Control bytes of a PackBits stream (walks it, so data bytes are skipped)."""
    out, i = [], 0
    while i < len(packed):
        c = packed[i]
        out.append(c)
        i += 1 + (c + 1 if c < 0x80 else 1)
    return out


def _rows():
    rng = np.random.default_rng(7)
    yield b""
    for n in (1, 2, 3, 127, 128, 129, 130, 255, 256, 257, 385, 450):
        yield rng.integers(0, 256, n, dtype=np.uint8).tobytes()          # random
        yield rng.integers(0, 2, n, dtype=np.uint8).tobytes()            # short runs
        yield b"\x00" * n                                                 # one long run
        yield b"\xff" * n + b"\x01"
        yield b"\xaa\x55" * (n // 2 + 1)                                  # alternating
        yield (b"\x11" * 2 + b"\x22") * (n // 3 + 1)                      # pairs among singles
        yield b"\x80" * n                                                 # data 0x80 is fine
    for run in (127, 128, 129, 130, 256, 257, 258, 300):                 # runs around 128
        yield b"\x01" + b"\x07" * run + b"\x02\x03" + b"\x07" * run


@pytest.mark.parametrize("row", list(_rows()), ids=lambda r: f"{len(r)}B")
def test_round_trip_and_no_0x80_control(row):
    packed = packbits_encode(row)
    assert packbits_decode(packed) == row
    assert packbits_decode(packed, expected_len=len(row)) == row
    assert 0x80 not in _controls(packed)


def test_long_runs_compress_and_random_does_not_blow_up():
    assert len(packbits_encode(b"\x00" * 450)) == 8          # 3 x 128 + 66: 4 repeats of 2 bytes
    random = np.random.default_rng(0).integers(0, 256, 450, dtype=np.uint8).tobytes()
    assert len(packbits_encode(random)) <= 450 + 4            # at most one control per 128


@pytest.mark.parametrize("data, what", [
    (b"\x80\x00", "0x80"),
    (b"\x00\x01\x80", "0x80"),
    (b"\x03\x01\x02", "truncated"),          # literal of 4 with 2 bytes
    (b"\x00\x41\xfe", "truncated"),          # repeat without its value
])
def test_decoder_rejects(data, what):
    with pytest.raises(PackBitsError, match=what) as err:
        packbits_decode(data)
    assert "offset" in str(err.value)


def test_decoder_checks_expected_length():
    assert packbits_decode(b"\xfe\x07", expected_len=3) == b"\x07" * 3
    with pytest.raises(PackBitsError, match="expected 3"):
        packbits_decode(b"\xfd\x07", expected_len=3)
    with pytest.raises(PackBitsError, match="expected 5"):
        packbits_decode(b"\x01\x01\x02", expected_len=5)


def test_many_rows_at_once_are_byte_for_byte_the_per_row_encoding():
    """packbits_rows (the encoder's vectorised path) against packbits_encode row by row, on the
    adversarial rows above and on random row sets of every kind, each cut to its own length."""
    from drivers.alps.packbits import packbits_rows

    rows = [r for r in _rows() if r]
    width = max(map(len, rows))
    table = np.zeros((len(rows), width), np.uint8)
    for i, r in enumerate(rows):
        table[i, :len(r)] = np.frombuffer(r, np.uint8)
    sets = [(table, np.array([len(r) for r in rows]))]
    rng = np.random.default_rng(11)
    for kind in range(40):
        n, w = int(rng.integers(1, 30)), int(rng.integers(1, 700))
        if kind % 4 == 0:
            t = rng.integers(0, 256, (n, w), dtype=np.uint8)
        elif kind % 4 == 1:
            t = rng.integers(0, 3, (n, w), dtype=np.uint8)
        elif kind % 4 == 2:
            t = (rng.random((n, w)) < 0.97).astype(np.uint8) * 255      # solid with holes
        else:
            t = np.repeat(rng.integers(0, 4, (n, w), dtype=np.uint8), 3, axis=1)[:, :w]
        sets.append((t, rng.integers(1, w + 1, n)))
    for t, lengths in sets:
        data, offsets = packbits_rows(t, lengths)
        assert offsets[0] == 0 and offsets[-1] == len(data)
        for i, n in enumerate(lengths):
            assert data[offsets[i]:offsets[i + 1]] == packbits_encode(t[i, :n].tobytes())
    assert packbits_rows(np.zeros((0, 4), np.uint8), np.zeros(0, int)) == (b"", [0])
