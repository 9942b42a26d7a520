"""Tests of msg_adapters/image.py."""

from __future__ import annotations

import array

import numpy as np
import pytest

from msg_adapters import (
    AdapterError,
    depth_to_image,
    image_to_depth,
    image_to_labels,
    image_to_ndarray,
    image_to_rgb,
    make_header,
    ndarray_to_image,
    stamp_to_ns,
)

RNG = np.random.default_rng(0)
H, W = 5, 7


def rgb_image() -> np.ndarray:
    return RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)


def raw_image(cls, encoding, data, *, height=H, width=W, step, is_bigendian=0, flavour=None):
    """Hand-built Image of the given flavour (data as numpy for rosbags, bytes for rclpy)."""
    header = make_header(1.0, "cam", msg_type=flavour)
    payload = np.frombuffer(data, np.uint8).copy() if hasattr(cls, "__dataclass_fields__") else data
    return cls(
        header=header,
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=is_bigendian,
        step=step,
        data=payload,
    )


@pytest.mark.parametrize(
    ("encoding", "dtype", "channels"),
    [
        ("rgb8", np.uint8, 3),
        ("bgr8", np.uint8, 3),
        ("rgba8", np.uint8, 4),
        ("bgra8", np.uint8, 4),
        ("mono8", np.uint8, 1),
        ("8UC1", np.uint8, 1),
        ("mono16", np.uint16, 1),
        ("16UC1", np.uint16, 1),
        ("32FC1", np.float32, 1),
        ("64FC1", np.float64, 1),
        ("16SC1", np.int16, 1),
    ],
)
def test_ndarray_round_trip_through_wire(flavour, encoding, dtype, channels):
    shape = (H, W) if channels == 1 else (H, W, channels)
    if np.dtype(dtype).kind == "f":
        arr = RNG.normal(size=shape).astype(dtype)
    else:
        info = np.iinfo(dtype)
        arr = RNG.integers(info.min, info.max, shape, dtype=dtype, endpoint=True)
    msg = ndarray_to_image(arr, encoding, stamp=3.5, frame_id="cam", msg_type=flavour.msg_type)
    assert type(msg) is flavour.cls("sensor_msgs/msg/Image")
    assert (msg.height, msg.width, msg.encoding, msg.step) == (H, W, encoding, W * channels * np.dtype(dtype).itemsize)
    back = flavour.wire(msg)
    assert stamp_to_ns(back.header.stamp) == 3_500_000_000 and back.header.frame_id == "cam"
    out = image_to_ndarray(back)
    assert out.dtype == dtype and out.shape == shape
    np.testing.assert_array_equal(out, arr)


def test_rclpy_data_is_array_of_bytes():
    msg = ndarray_to_image(rgb_image(), "rgb8")
    # An array.array('B') is what the generated setter stores as is (no per-element conversion).
    assert isinstance(msg.data, array.array) and msg.data.typecode == "B"


def test_cross_implementation_wire(to_rosbags, to_rclpy, typestore):
    rgb = rgb_image()
    rb = to_rosbags(ndarray_to_image(rgb, "bgr8"), "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(image_to_rgb(rb), rgb[:, :, ::-1])
    rc = to_rclpy(ndarray_to_image(rgb, "rgb8", msg_type=typestore))
    np.testing.assert_array_equal(image_to_rgb(rc), rgb)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC1"])
def test_image_to_rgb(flavour, encoding):
    rgb = rgb_image()
    src = {
        "rgb8": rgb,
        "bgr8": rgb[:, :, ::-1],
        "rgba8": np.dstack([rgb, np.full((H, W), 9, np.uint8)]),
        "bgra8": np.dstack([rgb[:, :, ::-1], np.full((H, W), 9, np.uint8)]),
        "mono8": rgb[:, :, 0],
        "8UC1": rgb[:, :, 0],
    }[encoding]
    out = image_to_rgb(flavour.wire(ndarray_to_image(src, encoding, msg_type=flavour.msg_type)))
    expect = np.repeat(rgb[:, :, :1], 3, axis=2) if src.ndim == 2 else rgb
    assert out.dtype == np.uint8 and out.shape == (H, W, 3) and out.flags.c_contiguous
    np.testing.assert_array_equal(out, expect)


def test_rgb8_is_zero_copy_unless_asked(flavour):
    msg = ndarray_to_image(rgb_image(), "rgb8", msg_type=flavour.msg_type)
    view = image_to_rgb(msg)
    assert np.shares_memory(view, np.frombuffer(msg.data, np.uint8))
    owned = image_to_rgb(msg, copy=True)
    assert not np.shares_memory(owned, np.frombuffer(msg.data, np.uint8)) and owned.flags.writeable


@pytest.mark.parametrize("pad", [1, 3, 64])
def test_row_padding(flavour, pad):
    rgb = rgb_image()
    step = W * 3 + pad
    padded = np.full((H, step), 0xEE, np.uint8)
    padded[:, : W * 3] = rgb.reshape(H, -1)
    msg = raw_image(flavour.cls("sensor_msgs/msg/Image"), "rgb8", padded.tobytes(), step=step, flavour=flavour.msg_type)
    out = image_to_rgb(flavour.wire(msg))
    np.testing.assert_array_equal(out, rgb)
    assert out.flags.c_contiguous


@pytest.mark.parametrize("pad", [0, 1, 6])
def test_16uc1_depth_mm_with_padding_and_big_endian(flavour, pad):
    mm = RNG.integers(0, 10_000, (H, W), dtype=np.uint16)
    mm[0, 0] = 0  # invalid stays 0
    mm[0, 1] = 1000
    for big in (0, 1):
        step = W * 2 + pad
        rows = np.zeros((H, step), np.uint8)
        rows[:, : W * 2] = mm.astype(">u2" if big else "<u2").view(np.uint8).reshape(H, -1)
        cls = flavour.cls("sensor_msgs/msg/Image")
        msg = raw_image(cls, "16UC1", rows.tobytes(), step=step, is_bigendian=big, flavour=flavour.msg_type)
        depth = image_to_depth(flavour.wire(msg))
        assert depth.dtype == np.float32 and depth.shape == (H, W) and depth.flags.c_contiguous
        assert depth[0, 0] == 0.0 and depth[0, 1] == 1.0
        np.testing.assert_allclose(depth, mm / 1000.0, rtol=1e-6)
        np.testing.assert_array_equal(image_to_ndarray(msg), mm)


def test_32fc1_depth_nan_preserved_and_big_endian(flavour):
    d = RNG.uniform(0.2, 8.0, (H, W)).astype(np.float32)
    d[1, 1], d[2, 2] = np.nan, 0.0
    msg = ndarray_to_image(d, "32FC1", msg_type=flavour.msg_type)
    out = image_to_depth(flavour.wire(msg))
    np.testing.assert_array_equal(out, d)  # NaN compare equal positionally here
    cls = flavour.cls("sensor_msgs/msg/Image")
    big = raw_image(cls, "32FC1", d.astype(">f4").tobytes(), step=W * 4, is_bigendian=1, flavour=flavour.msg_type)
    out = image_to_depth(big)
    assert out.dtype == np.float32 and out.dtype.isnative
    np.testing.assert_array_equal(out, d)


def test_depth_to_image_16uc1(flavour):
    d = np.array([[0.0, np.nan, 1.0], [2.0004, 0.0015, -1.0]], np.float32)
    msg = flavour.wire(depth_to_image(d, encoding="16UC1", msg_type=flavour.msg_type))
    assert msg.encoding == "16UC1"
    np.testing.assert_array_equal(image_to_ndarray(msg), [[0, 0, 1000], [2000, 2, 0]])
    with pytest.raises(AdapterError, match=r"depth: .*exceeds the 16UC1 range"):
        depth_to_image(np.full((2, 2), 70.0), encoding="16UC1", msg_type=flavour.msg_type)


def test_labels(flavour):
    lab = RNG.integers(0, 12, (H, W), dtype=np.uint8)
    lab[0, 0] = 255
    for enc in ("mono8", "8UC1"):
        out = image_to_labels(flavour.wire(ndarray_to_image(lab, enc, msg_type=flavour.msg_type)))
        assert out.dtype == np.uint8
        np.testing.assert_array_equal(out, lab)


def test_casts_checked():
    ok = ndarray_to_image(np.array([[1, 2]], np.int64), "mono8")
    np.testing.assert_array_equal(image_to_labels(ok), [[1, 2]])
    np.testing.assert_array_equal(image_to_depth(ndarray_to_image(np.ones((2, 2)), "32FC1")), np.ones((2, 2)))
    with pytest.raises(AdapterError, match=r"array: values outside \[0, 255\] for mono8"):
        ndarray_to_image(np.array([[256]]), "mono8")
    with pytest.raises(AdapterError, match="array: dtype float64 cannot be stored as 16UC1"):
        ndarray_to_image(np.ones((2, 2)), "16UC1")


# --- bad input -----------------------------------------------------------------------------------------------


def test_bad_data_size(flavour):
    cls = flavour.cls("sensor_msgs/msg/Image")
    msg = raw_image(cls, "rgb8", bytes(W * 3 * H - 1), step=W * 3, flavour=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"Image\.data: 104 bytes, expected step\*height = 21\*5 = 105") as e:
        image_to_rgb(msg)
    assert e.value.field == "Image.data"


def test_bad_step(flavour):
    cls = flavour.cls("sensor_msgs/msg/Image")
    msg = raw_image(cls, "rgb8", bytes(20 * H), step=20, flavour=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"Image\.step: 20 is less than width\*bytes_per_pixel"):
        image_to_rgb(msg)


def test_unknown_encoding(flavour):
    cls = flavour.cls("sensor_msgs/msg/Image")
    msg = raw_image(cls, "yuv422", bytes(W * 2 * H), step=W * 2, flavour=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"Image\.encoding: unsupported encoding 'yuv422'"):
        image_to_ndarray(msg)
    with pytest.raises(AdapterError, match=r"Image\.encoding"):
        ndarray_to_image(np.zeros((2, 2), np.uint8), "jpeg")


def test_wrong_kind_of_image(flavour):
    depth = ndarray_to_image(np.zeros((2, 2), np.float32), "32FC1", msg_type=flavour.msg_type)
    rgb = ndarray_to_image(np.zeros((2, 2, 3), np.uint8), "rgb8", msg_type=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"Image\.encoding: 32FC1 is not a colour image"):
        image_to_rgb(depth)
    with pytest.raises(AdapterError, match=r"Image\.encoding: rgb8 is not a depth image"):
        image_to_depth(rgb)
    with pytest.raises(AdapterError, match=r"Image\.encoding: rgb8 is not a label image"):
        image_to_labels(rgb)


def test_empty_and_bad_shapes(flavour):
    cls = flavour.cls("sensor_msgs/msg/Image")
    with pytest.raises(AdapterError, match=r"Image\.height/width: empty image"):
        image_to_rgb(raw_image(cls, "rgb8", b"", height=0, width=0, step=0, flavour=flavour.msg_type))
    with pytest.raises(AdapterError, match=r"array: shape \(2, 2\) does not fit rgb8"):
        ndarray_to_image(np.zeros((2, 2), np.uint8), "rgb8", msg_type=flavour.msg_type)


def test_not_an_image():
    with pytest.raises(AdapterError, match="Image: cannot convert"):
        image_to_rgb(object())
