"""Tests of msg_adapters/pointcloud.py."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.labels import CLASS_COLORS
from msg_adapters import (
    VOXEL_DTYPE,
    AdapterError,
    array_to_pointcloud2,
    label_rgb,
    make_header,
    pack_rgb,
    pointcloud2_to_array,
    pointcloud2_to_voxels,
    pointcloud2_to_xyz,
    unpack_rgb,
    voxels_to_pointcloud2,
)

RNG = np.random.default_rng(0)
N = 50


def voxels(n: int = N) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xyz = RNG.uniform(-5, 5, (n, 3)).astype(np.float32)
    labels = RNG.integers(1, 12, n).astype(np.uint8)
    p_occ = RNG.uniform(0.5, 1.0, n).astype(np.float32)
    return xyz, labels, p_occ


def test_voxel_cloud_fields_exactly_as_contract(flavour):
    msg = voxels_to_pointcloud2(*voxels(), stamp=1.0, frame_id="map", msg_type=flavour.msg_type)
    assert type(msg) is flavour.cls("sensor_msgs/msg/PointCloud2")
    msg = flavour.wire(msg)
    pf = flavour.cls("sensor_msgs/msg/PointField")
    layout = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    assert layout == [
        ("x", 0, pf.FLOAT32, 1),
        ("y", 4, pf.FLOAT32, 1),
        ("z", 8, pf.FLOAT32, 1),
        ("rgb", 12, pf.FLOAT32, 1),
        ("label", 16, pf.UINT8, 1),
        ("p_occ", 20, pf.FLOAT32, 1),
    ]
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, N, 24, 24 * N)
    assert msg.is_dense and not msg.is_bigendian and msg.header.frame_id == "map"


def test_voxel_round_trip(flavour):
    xyz, labels, p_occ = voxels()
    msg = flavour.wire(voxels_to_pointcloud2(xyz, labels, p_occ, frame_id="map", msg_type=flavour.msg_type))
    xyz2, labels2, p2 = pointcloud2_to_voxels(msg)
    np.testing.assert_array_equal(xyz2, xyz)
    np.testing.assert_array_equal(labels2, labels)
    np.testing.assert_array_equal(p2, p_occ)
    assert xyz2.dtype == np.float32 and labels2.dtype == np.uint8 and p2.dtype == np.float32
    np.testing.assert_array_equal(pointcloud2_to_xyz(msg), xyz)


def test_rgb_is_packed_class_colour(flavour):
    labels = np.arange(0, 13, dtype=np.uint8)  # 0 and 12 are outside 1..11: black
    xyz = np.zeros((13, 3))
    msg = flavour.wire(voxels_to_pointcloud2(xyz, labels, np.ones(13), msg_type=flavour.msg_type))
    rgb = pointcloud2_to_array(msg)["rgb"]
    as_uint32 = rgb.view(np.uint32)
    c = CLASS_COLORS[3]
    assert as_uint32[3] == (int(c[0]) << 16) | (int(c[1]) << 8) | int(c[2])
    np.testing.assert_array_equal(unpack_rgb(rgb)[1:12], CLASS_COLORS[1:12])
    assert as_uint32[0] == 0 and as_uint32[12] == 0


def test_pack_unpack_rgb_bit_exact():
    colors = RNG.integers(0, 256, (1000, 3), dtype=np.uint8)
    np.testing.assert_array_equal(unpack_rgb(pack_rgb(colors)), colors)
    np.testing.assert_array_equal(label_rgb(np.array([2])).view(np.uint32), [(43 << 16) | (160 << 8) | 4])


def test_empty_cloud(flavour):
    msg = flavour.wire(
        voxels_to_pointcloud2(np.zeros((0, 3)), np.zeros(0, np.uint8), np.zeros(0), msg_type=flavour.msg_type)
    )
    assert msg.width == 0 and len(msg.fields) == 6
    xyz, labels, p = pointcloud2_to_voxels(msg)
    assert xyz.shape == (0, 3) and labels.shape == (0,) and p.shape == (0,)


def test_cross_implementation_wire(to_rosbags, to_rclpy, typestore):
    xyz, labels, p_occ = voxels()
    rb = to_rosbags(voxels_to_pointcloud2(xyz, labels, p_occ), "sensor_msgs/msg/PointCloud2")
    np.testing.assert_array_equal(pointcloud2_to_voxels(rb)[1], labels)
    rc = to_rclpy(voxels_to_pointcloud2(xyz, labels, p_occ, msg_type=typestore))
    np.testing.assert_array_equal(pointcloud2_to_voxels(rc)[0], xyz)


def _raw_cloud(flavour, dtype, points, *, height, width, row_pad=0, is_dense=False):
    """A hand-built cloud with arbitrary layout, byte order and row padding."""
    pf = flavour.cls("sensor_msgs/msg/PointField")
    codes = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}
    fields = [
        pf(name=n, offset=dtype.fields[n][1], datatype=codes[dtype.fields[n][0].str[1:]], count=1) for n in dtype.names
    ]
    rows = np.zeros((height, width * dtype.itemsize + row_pad), np.uint8)
    rows[:, : width * dtype.itemsize] = points.reshape(height, width).view(np.uint8).reshape(height, -1)
    data = rows.reshape(-1)
    return flavour.cls("sensor_msgs/msg/PointCloud2")(
        header=make_header(0.0, "lidar", msg_type=flavour.msg_type),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=dtype.fields["x"][0].byteorder == ">",
        point_step=dtype.itemsize,
        row_step=width * dtype.itemsize + row_pad,
        data=data if hasattr(flavour.cls("sensor_msgs/msg/PointCloud2"), "__dataclass_fields__") else data.tobytes(),
        is_dense=is_dense,
    )


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("row_pad", [0, 5])
def test_generic_reader_layout_endianness_padding_nans(flavour, order, row_pad):
    dtype = np.dtype(
        {
            "names": ["intensity", "x", "y", "z", "ring"],
            "formats": [order + "f4", order + "f4", order + "f4", order + "f4", order + "u2"],
            "offsets": [0, 8, 12, 16, 20],
            "itemsize": 32,
        }
    )
    h, w = 3, 4
    pts = np.zeros(h * w, dtype)
    xyz = RNG.normal(size=(h * w, 3)).astype(np.float32)
    xyz[5, 1] = np.nan
    pts["x"], pts["y"], pts["z"] = xyz.T
    pts["ring"] = np.arange(h * w)
    msg = flavour.wire(_raw_cloud(flavour, dtype, pts, height=h, width=w, row_pad=row_pad))
    arr = pointcloud2_to_array(msg)
    assert arr.shape == (h * w,) and arr.dtype["x"].isnative
    np.testing.assert_array_equal(arr["ring"], np.arange(h * w))
    out = pointcloud2_to_xyz(msg)
    np.testing.assert_array_equal(out, np.delete(xyz, 5, axis=0))
    assert pointcloud2_to_xyz(msg, skip_nans=False).shape == (h * w, 3)


def test_array_to_pointcloud2_generic(flavour):
    dtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("ring", ">u2"), ("normal", "<f4", (3,))])
    pts = np.zeros(7, dtype)
    pts["x"] = np.arange(7)
    pts["ring"] = 7
    msg = flavour.wire(array_to_pointcloud2(pts, frame_id="f", msg_type=flavour.msg_type))
    assert [(f.name, f.count) for f in msg.fields][-1] == ("normal", 3)
    back = pointcloud2_to_array(msg)
    np.testing.assert_array_equal(back["x"], np.arange(7))
    np.testing.assert_array_equal(back["ring"], 7)
    assert back["normal"].shape == (7, 3)
    np.testing.assert_array_equal(pointcloud2_to_xyz(msg)[:, 0], np.arange(7))


def test_voxel_dtype_matches_message_layout():
    assert VOXEL_DTYPE.names == ("x", "y", "z", "rgb", "label", "p_occ") and VOXEL_DTYPE.itemsize == 24


# --- bad input -----------------------------------------------------------------------------------------------


def test_missing_field(flavour):
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    msg = array_to_pointcloud2(np.zeros(3, dtype), msg_type=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"PointCloud2\.fields\[p_occ\]: missing \(fields present: x, y, z\)") as e:
        pointcloud2_to_voxels(msg)
    assert e.value.field == "PointCloud2.fields[p_occ]"
    no_z = array_to_pointcloud2(np.zeros(3, [("x", "<f4"), ("y", "<f4")]), msg_type=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"PointCloud2\.fields\[z\]: missing"):
        pointcloud2_to_xyz(no_z)


def test_integer_xyz_rejected(flavour):
    msg = array_to_pointcloud2(np.zeros(3, [("x", "<i4"), ("y", "<i4"), ("z", "<i4")]), msg_type=flavour.msg_type)
    with pytest.raises(AdapterError, match=r"PointCloud2\.fields\[x\]\.datatype: unsupported type"):
        pointcloud2_to_xyz(msg)


def test_bad_data_size(flavour):
    msg = voxels_to_pointcloud2(*voxels(4), msg_type=flavour.msg_type)
    msg.width = 5
    with pytest.raises(AdapterError, match=r"PointCloud2\.row_step: 96 < width\*point_step = 5\*24"):
        pointcloud2_to_array(msg)
    msg.width, msg.row_step = 5, 120
    with pytest.raises(AdapterError, match=r"PointCloud2\.data: 96 bytes, expected row_step\*height = 120\*1 = 120"):
        pointcloud2_to_array(msg)


def test_bad_fields(flavour):
    msg = voxels_to_pointcloud2(*voxels(4), msg_type=flavour.msg_type)
    msg.fields[5].offset = 22
    with pytest.raises(AdapterError, match=r"PointCloud2\.fields\[p_occ\]\.offset: 22 \+ 4 exceeds point_step 24"):
        pointcloud2_to_array(msg)
    msg.fields[5].offset, msg.fields[5].datatype = 20, 9
    with pytest.raises(AdapterError, match=r"PointCloud2\.fields\[p_occ\]\.datatype: unknown datatype 9"):
        pointcloud2_to_array(msg)
    msg.fields[5].datatype, msg.fields[5].name = 7, "x"
    with pytest.raises(AdapterError, match=r"PointCloud2\.fields\[x\]: appears twice"):
        pointcloud2_to_array(msg)
    msg.point_step = 0
    with pytest.raises(AdapterError, match="PointCloud2"):
        pointcloud2_to_array(msg)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros((3, 2)), np.zeros(3, np.uint8), np.zeros(3)), r"xyz: expected \(N, 3\)"),
        ((np.full((3, 3), np.nan), np.zeros(3, np.uint8), np.zeros(3)), "xyz: contains NaN or inf"),
        ((np.zeros((3, 3)), np.zeros(2, np.uint8), np.zeros(3)), r"labels: expected \(3,\) integers"),
        ((np.zeros((3, 3)), np.zeros(3), np.zeros(3)), r"labels: expected \(3,\) integers"),
        ((np.zeros((3, 3)), np.full(3, 300), np.zeros(3)), r"labels: values outside \[0, 255\]"),
        ((np.zeros((3, 3)), np.zeros(3, np.uint8), np.zeros(4)), r"p_occ: expected \(3,\) numbers"),
    ],
)
def test_bad_voxels(flavour, args, match):
    with pytest.raises(AdapterError, match=match):
        voxels_to_pointcloud2(*args, msg_type=flavour.msg_type)


def test_not_a_cloud():
    with pytest.raises(AdapterError, match="PointCloud2"):
        pointcloud2_to_xyz(object())
    with pytest.raises(AdapterError, match="array: expected a 1-D structured array"):
        array_to_pointcloud2(np.zeros((3, 3)))
    with pytest.raises(AdapterError, match=r"array\[b\]: dtype bool has no PointField datatype"):
        array_to_pointcloud2(np.zeros(3, [("b", "?")]))
