"""Tests of msg_adapters/compressed.py: CompressedImage colour, labels and compressedDepth, and the real Humble MCAP."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image as PILImage

from gem_occ_ros.bag.reader import BagReader
from msg_adapters import (
    AdapterError,
    CompressedFormat,
    depth_to_compressed_depth,
    image_to_depth,
    image_to_labels,
    image_to_rgb,
    is_compressed,
    ndarray_to_image,
    parse_format,
    rgb_to_compressed_image,
    stamp_to_ns,
)
from msg_adapters.compressed import COMPRESSED_DEPTH_HEADER_SIZE

RNG = np.random.default_rng(7)
H, W = 48, 64
HUMBLE_MCAP = Path(
    "rerun_rosbag2_humble_mcap/crates/store/re_data_loader/tests/assets/rosbag2_2025_09_10-13_03_56_0.mcap"
)


def smooth_rgb() -> np.ndarray:
    """A smooth colour image (gradients), on which JPEG's error stays small."""
    y, x = np.mgrid[0:H, 0:W]
    return np.stack([x * 255 // (W - 1), y * 255 // (H - 1), (x + y) * 255 // (W + H - 2)], axis=-1).astype(np.uint8)


def compressed(flavour, fmt: str, data: bytes):
    """Hand-built CompressedImage of the given flavour (data as numpy for rosbags, bytes for rclpy)."""
    cls = flavour.cls("sensor_msgs/msg/CompressedImage")
    payload = np.frombuffer(data, np.uint8).copy() if flavour.name == "rosbags" else data
    stamp = flavour.cls("builtin_interfaces/msg/Time")(sec=1, nanosec=2)
    header = flavour.cls("std_msgs/msg/Header")(stamp=stamp, frame_id="cam")
    return cls(header=header, format=fmt, data=payload)


def encoded(arr: np.ndarray, codec: str, **kw) -> bytes:
    out = io.BytesIO()
    PILImage.fromarray(arr).save(out, codec.upper(), **kw)
    return out.getvalue()


def depth_header(quant_a: float = 0.0, quant_b: float = 0.0) -> bytes:
    return struct.pack("<iff", 0, quant_a, quant_b)


# --- format strings -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fmt", "want"),
    [
        ("jpeg", CompressedFormat(None, "jpeg", False)),
        ("PNG", CompressedFormat(None, "png", False)),
        ("rgb8; jpeg compressed bgr8", CompressedFormat("rgb8", "jpeg", False)),
        ("bgr8; png compressed bgr8", CompressedFormat("bgr8", "png", False)),
        ("mono8; png compressed mono8", CompressedFormat("mono8", "png", False)),
        ("mono8; png compressed ", CompressedFormat("mono8", "png", False)),
        ("16UC1; compressedDepth", CompressedFormat("16UC1", "png", True)),
        ("32FC1; compressedDepth png", CompressedFormat("32FC1", "png", True)),
        ("16UC1; compressedDepth rvl", CompressedFormat("16UC1", "rvl", True)),
    ],
)
def test_parse_format(fmt, want):
    assert parse_format(fmt) == want


@pytest.mark.parametrize("fmt", ["", "tiff", "rgb8; tiff compressed bgr8", "16UC1; compressedDepth zstd", 7])
def test_parse_format_unknown(fmt):
    with pytest.raises(AdapterError) as e:
        parse_format(fmt)
    assert e.value.field == "CompressedImage.format"


def test_is_compressed(flavour):
    assert is_compressed(rgb_to_compressed_image(smooth_rgb(), msg_type=flavour.msg_type))
    assert not is_compressed(ndarray_to_image(smooth_rgb(), "rgb8", msg_type=flavour.msg_type))


# --- colour -------------------------------------------------------------------------------------------------------


def test_png_round_trip_exact(flavour):
    rgb = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
    msg = rgb_to_compressed_image(rgb, format="png", stamp_ns=3_500_000_001, frame_id="cam", msg_type=flavour.msg_type)
    assert type(msg) is flavour.cls("sensor_msgs/msg/CompressedImage")
    assert msg.format == "rgb8; png compressed bgr8"
    back = flavour.wire(msg)
    assert stamp_to_ns(back.header.stamp) == 3_500_000_001 and back.header.frame_id == "cam"
    out = image_to_rgb(back)
    assert out.dtype == np.uint8 and out.shape == (H, W, 3) and out.flags.c_contiguous
    np.testing.assert_array_equal(out, rgb)


def test_jpeg_round_trip_within_tolerance(flavour):
    rgb = smooth_rgb()
    msg = rgb_to_compressed_image(rgb, msg_type=flavour.msg_type)
    assert msg.format == "rgb8; jpeg compressed bgr8"
    assert bytes(msg.data[:3]) == b"\xff\xd8\xff"
    out = image_to_rgb(flavour.wire(msg))
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    err = np.abs(out.astype(int) - rgb)
    assert err.mean() < 2.0 and err.max() <= 16
    # Lower quality is smaller and further off: the option reaches the encoder.
    low = rgb_to_compressed_image(rgb, quality=10, msg_type=flavour.msg_type)
    assert len(low.data) < len(msg.data)
    assert np.abs(image_to_rgb(low).astype(int) - rgb).mean() > err.mean()


def test_plain_formats_and_colour_order(flavour):
    """A JPEG / PNG decodes to its own RGB whatever the format's target (bgr8 names OpenCV's memory order)."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0] = 200  # pure red: a channel swap would give blue
    for fmt in ("png", "bgr8; png compressed bgr8", "rgb8; png compressed bgr8"):
        np.testing.assert_array_equal(image_to_rgb(compressed(flavour, fmt, encoded(rgb, "png"))), rgb)
    for fmt in ("jpeg", "bgr8; jpeg compressed bgr8"):
        out = image_to_rgb(compressed(flavour, fmt, encoded(rgb, "jpeg", quality=95)))
        assert np.abs(out.astype(int) - rgb).max() <= 3


def test_grey_and_alpha_to_rgb(flavour):
    grey = RNG.integers(0, 256, (H, W), dtype=np.uint8)
    out = image_to_rgb(compressed(flavour, "mono8; png compressed ", encoded(grey, "png")))
    np.testing.assert_array_equal(out, np.repeat(grey[..., None], 3, axis=2))
    rgba = RNG.integers(0, 256, (H, W, 4), dtype=np.uint8)
    np.testing.assert_array_equal(image_to_rgb(compressed(flavour, "png", encoded(rgba, "png"))), rgba[..., :3])


def test_copy_gives_writable(flavour):
    msg = rgb_to_compressed_image(smooth_rgb(), format="png", msg_type=flavour.msg_type)
    out = image_to_rgb(msg, copy=True)
    assert out.flags.writeable and out.flags.owndata


# --- labels -------------------------------------------------------------------------------------------------------


def test_label_png_round_trip(flavour):
    labels = RNG.integers(0, 12, (H, W), dtype=np.uint8)
    labels[0, :3] = 255
    msg = rgb_to_compressed_image(labels, format="png", msg_type=flavour.msg_type)
    assert msg.format == "mono8; png compressed "
    out = image_to_labels(flavour.wire(msg))
    assert out.dtype == np.uint8 and out.shape == (H, W)
    np.testing.assert_array_equal(out, labels)
    np.testing.assert_array_equal(image_to_labels(compressed(flavour, "png", encoded(labels, "png"))), labels)


@pytest.mark.parametrize(
    ("fmt", "codec", "arr", "field", "words"),
    [
        ("mono8; jpeg compressed ", "jpeg", "grey", "CompressedImage.format", "lossy"),
        ("jpeg", "jpeg", "grey", "CompressedImage.format", "lossy"),
        ("rgb8; png compressed bgr8", "png", "rgb", "CompressedImage.format", "not a label image"),
        ("png", "png", "rgb", "CompressedImage.data", "mode RGB"),
        ("16UC1; compressedDepth", "png", "grey", "CompressedImage.format", "compressedDepth"),
    ],
)
def test_bad_labels(flavour, fmt, codec, arr, field, words):
    img = RNG.integers(0, 12, (H, W) if arr == "grey" else (H, W, 3), dtype=np.uint8)
    with pytest.raises(AdapterError) as e:
        image_to_labels(compressed(flavour, fmt, encoded(img, codec)))
    assert e.value.field == field and words in e.value.problem, e.value


# --- depth --------------------------------------------------------------------------------------------------------


def depth_metres() -> np.ndarray:
    d = RNG.uniform(0.2, 9.0, (H, W))
    d[0, 0], d[0, 1], d[0, 2] = 0.0, np.nan, np.inf
    return d


def test_compressed_depth_round_trip_exact_mm(flavour):
    d = depth_metres()
    msg = depth_to_compressed_depth(d, stamp_ns=42, frame_id="depth", msg_type=flavour.msg_type)
    assert msg.format == "16UC1; compressedDepth"
    back = flavour.wire(msg)
    raw = np.frombuffer(bytes(back.data), np.uint8)
    assert struct.unpack_from("<iff", raw) == (0, 0.0, 0.0)
    mm = np.asarray(PILImage.open(io.BytesIO(raw[COMPRESSED_DEPTH_HEADER_SIZE:].tobytes())))
    want_mm = np.where(np.isfinite(d) & (d > 0), np.rint(np.nan_to_num(d, posinf=0) * 1000), 0).astype(np.uint16)
    np.testing.assert_array_equal(mm, want_mm)  # the PNG holds exactly the rounded millimetres
    out = image_to_depth(back)
    assert out.dtype == np.float32 and out.shape == (H, W) and stamp_to_ns(back.header.stamp) == 42
    np.testing.assert_array_equal(out, want_mm / np.float32(1000))
    assert (out[0, :3] == 0).all()  # invalid depth is 0
    # The same bytes as a raw 16UC1 Image give the same metres.
    raw_img = ndarray_to_image(want_mm, "16UC1", msg_type=flavour.msg_type)
    np.testing.assert_array_equal(image_to_depth(raw_img), out)


def test_depth_scale(flavour):
    d = np.full((H, W), 2.5)
    msg = depth_to_compressed_depth(d, depth_scale=4000.0, msg_type=flavour.msg_type)
    np.testing.assert_array_equal(image_to_depth(msg, depth_scale=4000.0), np.float32(2.5))
    np.testing.assert_array_equal(image_to_depth(msg), np.float32(10.0))  # read as mm: four times further
    raw = ndarray_to_image(np.full((H, W), 2500, np.uint16), "16UC1", msg_type=flavour.msg_type)
    np.testing.assert_array_equal(image_to_depth(raw, depth_scale=100.0), np.float32(25.0))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(AdapterError) as e:
            image_to_depth(msg, depth_scale=bad)
        assert e.value.field == "depth_scale"
        with pytest.raises(AdapterError) as e:
            image_to_depth(raw, depth_scale=bad)
        assert e.value.field == "depth_scale"


def test_compressed_depth_32fc1_inverse_depth(flavour):
    """32FC1 compressedDepth: depth = depthParam[0] / (value - depthParam[1]), value 0 invalid (NaN)."""
    quant_a, quant_b = 100.0 * 101.0, 1.0 - 100.0 * 101.0 / 10.0  # image_transport's formula for Z0=100, max 10 m
    values = RNG.integers(1, 65536, (H, W), dtype=np.uint16)
    values[0, 0] = 0
    data = depth_header(quant_a, quant_b) + encoded(values, "png")
    for fmt in ("32FC1; compressedDepth", "32FC1; compressedDepth png"):
        out = image_to_depth(compressed(flavour, fmt, data))
        assert out.dtype == np.float32 and out.shape == (H, W)
        want = np.float32(quant_a) / (values.astype(np.float32) - np.float32(quant_b))
        assert np.isnan(out[0, 0])
        np.testing.assert_array_equal(out.reshape(-1)[1:], want.reshape(-1)[1:])
    # A hand-checked pixel: value 2020 with A = 10100, B = -1009 is 10100 / 3029 m.
    one = np.full((1, 1), 2020, np.uint16)
    out = image_to_depth(
        compressed(flavour, "32FC1; compressedDepth", depth_header(10100.0, -1009.0) + encoded(one, "png"))
    )
    assert out[0, 0] == pytest.approx(10100 / 3029, rel=1e-6)


def test_plain_16bit_png_depth(flavour):
    mm = RNG.integers(0, 65536, (H, W), dtype=np.uint16)
    for fmt in ("png", "16UC1; png compressed "):
        out = image_to_depth(compressed(flavour, fmt, encoded(mm, "png")))
        np.testing.assert_array_equal(out, mm / np.float32(1000))


@pytest.mark.parametrize(
    ("fmt", "data", "field", "words"),
    [
        ("16UC1; compressedDepth", b"\x00" * 5, "CompressedImage.data", "12-byte"),
        ("16UC1; compressedDepth", "png-only", "CompressedImage.data", "header is missing"),
        ("16UC1; compressedDepth", "header-only", "CompressedImage.data", "too short"),
        ("16UC1; compressedDepth", "truncated", "CompressedImage.data", "cannot decode"),
        ("16UC1; compressedDepth", "8bit", "CompressedImage.data", "16-bit"),
        ("16UC1; compressedDepth rvl", "good", "CompressedImage.format", "RVL"),
        ("rgb8; compressedDepth", "good", "CompressedImage.format", "expected 16UC1 or 32FC1"),
        ("16UC1; compressedDepth lz4", "good", "CompressedImage.format", "unknown format"),
        ("jpeg", "good", "CompressedImage.format", "lossy"),
        ("32FC1; compressedDepth", "bad-params", "CompressedImage.data", "not finite"),
    ],
)
def test_bad_depth(flavour, fmt, data, field, words):
    mm = RNG.integers(0, 65536, (H, W), dtype=np.uint16)
    png = encoded(mm, "png")
    payload = {
        "png-only": png,
        "header-only": depth_header(),
        "truncated": depth_header() + png[: len(png) // 2],
        "8bit": depth_header() + encoded(mm.astype(np.uint8), "png"),
        "good": depth_header() + png,
        "bad-params": depth_header(float("nan"), 0.0) + png,
    }.get(data, data)
    with pytest.raises(AdapterError) as e:
        image_to_depth(compressed(flavour, fmt, payload))
    assert e.value.field == field and words in e.value.problem, e.value


# --- bad colour input and builders --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fmt", "data", "field", "words"),
    [
        ("jpeg", "truncated-jpeg", "CompressedImage.data", "cannot decode"),
        ("png", "truncated-png", "CompressedImage.data", "cannot decode"),
        ("jpeg", b"\xff\xd8", "CompressedImage.data", "too short"),
        ("jpeg", "png", "CompressedImage.data", "is a png image"),
        ("png", b"GIF89a" + b"\x00" * 20, "CompressedImage.data", "neither JPEG nor PNG"),
        ("tiff", "png", "CompressedImage.format", "unknown format"),
        ("webp", "png", "CompressedImage.format", "unknown format"),
        ("16UC1; compressedDepth", "png", "CompressedImage.format", "not a colour image"),
        ("png", "png16", "CompressedImage.data", "mode I;16"),
    ],
)
def test_bad_colour(flavour, fmt, data, field, words):
    rgb = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
    jpg, png = encoded(rgb, "jpeg"), encoded(rgb, "png")
    payload = {
        "truncated-jpeg": jpg[: len(jpg) // 2],
        "truncated-png": png[: len(png) // 2],
        "png": png,
        "png16": encoded(np.zeros((H, W), np.uint16), "png"),
    }.get(data, data)
    with pytest.raises(AdapterError) as e:
        image_to_rgb(compressed(flavour, fmt, payload))
    assert e.value.field == field and words in e.value.problem, e.value


def test_bad_data_field(typestore):
    msg = rgb_to_compressed_image(smooth_rgb(), msg_type=typestore)
    msg.data = np.zeros(4, np.float32)
    with pytest.raises(AdapterError) as e:
        image_to_rgb(msg)
    assert e.value.field == "CompressedImage.data"


@pytest.mark.parametrize(
    ("arr", "kw", "field"),
    [
        (np.zeros((H, W, 3), np.uint16), {}, "rgb"),
        (np.zeros((H, W, 4), np.uint8), {}, "rgb"),
        (np.zeros((0, W, 3), np.uint8), {}, "rgb"),
        (np.zeros((H, W, 3), np.uint8), {"format": "tiff"}, "format"),
        (np.zeros((H, W, 3), np.uint8), {"quality": 0}, "quality"),
        (np.zeros((H, W, 3), np.uint8), {"quality": 90.5}, "quality"),
        (np.zeros((H, W, 3), np.uint8), {"stamp_ns": 1.5}, "stamp_ns"),
    ],
)
def test_bad_rgb_builder(typestore, arr, kw, field):
    with pytest.raises(AdapterError) as e:
        rgb_to_compressed_image(arr, msg_type=typestore, **kw)
    assert e.value.field == field


@pytest.mark.parametrize(
    ("depth", "kw", "field"),
    [
        (np.zeros((H, W, 1)), {}, "depth"),
        (np.zeros((H, W), bool), {}, "depth"),
        (np.full((H, W), 70.0), {}, "depth"),  # beyond 65.535 m in mm
        (np.ones((H, W)), {"depth_scale": 0}, "depth_scale"),
    ],
)
def test_bad_depth_builder(typestore, depth, kw, field):
    with pytest.raises(AdapterError) as e:
        depth_to_compressed_depth(depth, msg_type=typestore, **kw)
    assert e.value.field == field


def test_cross_flavour_wire(typestore, to_rosbags, to_rclpy):
    rgb = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
    rc = rgb_to_compressed_image(rgb, format="png", stamp_ns=9)
    np.testing.assert_array_equal(image_to_rgb(to_rosbags(rc, "sensor_msgs/msg/CompressedImage")), rgb)
    rb = depth_to_compressed_depth(depth_metres(), msg_type=typestore)
    np.testing.assert_array_equal(image_to_depth(to_rclpy(rb)), image_to_depth(rb))


# --- the real Humble MCAP -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def humble(realdata):
    path = realdata / HUMBLE_MCAP
    if not path.is_file():
        pytest.skip(f"real data incomplete: {path} is absent")
    out: dict[str, list] = {}
    with BagReader(path) as reader:
        images = [t for t, info in reader.topics.items() if info.msgtype.startswith("sensor_msgs/msg/")]
        for raw, msg in reader.messages(topics=[*images, "/camera_info"]):
            out.setdefault(raw.msgtype, []).append((raw.topic, msg))
    return out


def test_humble_compressed_image(humble, to_rclpy):
    (topic, msg), *_ = humble["sensor_msgs/msg/CompressedImage"]
    assert topic == "/compressed_image" and msg.format == "jpeg" and is_compressed(msg)
    rgb = image_to_rgb(msg)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8 and rgb.flags.c_contiguous
    # The raw /image of the same stamp is a different synthetic picture (independent noise), so the check is
    # against it only in geometry and header; the content is checked against Pillow's own decode.
    (_, raw), *_ = humble["sensor_msgs/msg/Image"]
    assert stamp_to_ns(raw.header.stamp) == stamp_to_ns(msg.header.stamp)
    assert raw.header.frame_id == msg.header.frame_id == "base_link"
    assert image_to_rgb(raw).shape == rgb.shape
    (_, info), *_ = humble["sensor_msgs/msg/CameraInfo"]
    assert (info.width, info.height) == (640, 480)
    with PILImage.open(io.BytesIO(msg.data.tobytes())) as img:
        assert img.format == "JPEG" and img.mode == "RGB"
        np.testing.assert_array_equal(rgb, np.asarray(img))
    # Colour noise around mid-grey: three distinct channels, none empty or saturated.
    means = rgb.reshape(-1, 3).mean(axis=0)
    assert np.all(np.abs(means - 127.5) < 5) and rgb.std() > 30
    assert not np.array_equal(rgb[..., 0], rgb[..., 1]) and not np.array_equal(rgb[..., 1], rgb[..., 2])
    # rclpy's copy of the same message decodes to the same pixels; labels refuse it (JPEG is lossy).
    np.testing.assert_array_equal(image_to_rgb(to_rclpy(msg)), rgb)
    with pytest.raises(AdapterError, match="lossy"):
        image_to_labels(msg)


def test_humble_reencoded_round_trip(humble, typestore):
    """The bag's raw /image through the builders: PNG back exactly, JPEG with its luma kept."""
    (_, raw), *_ = humble["sensor_msgs/msg/Image"]
    rgb = image_to_rgb(raw)
    png = rgb_to_compressed_image(rgb, format="png", stamp_ns=stamp_to_ns(raw.header.stamp), msg_type=typestore)
    back = typestore.deserialize_cdr(typestore.serialize_cdr(png, png.__msgtype__), png.__msgtype__)
    np.testing.assert_array_equal(image_to_rgb(back), rgb)
    # Uniform noise is JPEG's worst case: chroma subsampling averages the colour away, but luma is kept, and a
    # BGR/RGB swap would move it (R and B weigh 0.299 and 0.114).
    out = image_to_rgb(rgb_to_compressed_image(rgb, quality=95, msg_type=typestore))

    def luma(a: np.ndarray) -> np.ndarray:
        return a.astype(np.float64) @ [0.299, 0.587, 0.114]

    err = np.abs(luma(out) - luma(rgb)).mean()
    assert err < 4 and np.abs(luma(out) - luma(rgb[..., ::-1])).mean() > 4 * err
