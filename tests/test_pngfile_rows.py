"""The first rows of a session PNG (linecal.pngfile.decode_rows, the sweep figure's
captures): the samples the whole decode gives, decoding no further.

What the tests prove, on PNGs whose samples are known (noise with edges):
- 8- and 16-bit PNGs written by pngfile.encode_png and by hand with every PNG filter
  (none, sub, up, average, Paeth) over many image-data chunks give decode's rows for
  any number of rows (one, a chunk boundary, all, more than all);
- an interlaced PNG (Adam7, its rows spread over the passes) gives them too;
- a PNG whose image data ends short is refused (a LinecalError), as by decode.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from linecal import pngfile
from linecal.errors import LinecalError

WIDTH, HEIGHT = 97, 61


def _samples(bits: int) -> np.ndarray:
    rng = np.random.default_rng(bits)
    top = 2**bits - 1
    image = rng.integers(0, top // 4, (HEIGHT, WIDTH))
    image[:, 30:60] += top // 2  # a bright band: edges
    return image.astype(np.uint8 if bits == 8 else np.uint16)


def _chunk(ctype: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + ctype + body + struct.pack(">I", zlib.crc32(ctype + body))


def _filtered(rows: np.ndarray, bpp: int, kinds) -> bytes:
    """Scanlines of `rows` (bytes, big-endian samples), row r filtered by kinds[r % len]."""
    out, prior = [], np.zeros(rows.shape[1], np.int64)
    for r, row in enumerate(rows.astype(np.int64)):
        left = np.concatenate([np.zeros(bpp, np.int64), row[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int64), prior[:-bpp]])
        kind = kinds[r % len(kinds)]
        if kind == 0:
            pred = np.zeros_like(row)
        elif kind == 1:
            pred = left
        elif kind == 2:
            pred = prior
        elif kind == 3:
            pred = (left + prior) // 2
        else:  # Paeth
            p = left + prior - upleft
            pa, pb, pc = abs(p - left), abs(p - prior), abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prior, upleft))
        out.append(bytes([kind]) + ((row - pred) % 256).astype(np.uint8).tobytes())
        prior = row
    return b"".join(out)


def _png(image: np.ndarray, *, kinds=(0, 1, 2, 3, 4), interlaced=False, cut=0) -> bytes:
    """A grayscale PNG of `image` filtered by hand, its image data in 200-byte chunks."""
    bits = image.dtype.itemsize * 8
    bpp = image.dtype.itemsize
    big = image.astype(image.dtype.newbyteorder(">"))

    def rows_of(sub):
        return sub.view(np.uint8).reshape(sub.shape[0], -1)

    if interlaced:  # Adam7: the passes' sub-images one after another
        passes = [(0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4)]
        passes += [(1, 0, 2, 2), (0, 1, 1, 2)]
        data = b"".join(
            _filtered(rows_of(np.ascontiguousarray(big[y::dy, x::dx])), bpp, kinds)
            for x, y, dx, dy in passes
            if big[y::dy, x::dx].size
        )
    else:
        data = _filtered(rows_of(big), bpp, kinds)
    z = zlib.compress(data[: len(data) - cut], 9)
    ihdr = struct.pack(">IIBBBBB", image.shape[1], image.shape[0], bits, 0, 0, 0, int(interlaced))
    chunks = [_chunk(b"IDAT", z[i : i + 200]) for i in range(0, len(z), 200)]
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + b"".join(chunks) + _chunk(b"IEND", b"")


def _rows(tmp_path, data: bytes, stop: int, name="captures.png"):
    path = tmp_path / name
    path.write_bytes(data)
    header = pngfile.check_header(path, WIDTH)
    return pngfile.decode(path, header), pngfile.decode_rows(path, header, stop)


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("writer", ["encode_png", "by hand", "Paeth", "interlaced"])
def test_the_first_rows_are_decodes(tmp_path, bits, writer):
    image = _samples(bits)
    data = {
        "encode_png": lambda: pngfile.encode_png(image),
        "by hand": lambda: _png(image),
        "Paeth": lambda: _png(image, kinds=(4,)),
        "interlaced": lambda: _png(image, interlaced=True),
    }[writer]()
    for stop in (1, 2, 7, HEIGHT // 2, HEIGHT, HEIGHT + 5):
        whole, first = _rows(tmp_path, data, stop)
        assert np.array_equal(whole, image)  # the PNG holds the samples
        assert first.dtype == whole.dtype and first.shape == (min(stop, HEIGHT), WIDTH)
        assert np.array_equal(first, whole[:stop]), stop


def test_image_data_that_ends_short_is_refused(tmp_path):
    data = _png(_samples(8), cut=WIDTH)  # the last row's bytes missing
    path = tmp_path / "captures.png"
    path.write_bytes(data)
    header = pngfile.check_header(path, WIDTH)
    assert np.array_equal(pngfile.decode_rows(path, header, HEIGHT - 1), _samples(8)[:-1])
    with pytest.raises(LinecalError, match="could not be decoded"):
        pngfile.decode_rows(path, header, HEIGHT)
    with pytest.raises(LinecalError, match="could not be decoded"):
        pngfile.decode(path, header)
