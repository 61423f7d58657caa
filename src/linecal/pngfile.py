"""The PNG files of a session (captures.png, flat.png, dark.png): header checks, reading, encoding.

    image = read_captures("data/6mm/s01/captures.png", pixels=1436)  # (captures, pixels)
    flat = read_png_samples("data/6mm/s01/flat.png", 1436, FLAT_PNG)
    data = encode_png(image)                                        # deterministic bytes

Every chunk's CRC is checked and the header compared with session.yaml before
anything is decoded; every problem is a LinecalError naming the file.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linecal import fileio
from linecal.errors import LinecalError

# Refuse images whose header promises more than this before decoding them:
# 2**30 samples (1 GiB as 8-bit) holds a 16384-px session of 3000+ captures per
# stripe and ten stripes.
MAX_PNG_SAMPLES = 2**30
# A PNG that would decode to more than BOMB_MIN_BYTES at over MAX_COMPRESSION times its
# file size is refused undecoded: line captures hold sensor noise and compress a few
# times, not a thousand
BOMB_MIN_BYTES = 64 * 2**20
MAX_COMPRESSION = 256
_READ_BLOCK = 1 << 20  # a chunk's body is checked in blocks of this many bytes


@dataclass(frozen=True)
class PngRole:
    """What a PNG of a session holds, for the reader's messages."""

    name: str  # file name in the contract
    noun: str  # "the captures", ...
    width_fix: str


CAPTURES_PNG = PngRole(
    "captures.png",
    "the captures",
    "re-export the captures at full sensor width or correct sensor.pixels",
)
FLAT_PNG = PngRole(
    "flat.png",
    "the flat-field captures",
    "capture the flat at full sensor width, with the camera settings of captures.png",
)
DARK_PNG = PngRole(
    "dark.png",
    "the dark captures",
    "capture the dark at full sensor width, with the camera settings of captures.png",
)


@dataclass(frozen=True)
class PngHeader:
    """A session PNG's IHDR, checked against session.yaml: what decoding it would give."""

    width: int  # px: sensor.pixels
    height: int  # rows: captures
    bit_depth: int  # 8 or 16
    file_bytes: int

    @property
    def decoded_bytes(self) -> int:
        return self.width * self.height * (self.bit_depth // 8)


def png_header(data: bytes, path: str | Path, role: PngRole = CAPTURES_PNG):
    """(width, height, bit_depth, color_type) from PNG bytes, after checking its chunk structure.

    Walks every chunk and checks its CRC, so a truncated or corrupted file is
    refused with a clear message before any decoding (and before a huge image
    is allocated).
    """
    return _png_header(io.BytesIO(data), len(data), path, role)


def _crc_of_body(f, ctype: bytes, length: int, path, pos: int) -> tuple[int, bytes]:
    """(CRC, first 13 bytes) of a chunk's body, read in blocks: never held whole."""
    crc, first, left = zlib.crc32(ctype), b"", length
    while left:
        block = f.read(min(left, _READ_BLOCK))
        if not block:
            raise LinecalError(
                path,
                f"truncated PNG (chunk {ctype.decode('latin1')!r} at byte {pos} cut short)",
                "copy the file again; it is incomplete",
            )
        if len(first) < 13:
            first += block[: 13 - len(first)]
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc & 0xFFFFFFFF, first


def _png_header(f, size: int, path, role: PngRole):
    """`png_header` of an open binary file of `size` bytes, read chunk by chunk."""
    fix = f"re-export {role.noun} as a grayscale PNG (row r = capture r)"
    if f.read(8) != b"\x89PNG\r\n\x1a\n":
        raise LinecalError(path, "not a PNG file (bad signature)", fix)
    pos, header, seen_end = 8, None, False
    while pos < size:
        head = f.read(8)
        if pos + 12 > size or len(head) < 8:
            raise LinecalError(
                path,
                f"truncated PNG (chunk header cut at byte {pos})",
                "copy the file again; it is incomplete",
            )
        length, ctype = struct.unpack(">I4s", head)
        end = pos + 12 + length
        if end > size:
            raise LinecalError(
                path,
                f"truncated PNG ({ctype.decode('latin1')!r} chunk needs "
                f"{end} bytes, file has {size})",
                "copy the file again; it is incomplete",
            )
        if (ctype == b"IHDR") != (pos == 8) or (ctype == b"IHDR" and length != 13):
            raise LinecalError(path, f"not a valid PNG (chunk {ctype!r} at byte {pos})", fix)
        body_crc, first = _crc_of_body(f, ctype, length, path, pos)
        tail = f.read(4)
        if len(tail) < 4:
            raise LinecalError(
                path,
                "truncated PNG (a chunk's CRC is cut)",
                "copy the file again; it is incomplete",
            )
        if body_crc != struct.unpack(">I", tail)[0]:
            raise LinecalError(
                path,
                f"corrupted PNG (CRC mismatch in chunk {ctype.decode('latin1')!r} at byte {pos})",
                "copy the file again; it is damaged",
            )
        if ctype == b"IHDR":
            header = struct.unpack(">IIBB", first[:10])
        if ctype == b"IEND":
            seen_end = True
            break
        pos = end
    if header is None:
        raise LinecalError(path, "PNG has no IHDR header", fix)
    if not seen_end:
        raise LinecalError(
            path, "truncated PNG (no IEND chunk)", "copy the file again; it is incomplete"
        )
    return header


def read_captures(path: str | Path, pixels: int) -> np.ndarray:
    """The line captures as a (captures, pixels) uint8 or uint16 array, validated."""
    return read_png_samples(path, pixels, CAPTURES_PNG)


def read_png_samples(path: str | Path, pixels: int, role: PngRole = CAPTURES_PNG) -> np.ndarray:
    """A session PNG (captures, flat or dark) as a (rows, pixels) uint8/uint16 array, validated."""
    return decode(path, check_header(path, pixels, role), role)


def check_header(path: str | Path, pixels: int, role: PngRole = CAPTURES_PNG) -> PngHeader:
    """The PNG's header, every chunk checked and its size, colour, depth and width
    compared with session.yaml: nothing decoded, nothing allocated."""
    path = Path(path)
    try:
        with fileio.open_regular(path, role.name) as f:  # chunk by chunk, never held whole
            size = os.fstat(f.fileno()).st_size
            width, height, bit_depth, color_type = _png_header(f, size, path, role)
    except FileNotFoundError:
        raise LinecalError(
            path, f"{role.name} is missing", f"write {role.noun} as {role.name}"
        ) from None
    if width == 0 or height == 0:
        raise LinecalError(
            path,
            f"its header says {width} px x {height} rows: {role.name} holds no samples",
            f"write {role.noun} as one PNG row per capture (at least one row of "
            "sensor.pixels samples)",
        )
    if width * height > MAX_PNG_SAMPLES:
        raise LinecalError(
            path,
            f"{width} x {height} samples exceeds the limit of "
            f"{MAX_PNG_SAMPLES:,} samples per session",
            "split the session into several sessions",
        )
    if color_type != 0:
        raise LinecalError(
            path,
            f"PNG colour type {color_type} is not grayscale",
            f"store {role.noun} as a single-channel (grayscale) PNG",
        )
    if bit_depth not in (8, 16):
        raise LinecalError(
            path,
            f"PNG bit depth {bit_depth} is not supported",
            "store 8- or 16-bit samples (a smaller ADC MSB-aligned)",
        )
    if width != pixels:
        raise LinecalError(
            path,
            f"width is {width} px but session.yaml says sensor.pixels: {pixels}",
            role.width_fix,
        )
    header = PngHeader(width, height, bit_depth, size)
    ratio = header.decoded_bytes / max(size, 1)
    if header.decoded_bytes > BOMB_MIN_BYTES and ratio > MAX_COMPRESSION:
        raise LinecalError(
            path,
            f"a {size:,}-byte file whose header promises {height:,} rows "
            f"({header.decoded_bytes:,} bytes decoded, {ratio:.0f}:1): no capture "
            "compresses that far",
            f"re-export {role.noun}: the header's height must be the number of captures",
        )
    return header


def decode(path: str | Path, header: PngHeader, role: PngRole = CAPTURES_PNG) -> np.ndarray:
    """The samples of a PNG whose header `check_header` passed, decoded from the bytes
    of the regular file read once (the file checked is the file decoded)."""
    path = Path(path)
    return _decoded(_file_bytes(path, header, role), header.height, header, path, role)


def _file_bytes(path: Path, header: PngHeader, role: PngRole) -> bytes:
    """The bytes of the regular file `path`, as many as `check_header` found."""
    with fileio.open_regular(path, role.name) as f:
        data = f.read(header.file_bytes + 1)
    if len(data) != header.file_bytes:
        raise LinecalError(path, "the file changed while it was read", "read it again")
    return data


def _decoded(data: bytes, height: int, header: PngHeader, path: Path, role: PngRole):
    """PNG bytes `data` decoded (cv2), checked to be `height` rows of `header`'s width
    and bit depth."""
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2 or image.shape != (height, header.width):
        raise LinecalError(path, "PNG could not be decoded", f"re-export {role.noun}")
    expected = np.uint8 if header.bit_depth == 8 else np.uint16
    if image.dtype != expected:
        raise LinecalError(
            path,
            f"decoded as {image.dtype}, expected {expected.__name__}",
            f"re-export {role.noun}",
        )
    return image


def decode_rows(
    path: str | Path, header: PngHeader, stop: int, role: PngRole = CAPTURES_PNG
) -> np.ndarray:
    """The first `stop` rows of `decode`'s samples, the same values, decoding no further:
    the filtered rows' bytes are inflated up to row `stop` and decoded as a PNG of
    those rows (its other chunks before the image data kept; the rows stored, not
    compressed again), so they are unfiltered as `decode` unfilters them. An interlaced
    PNG, whose rows are not stored in order, is decoded whole."""
    path = Path(path)
    stop = min(max(int(stop), 1), header.height)
    data = _file_bytes(path, header, role)
    ihdr, before, rows = None, [], []
    need = stop * (1 + header.width * header.bit_depth // 8)  # a filter byte a row
    inflate, got, pos = zlib.decompressobj(), 0, 8
    while pos + 8 <= len(data) and got < need:
        length, ctype = struct.unpack(">I4s", data[pos : pos + 8])
        body = data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if ctype == b"IHDR":
            ihdr = body
            if ihdr[12] != 0:  # Adam7: the first rows are spread over the file
                return decode(path, header, role)[:stop]
        elif ctype != b"IDAT":
            before.append(_chunk(ctype, body))  # gAMA, sBIT, tRNS, ...: as decode sees them
        else:
            try:
                rows.append(inflate.decompress(body, need - got))
            except zlib.error:
                break  # too short below: the error decode gives
            got += len(rows[-1])
    if ihdr is None or got < need:
        raise LinecalError(path, "PNG could not be decoded", f"re-export {role.noun}")
    body = struct.pack(">II", header.width, stop) + ihdr[8:13]
    png = (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", body)
        + b"".join(before)
        + _chunk(b"IDAT", zlib.compress(b"".join(rows), 0))
    )
    return _decoded(png + _chunk(b"IEND", b""), stop, header, path, role)


def _chunk(ctype: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + ctype + body + struct.pack(">I", zlib.crc32(ctype + body))


def encode_png(image: np.ndarray) -> bytes:
    """Grayscale 8- or 16-bit PNG bytes (deterministic for equal input).

    zlib's run-length strategy: on line captures (smooth rows, sharp edges) it
    measured 4 times faster than the default strategy at level 6 and 3 % smaller.
    """
    import cv2

    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ValueError("captures must be a 2-D uint8 or uint16 array")
    rle = [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    params = [cv2.IMWRITE_PNG_COMPRESSION, 6, *rle]
    ok, buf = cv2.imencode(".png", image, params)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
