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


def png_header(data: bytes, path: str | Path, role: PngRole = CAPTURES_PNG):
    """(width, height, bit_depth, color_type) from PNG bytes, after checking its chunk structure.

    Walks every chunk and checks its CRC, so a truncated or corrupted file is
    refused with a clear message before any decoding (and before a huge image
    is allocated).
    """
    return _png_header(io.BytesIO(data), len(data), path, role)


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
        body = f.read(length)
        (crc,) = struct.unpack(">I", f.read(4))
        if zlib.crc32(body, zlib.crc32(ctype)) & 0xFFFFFFFF != crc:
            raise LinecalError(
                path,
                f"corrupted PNG (CRC mismatch in chunk {ctype.decode('latin1')!r} at byte {pos})",
                "copy the file again; it is damaged",
            )
        if ctype == b"IHDR":
            header = struct.unpack(">IIBB", body[:10])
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
    import cv2

    path = Path(path)
    try:
        with fileio.open_regular(path, role.name) as f:  # chunk by chunk, never held whole
            width, height, bit_depth, color_type = _png_header(
                f, os.fstat(f.fileno()).st_size, path, role
            )
    except FileNotFoundError:
        raise LinecalError(
            path, f"{role.name} is missing", f"write {role.noun} as {role.name}"
        ) from None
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
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2 or image.shape != (height, width):
        raise LinecalError(path, "PNG could not be decoded", f"re-export {role.noun}")
    expected = np.uint8 if bit_depth == 8 else np.uint16
    if image.dtype != expected:
        raise LinecalError(
            path,
            f"decoded as {image.dtype}, expected {expected.__name__}",
            f"re-export {role.noun}",
        )
    return image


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
