"""The emulator camera stream's wire format, defined once for both ends.

It lives in ``companion`` because the companion must not import
``emulator``; the emulator's server imports it from here.

Every message on the TCP stream (all integers big-endian)::

    offset size  field
         0    4  length    uint32: bytes that follow (28 + payload)
         4    4  magic     b"CLCF" (coopland camera frame)
         8    1  version   1
         9    1  encoding  1 = JPEG
        10    2  flags     0 (reserved)
        12    8  seq       uint64, the emulator's frame counter
        20    8  t_s       float64, the emulator's capture time in seconds
        28    2  width     uint16, pixels
        30    2  height    uint16, pixels
        32    …  payload   the encoded image (a JPEG file for encoding 1)

The capture time travels as the float64 the emulator stamped, so the
companion sees the same number bit for bit. A reader that finds another
magic, version or encoding refuses the connection rather than guess.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

import cv2
import numpy as np

from companion.messages import CameraFrame

MAGIC = b"CLCF"
VERSION = 1
LENGTH = struct.Struct(">I")
HEADER = struct.Struct(">4sBBHQdHH")
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
"""A bound on one message, so a corrupt length cannot make the reader allocate gigabytes."""


class FrameEncoding(enum.IntEnum):
    JPEG = 1


class CameraWireError(ValueError):
    """Bytes that are not a frame message of this version; the connection is dropped."""


@dataclass(frozen=True, slots=True)
class FrameHeader:
    seq: int
    t_s: float
    width: int
    height: int
    encoding: FrameEncoding = FrameEncoding.JPEG


def encode_frame_message(frame: CameraFrame, jpeg_quality: int) -> bytes:
    """The whole message (length prefix included) for one frame; blocking, run it off the loop."""
    image = frame.image_bgr
    height, width = image.shape[:2]
    if not (0 <= frame.seq < 2**64 and 0 < width < 2**16 and 0 < height < 2**16):
        raise CameraWireError(f"frame seq {frame.seq} or size {width}x{height} does not fit")
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise CameraWireError(f"OpenCV could not JPEG-encode a {image.shape} {image.dtype} image")
    header = HEADER.pack(
        MAGIC, VERSION, FrameEncoding.JPEG, 0, frame.seq, float(frame.t_s), width, height
    )
    return LENGTH.pack(HEADER.size + jpeg.size) + header + jpeg.tobytes()


def message_length(prefix: bytes) -> int:
    """How many bytes follow a length prefix; refuses lengths no frame can have."""
    (length,) = LENGTH.unpack(prefix)
    if not HEADER.size < length <= MAX_MESSAGE_BYTES:
        raise CameraWireError(
            f"message length {length} outside {HEADER.size + 1}..{MAX_MESSAGE_BYTES}"
        )
    return length


def parse_message(body: bytes) -> tuple[FrameHeader, memoryview]:
    """Split a message body (after the length) into its header and payload."""
    magic, version, encoding, _flags, seq, t_s, width, height = HEADER.unpack_from(body)
    if magic != MAGIC:
        raise CameraWireError(f"bad magic {magic!r}: not a coopland camera stream")
    if version != VERSION:
        raise CameraWireError(f"stream speaks version {version}, this reader version {VERSION}")
    if encoding != FrameEncoding.JPEG:
        raise CameraWireError(f"unknown encoding {encoding}")
    return FrameHeader(seq, t_s, width, height), memoryview(body)[HEADER.size :]


def decode_frame(header: FrameHeader, payload: memoryview | bytes) -> CameraFrame:
    """The frame a message carries; blocking, run it off the loop."""
    image = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise CameraWireError(f"frame {header.seq}: payload is not a decodable JPEG")
    if image.shape[:2] != (header.height, header.width):
        raise CameraWireError(
            f"frame {header.seq}: header says {header.width}x{header.height}, "
            f"image is {image.shape[1]}x{image.shape[0]}"
        )
    return CameraFrame(t_s=header.t_s, image_bgr=image, seq=header.seq)
