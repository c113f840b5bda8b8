"""Camera frames as Foxglove ``foxglove.CompressedImage`` messages (JSON encoding).

Why a codec of its own: a frame is the one message with an array inside, and
640×480 BGR is ~1 MB raw, so it is compressed (OpenCV ``imencode``) and
written on its own channel where Foxglove's Image panel shows it. The
Foxglove fields (``timestamp``, ``frame_id``, ``data`` in base64, ``format``)
are joined by ``t_s`` and ``seq``, the frame's own exact capture time and
counter, which ``timestamp`` (integer s/ns) cannot hold bit for bit;
Foxglove reads the extra fields as ordinary numbers.

``jpeg`` is small and lossy: enough to look at, not to re-run vision on.
``png`` is lossless, so a vision replay fed from it sees the same pixels.
"""

from __future__ import annotations

import base64
import json
import math
from typing import Any

import cv2
import numpy as np

from companion.flight_log.message_codec import JSON_SCHEMA_DIALECT, CodecError
from companion.messages import CameraFrame

FOXGLOVE_SCHEMA_NAME = "foxglove.CompressedImage"
FRAME_FORMATS = ("jpeg", "png")
_EXTENSIONS = {"jpeg": ".jpg", "png": ".png"}


def compressed_image_schema() -> dict[str, Any]:
    """Foxglove's CompressedImage schema plus the exact capture time and sequence number."""
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": FOXGLOVE_SCHEMA_NAME,
        "description": "A compressed image (a companion CameraFrame)",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "title": "time",
                "properties": {
                    "sec": {"type": "integer", "minimum": 0},
                    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
                },
                "required": ["sec", "nsec"],
                "description": "Timestamp of image",
            },
            "frame_id": {"type": "string", "description": "Frame of reference for the image"},
            "data": {
                "type": "string",
                "contentEncoding": "base64",
                "description": "Compressed image data",
            },
            "format": {"type": "string", "enum": list(FRAME_FORMATS)},
            "t_s": {"type": "number", "description": "capture time, exact (CameraFrame.t_s)"},
            "seq": {"type": "integer", "description": "CameraFrame.seq"},
        },
        "required": ["timestamp", "frame_id", "data", "format", "t_s", "seq"],
    }


def _timestamp(t_s: float) -> dict[str, int]:
    nanoseconds = max(0, round(t_s * 1e9)) if math.isfinite(t_s) else 0
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def encode_frame(
    frame: CameraFrame, frame_id: str, image_format: str = "jpeg", jpeg_quality: int = 85
) -> bytes:
    if image_format not in FRAME_FORMATS:
        raise CodecError(f"frame format must be one of {FRAME_FORMATS}, got {image_format!r}")
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if image_format == "jpeg" else []
    ok, buffer = cv2.imencode(_EXTENSIONS[image_format], frame.image_bgr, params)
    if not ok:
        raise CodecError(
            f"OpenCV could not encode a {frame.image_bgr.shape} frame as {image_format}"
        )
    message = {
        "timestamp": _timestamp(frame.t_s),
        "frame_id": frame_id,
        "data": base64.b64encode(buffer.tobytes()).decode("ascii"),
        "format": image_format,
        "t_s": float(frame.t_s),
        "seq": int(frame.seq),
    }
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def decode_frame(payload: bytes) -> CameraFrame:
    message = json.loads(payload)
    raw = np.frombuffer(base64.b64decode(message["data"]), dtype=np.uint8)
    image = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CodecError(f"frame {message.get('seq')!r}: {message.get('format')!r} data is corrupt")
    return CameraFrame(t_s=float(message["t_s"]), image_bgr=image, seq=int(message["seq"]))
