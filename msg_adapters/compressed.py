"""sensor_msgs/CompressedImage <-> numpy: image_transport's ``compressed`` (JPEG, PNG) and ``compressedDepth``.

The ``format`` field tells the payload apart, as image_transport writes it:

- ``"jpeg"``, ``"png"``: a plain JPEG or PNG (many drivers).
- ``"<encoding>; jpeg compressed <target>"``, ``"<encoding>; png compressed <target>"``: the ``compressed``
  plugin, e.g. ``"rgb8; jpeg compressed bgr8"`` or ``"mono8; png compressed "``. The target ``bgr8`` only says
  that OpenCV encoded the image from BGR memory; the file itself is a standard JPEG / PNG, so decoding it to
  RGB gives the right colours whatever the target.
- ``"<encoding>; compressedDepth"`` (optionally ``" png"`` or ``" rvl"``): the ``compressedDepth`` plugin. Its
  data is a 12-byte ``ConfigHeader`` (int32 compression format, float32 ``depthParam[2]``, little-endian)
  followed by a 16-bit PNG. For 16UC1 the PNG holds the raw depth units. For 32FC1 it holds quantized inverse
  depth: ``depth = depthParam[0] / (value - depthParam[1])``, value 0 = invalid. RVL payloads are refused.

Decoding and encoding use Pillow (its wheels bundle libjpeg-turbo and zlib).
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from PIL import Image as PILImage

from gem_occ_ros.units import NS_PER_S
from msg_adapters._depth import UINT16_MAX, metres_to_units, units_to_metres
from msg_adapters._msg import as_uint8, bytes_field, guard, resolve
from msg_adapters.errors import AdapterError
from msg_adapters.time import header_for

__all__ = [
    "COMPRESSED_DEPTH_HEADER_SIZE",
    "JPEG_QUALITY",
    "PNG_LEVEL",
    "CompressedFormat",
    "compressed_to_depth",
    "compressed_to_labels",
    "compressed_to_rgb",
    "depth_to_compressed_depth",
    "is_compressed",
    "parse_format",
    "rgb_to_compressed_image",
]

JPEG_QUALITY = 90
"""Default JPEG quality of ``rgb_to_compressed_image``."""
PNG_LEVEL = 3
"""zlib level of the PNGs written here: image_transport's default png_level, fast and still lossless."""

_PIL_BLOCKS = 4
"""Freed image blocks Pillow keeps for reuse (none by default). Without them every decode maps fresh pages: a
640x480 JPEG stream decodes in ~4-5 ms a frame instead of ~1.5-2 ms. Raised, never lowered, at import."""
if PILImage.core.get_blocks_max() < _PIL_BLOCKS:
    PILImage.core.set_blocks_max(_PIL_BLOCKS)

_CONFIG_HEADER = struct.Struct("<iff")  # ConfigHeader: int32 format, float32 depthParam[2]
COMPRESSED_DEPTH_HEADER_SIZE = _CONFIG_HEADER.size
"""Bytes of image_transport's compressedDepth ConfigHeader before the PNG (12)."""
_INV_DEPTH = 0  # ConfigHeader.format that image_transport writes for both 16UC1 and 32FC1

_CODECS = {"jpeg": "jpeg", "jpg": "jpeg", "png": "png"}
_MAGIC = {"jpeg": b"\xff\xd8\xff", "png": b"\x89PNG\r\n\x1a\n"}
_PIL_FORMAT = {"jpeg": "JPEG", "png": "PNG"}
_LABEL_ENCODINGS = ("mono8", "8uc1")
_DEPTH16_ENCODINGS = ("16uc1", "mono16")
_COLOUR_MODES = frozenset({"RGB", "L", "RGBA", "LA", "P", "CMYK", "YCbCr"})  # 8-bit modes Pillow converts to RGB
_FIELD_FORMAT = "CompressedImage.format"
_FIELD_DATA = "CompressedImage.data"


@dataclass(frozen=True)
class CompressedFormat:
    """A parsed ``CompressedImage.format``.

    Attributes:
        encoding: The raw encoding the publisher compressed (``"rgb8"``, ``"16UC1"`` ...), None when the format
            names only the codec.
        codec: ``"jpeg"``, ``"png"`` or ``"rvl"``.
        depth: A compressedDepth payload (ConfigHeader before the image).
    """

    encoding: str | None
    codec: str
    depth: bool


def is_compressed(msg: Any) -> bool:
    """True for a CompressedImage (it has ``format`` and no ``encoding``), False for an Image."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def _unknown(fmt: str) -> AdapterError:
    return AdapterError(
        _FIELD_FORMAT,
        f"unknown format {fmt!r} (expected 'jpeg', 'png', '<encoding>; jpeg|png compressed <encoding>' "
        "or '<encoding>; compressedDepth [png]')",
    )


def parse_format(fmt: Any) -> CompressedFormat:
    """Parse a ``CompressedImage.format`` string (forms in the module docstring); AdapterError when unknown."""
    if not isinstance(fmt, str):
        raise AdapterError(_FIELD_FORMAT, f"expected str, got {type(fmt).__name__}")
    head, sep, tail = fmt.partition(";")
    head = head.strip()
    if not sep:
        codec = _CODECS.get(head.lower())
        if codec is not None:
            return CompressedFormat(None, codec, depth=False)
        if head.lower() in (*_DEPTH16_ENCODINGS, "32fc1"):
            # The oldest compressedDepth publishers wrote the bare encoding; their payload is a PNG.
            return CompressedFormat(head, "png", depth=True)
        raise _unknown(fmt)
    encoding = head or None
    words = [w.lower() for w in tail.split()]
    if words[:1] == ["compresseddepth"]:
        if words[1:] in ([], ["png"]):
            return CompressedFormat(encoding, "png", depth=True)
        if words[1:] == ["rvl"]:
            return CompressedFormat(encoding, "rvl", depth=True)
        raise _unknown(fmt)
    if len(words) in (2, 3) and words[1] == "compressed" and words[0] in _CODECS:
        return CompressedFormat(encoding, _CODECS[words[0]], depth=False)
    raise _unknown(fmt)


def _decode(buf: np.ndarray, codec: str) -> PILImage.Image:
    """Decode JPEG / PNG bytes with Pillow after checking that they are what ``format`` says."""
    magic = _MAGIC[codec]
    if buf.size < len(magic):
        raise AdapterError(_FIELD_DATA, f"{buf.size} bytes, too short for a {codec} image")
    start = buf[: len(magic)].tobytes()
    if start != magic:
        actual = next((c for c, m in _MAGIC.items() if buf[: len(m)].tobytes() == m), None)
        what = f"a {actual} image" if actual else f"neither JPEG nor PNG (starts with {start!r})"
        raise AdapterError(_FIELD_DATA, f"format says {codec} but the data is {what}")
    try:
        img = PILImage.open(io.BytesIO(buf.tobytes()), formats=[_PIL_FORMAT[codec]])
        img.load()
    except (OSError, SyntaxError, ValueError, EOFError, PILImage.DecompressionBombError) as e:
        raise AdapterError(_FIELD_DATA, f"cannot decode the {codec} data ({type(e).__name__}: {e})") from e
    return img


def _payload(msg: Any) -> tuple[CompressedFormat, np.ndarray]:
    return parse_format(msg.format), as_uint8(msg.data, _FIELD_DATA)


def _owned(arr: np.ndarray, *, copy: bool) -> np.ndarray:
    return arr.copy() if copy else arr


def _not_depth(fmt: CompressedFormat, raw: str, what: str) -> None:
    if fmt.depth:
        raise AdapterError(_FIELD_FORMAT, f"{raw!r} is a compressedDepth image, not {what}")


@guard("CompressedImage")
def compressed_to_rgb(msg: Any, *, copy: bool = False) -> np.ndarray:
    """Return a C-contiguous (H, W, 3) uint8 RGB image from a JPEG or PNG CompressedImage.

    Grey images are replicated to three channels and alpha is dropped. The result is read-only unless ``copy``.
    """
    fmt, buf = _payload(msg)
    _not_depth(fmt, msg.format, "a colour image")
    img = _decode(buf, fmt.codec)
    if img.mode not in _COLOUR_MODES:
        raise AdapterError(_FIELD_DATA, f"the {fmt.codec} image has mode {img.mode}, not an 8-bit colour or grey image")
    if img.mode != "RGB":
        img = img.convert("RGB")
    return _owned(np.asarray(img), copy=copy)


@guard("CompressedImage")
def compressed_to_labels(msg: Any, *, copy: bool = False) -> np.ndarray:
    """Return a C-contiguous (H, W) uint8 label image from a single-channel 8-bit PNG (mono8 / 8UC1).

    JPEG is refused: its lossy compression invents label ids at class boundaries.
    """
    fmt, buf = _payload(msg)
    _not_depth(fmt, msg.format, "a label image")
    if fmt.codec != "png":
        raise AdapterError(
            _FIELD_FORMAT, f"{msg.format!r}: a JPEG label image is lossy; labels need a mono8 PNG (png compressed)"
        )
    if fmt.encoding is not None and fmt.encoding.lower() not in _LABEL_ENCODINGS:
        raise AdapterError(_FIELD_FORMAT, f"{fmt.encoding} is not a label image (expected mono8 or 8UC1)")
    img = _decode(buf, fmt.codec)
    if img.mode != "L":
        raise AdapterError(_FIELD_DATA, f"the PNG has mode {img.mode}; labels need a single-channel 8-bit PNG")
    return _owned(np.asarray(img), copy=copy)


def _png16(buf: np.ndarray) -> np.ndarray:
    """(H, W) uint16 from a 16-bit greyscale PNG."""
    img = _decode(buf, "png")
    if img.mode not in ("I;16", "I"):
        raise AdapterError(_FIELD_DATA, f"the PNG has mode {img.mode}; depth needs a 16-bit single-channel PNG")
    values = np.asarray(img)
    if values.dtype != np.uint16:
        if values.size and (values.min() < 0 or values.max() > UINT16_MAX):
            raise AdapterError(_FIELD_DATA, "the PNG holds values outside the 16-bit range")
        values = values.astype(np.uint16)
    return values


def _inverse_depth(values: np.ndarray, quant_a: float, quant_b: float) -> np.ndarray:
    """Metres from compressedDepth's quantized inverse depth, in float32 as image_transport computes it."""
    if not (np.isfinite(quant_a) and np.isfinite(quant_b)):
        raise AdapterError(_FIELD_DATA, f"ConfigHeader depthParam ({quant_a}, {quant_b}) is not finite")
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(quant_a) / (values.astype(np.float32) - np.float32(quant_b))
    depth[values == 0] = np.nan
    return depth


def _compressed_depth(msg: Any, fmt: CompressedFormat, buf: np.ndarray, depth_scale: float) -> np.ndarray:
    enc = (fmt.encoding or "").lower()
    if enc not in (*_DEPTH16_ENCODINGS, "32fc1"):
        raise AdapterError(
            _FIELD_FORMAT,
            f"{msg.format!r}: compressedDepth of {fmt.encoding or 'no encoding'} (expected 16UC1 or 32FC1)",
        )
    if fmt.codec == "rvl":
        raise AdapterError(
            _FIELD_FORMAT,
            f"{msg.format!r}: RVL compressedDepth is not supported; set the publisher's compressedDepth format to png",
        )
    if buf[: len(_MAGIC["png"])].tobytes() == _MAGIC["png"]:
        raise AdapterError(_FIELD_DATA, "the data starts with a PNG: the 12-byte compressedDepth header is missing")
    if buf.size < COMPRESSED_DEPTH_HEADER_SIZE:
        raise AdapterError(
            _FIELD_DATA,
            f"{buf.size} bytes, shorter than the {COMPRESSED_DEPTH_HEADER_SIZE}-byte compressedDepth header",
        )
    _, quant_a, quant_b = _CONFIG_HEADER.unpack(buf[:COMPRESSED_DEPTH_HEADER_SIZE].tobytes())
    values = _png16(buf[COMPRESSED_DEPTH_HEADER_SIZE:])
    if enc == "32fc1":
        return _inverse_depth(values, quant_a, quant_b)
    return units_to_metres(values, depth_scale)


@guard("CompressedImage")
def compressed_to_depth(msg: Any, *, depth_scale: float = 1000.0) -> np.ndarray:
    """Return a C-contiguous (H, W) float32 depth in metres; 0 and NaN are invalid.

    Args:
        msg: A compressedDepth CompressedImage (16UC1 in units of ``1 / depth_scale`` m, or 32FC1 quantized
            inverse depth, see the module docstring), or a plain 16-bit PNG (``"png"``,
            ``"16UC1; png compressed "``) in units of ``1 / depth_scale`` m.
        depth_scale: Units per metre of 16-bit depth (REP 118 millimetres: 1000).
    """
    fmt, buf = _payload(msg)
    if fmt.depth:
        return _compressed_depth(msg, fmt, buf, depth_scale)
    if fmt.codec != "png":
        raise AdapterError(_FIELD_FORMAT, f"{msg.format!r}: JPEG depth is lossy; use compressedDepth or a 16-bit PNG")
    if fmt.encoding is not None and fmt.encoding.lower() not in _DEPTH16_ENCODINGS:
        raise AdapterError(_FIELD_FORMAT, f"{fmt.encoding} is not a depth image (expected 16UC1 or mono16)")
    return units_to_metres(_png16(buf), depth_scale)


def _header(cls: type, stamp_ns: int, frame_id: str) -> Any:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)):
        raise AdapterError("stamp_ns", f"expected integer nanoseconds, got {type(stamp_ns).__name__}")
    # An exact Fraction of seconds: header_for rounds it to the same integer nanoseconds.
    return header_for(cls, Fraction(int(stamp_ns), NS_PER_S), frame_id)


def _encode(img: PILImage.Image, codec: str, *, quality: int = JPEG_QUALITY) -> np.ndarray:
    out = io.BytesIO()
    if codec == "jpeg":
        img.save(out, "JPEG", quality=quality)
    else:
        img.save(out, "PNG", compress_level=PNG_LEVEL)
    return np.frombuffer(out.getvalue(), dtype=np.uint8)


@guard("rgb")
def rgb_to_compressed_image(
    rgb: np.ndarray,
    *,
    format: str = "jpeg",
    stamp_ns: int = 0,
    frame_id: str = "",
    quality: int = JPEG_QUALITY,
    msg_type: Any = None,
) -> Any:
    """Build a CompressedImage as image_transport's ``compressed`` plugin publishes it.

    Args:
        rgb: (H, W, 3) uint8 RGB, or (H, W) uint8 grey (mono8; e.g. a label image, with ``format="png"``).
        format: ``"jpeg"`` or ``"png"``.
        stamp_ns: Header stamp in integer nanoseconds.
        frame_id: Header frame.
        quality: JPEG quality, 1..100.
        msg_type: None (rclpy ``sensor_msgs.msg.CompressedImage``), a CompressedImage class, or a rosbags
            typestore.

    Returns:
        A CompressedImage with format ``"rgb8; <codec> compressed bgr8"`` or ``"mono8; <codec> compressed "``.
    """
    codec = _CODECS.get(format.lower()) if isinstance(format, str) else None
    if codec is None:
        raise AdapterError("format", f"expected 'jpeg' or 'png', got {format!r}")
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) or not 1 <= quality <= 100:
        raise AdapterError("quality", f"expected an integer in [1, 100], got {quality!r}")
    arr = np.asarray(rgb)
    colour = arr.ndim == 3 and arr.shape[2] == 3
    if arr.dtype != np.uint8 or not (colour or arr.ndim == 2) or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise AdapterError("rgb", f"expected non-empty (H, W, 3) or (H, W) uint8, got shape {arr.shape} {arr.dtype}")
    data = _encode(PILImage.fromarray(np.ascontiguousarray(arr)), codec, quality=int(quality))
    # image_transport's strings: colour is encoded from BGR memory ("bgr8"); grey names no target (trailing space).
    fmt = f"rgb8; {codec} compressed bgr8" if colour else f"mono8; {codec} compressed "
    cls = resolve(msg_type, "sensor_msgs/msg/CompressedImage")
    return cls(header=_header(cls, stamp_ns, frame_id), format=fmt, data=bytes_field(cls, data))


@guard("depth")
def depth_to_compressed_depth(
    depth_m: np.ndarray,
    *,
    stamp_ns: int = 0,
    frame_id: str = "",
    depth_scale: float = 1000.0,
    msg_type: Any = None,
) -> Any:
    """Build a 16UC1 compressedDepth CompressedImage (ConfigHeader + 16-bit PNG) from (H, W) metres.

    Depth is rounded to ``1 / depth_scale`` m; invalid depth (non-finite or <= 0) becomes 0; depth beyond
    65535 units raises AdapterError.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or depth.dtype.kind not in "fiu" or depth.shape[0] == 0 or depth.shape[1] == 0:
        raise AdapterError(
            "depth", f"expected a non-empty (H, W) numeric array, got shape {depth.shape} dtype {depth.dtype}"
        )
    units = metres_to_units(depth, depth_scale)
    png = _encode(PILImage.fromarray(units), "png")
    header = np.frombuffer(_CONFIG_HEADER.pack(_INV_DEPTH, 0.0, 0.0), dtype=np.uint8)
    cls = resolve(msg_type, "sensor_msgs/msg/CompressedImage")
    return cls(
        header=_header(cls, stamp_ns, frame_id),
        format="16UC1; compressedDepth",  # read as PNG by every image_transport version
        data=bytes_field(cls, np.concatenate([header, png])),
    )
