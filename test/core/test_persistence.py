"""Map files: save -> load answers identically; truncated or altered files raise MapFormatError."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.mapper import load_map


@pytest.fixture(scope="module")
def saved(mapped_room, tmp_path_factory):
    path = tmp_path_factory.mktemp("maps") / "room.gemocc"
    mapped_room.save(path)
    return path


def test_save_load_identical_queries(mapped_room, saved, scene):
    m2 = load_map(saved)
    assert m2.num_gaussians == mapped_room.num_gaussians and m2.frames == mapped_room.frames
    pts = np.random.default_rng(3).uniform(scene.lo - 0.2, scene.hi + 0.2, (5000, 3))
    a, b = mapped_room.query(pts), m2.query(pts)
    for k in ("state", "label", "p_occ", "label_prob"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    sa, ra = mapped_room.query_box(scene.lo, scene.lo + 1.0, 0.05)
    sb, rb = m2.query_box(scene.lo, scene.lo + 1.0, 0.05)
    assert sa == sb
    np.testing.assert_array_equal(ra.p_occ, rb.p_occ)
    np.testing.assert_array_equal(ra.state, rb.state)
    assert not list(saved.parent.glob("*.tmp"))


def test_truncated_file(saved, tmp_path):
    data = saved.read_bytes()
    for cut in (10, len(data) // 2, len(data) - 30):
        p = tmp_path / f"cut{cut}.gemocc"
        p.write_bytes(data[:cut])
        with pytest.raises(MapFormatError):
            load_map(p)


def test_tampered_file(tmp_path):
    p = tmp_path / "t.gemocc"
    write_map_file(p, {"config": {}}, {"a": np.arange(1000, dtype=np.float64)})
    data = bytearray(p.read_bytes())
    i = data.find(np.arange(1000, dtype=np.float64)[500:501].tobytes())
    data[i] ^= 0x01  # flip one bit of one stored value; the zip itself stays readable
    p.write_bytes(bytes(data))
    with pytest.raises(MapFormatError):  # the zip CRC already notices
        read_map_file(p)
    # A re-packed file with an altered array but the original header: our own checksum notices.
    write_map_file(p, {"config": {}}, {"a": np.arange(1000, dtype=np.float64)})
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["a"][500] += 1.0
    with open(p, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(MapFormatError, match="checksum"):
        read_map_file(p)


def test_wrong_version_and_missing_file(tmp_path):
    p = tmp_path / "v.gemocc"
    write_map_file(p, {"version": 99}, {"a": np.zeros(3)})
    with pytest.raises(MapFormatError, match="version"):
        read_map_file(p)
    with pytest.raises(MapFormatError, match="no such"):
        load_map(tmp_path / "absent.gemocc")
    (tmp_path / "junk.gemocc").write_bytes(b"not a map at all")
    with pytest.raises(MapFormatError):
        load_map(tmp_path / "junk.gemocc")
