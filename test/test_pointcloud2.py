"""PointCloud2 converter: odd layouts built independently of our writer, and round trips."""

import array

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from partmotion_ros.pointcloud2 import (
    DATATYPES,
    CloudFormatError,
    create_cloud,
    read_field,
    read_xyz,
    structured,
)


def raw_cloud(
    columns: dict, offsets: dict, point_step: int, height: int, width: int, bigendian: bool, row_pad: int = 0
) -> PointCloud2:
    """Pack columns by hand at the given offsets (independent of create_cloud)."""
    order = ">" if bigendian else "<"
    rev = {np.dtype(v): k for k, v in DATATYPES.items()}
    names = list(columns)
    dtype = np.dtype(
        {
            "names": names,
            "formats": [columns[n].dtype.newbyteorder(order) for n in names],
            "offsets": [offsets[n] for n in names],
            "itemsize": point_step,
        }
    )
    rows = np.zeros((height, width), dtype=dtype)
    for n in names:
        rows[n] = columns[n].reshape(height, width)
    data = b"".join(rows[r].tobytes() + b"\xab" * row_pad for r in range(height))
    msg = PointCloud2(
        height=height,
        width=width,
        point_step=point_step,
        row_step=point_step * width + row_pad,
        is_bigendian=bigendian,
        is_dense=False,
    )
    msg.fields = [
        PointField(name=n, offset=offsets[n], datatype=rev[np.dtype(columns[n].dtype.type)], count=1)
        for n in names
    ]
    msg.data = data
    return msg


scalar_types = st.sampled_from(
    [np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32, np.float32, np.float64]
)


@settings(max_examples=60, deadline=None)
@given(
    xyz_type=st.sampled_from([np.float32, np.float64]),
    extra_types=st.lists(scalar_types, max_size=4),
    pads=st.lists(st.integers(0, 7), min_size=8, max_size=8),
    height=st.integers(1, 4),
    width=st.integers(1, 9),
    bigendian=st.booleans(),
    row_pad=st.integers(0, 5),
    shuffle=st.randoms(use_true_random=False),
    nan_rate=st.sampled_from([0.0, 0.3]),
)
def test_reader_on_arbitrary_layouts(
    xyz_type, extra_types, pads, height, width, bigendian, row_pad, shuffle, nan_rate
):
    n = height * width
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3)).astype(xyz_type)
    nan_rows = rng.random(n) < nan_rate
    pts[nan_rows, rng.integers(0, 3, size=nan_rows.sum())] = np.nan
    columns = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    for i, t in enumerate(extra_types):
        info = np.iinfo(t) if np.dtype(t).kind in "iu" else None
        columns[f"f{i}"] = (
            rng.integers(info.min, info.max, size=n, endpoint=True).astype(t)
            if info
            else rng.normal(size=n).astype(t)
        )
    order = list(columns)
    shuffle.shuffle(order)  # fields need not come in x, y, z order
    offsets, offset = {}, 0
    for i, name in enumerate(order):
        offset += pads[i % len(pads)]
        offsets[name] = offset
        offset += columns[name].dtype.itemsize
    msg = raw_cloud(
        {k: columns[k] for k in order}, offsets, offset + pads[-1], height, width, bigendian, row_pad
    )

    got = read_xyz(msg)
    keep = np.isfinite(pts).all(axis=1)
    assert got.dropped == int((~keep).sum())
    assert got.points.dtype == np.dtype(xyz_type)
    np.testing.assert_array_equal(got.points, pts[keep])
    for i, t in enumerate(extra_types):
        values = read_field(msg, f"f{i}")
        assert values.dtype == np.dtype(t)
        np.testing.assert_array_equal(values, columns[f"f{i}"])
    assert structured(msg).shape == (height, width)


def test_write_read_roundtrip_with_extra_fields_and_organised():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(12, 3)).astype(np.float32)
    rgb = rng.integers(0, 2**24, size=12).astype(np.uint32)
    normals = rng.normal(size=(12, 3)).astype(np.float64)
    msg = create_cloud(pts, "cam", extra={"rgb": rgb, "normal": normals}, height=3)
    assert (msg.height, msg.width) == (3, 4)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "rgb", "normal"]
    assert msg.fields[4].count == 3
    np.testing.assert_array_equal(read_xyz(msg).points, pts)
    np.testing.assert_array_equal(read_field(msg, "rgb"), rgb)
    np.testing.assert_array_equal(read_field(msg, "normal"), normals)


def test_reader_is_zero_copy():
    msg = create_cloud(np.zeros((5, 3), np.float32))
    view = structured(msg)
    msg.data[0:4] = array.array("B", np.float32(2.5).tobytes())  # write through the message buffer
    assert view["x"][0, 0] == np.float32(2.5)


def test_nan_points_dropped_and_counted():
    pts = np.array([[0, 0, 0], [np.nan, 1, 1], [1, np.inf, 1], [2, 2, 2]], np.float32)
    got = read_xyz(create_cloud(pts))
    assert got.dropped == 2
    np.testing.assert_array_equal(got.points, pts[[0, 3]])
    assert read_xyz(create_cloud(pts), skip_nans=False).points.shape == (4, 3)


def test_missing_xyz_is_a_clear_error():
    msg = create_cloud(np.zeros((3, 3), np.float32))
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(CloudFormatError, match="no z field"):
        read_xyz(msg)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda m: setattr(m, "data", bytes(m.data)[:-1]), "fewer than"),
        (lambda m: setattr(m, "point_step", 4), "runs past point_step 4"),
        (
            lambda m: m.fields.__setitem__(
                0, PointField(name="x", offset=2, datatype=PointField.FLOAT32, count=1)
            ),
            "fields 'x' and 'y' overlap",
        ),
        (
            lambda m: m.fields.__setitem__(
                2, PointField(name="z", offset=10, datatype=PointField.FLOAT32, count=1)
            ),
            "runs past point_step 12",
        ),
        (
            lambda m: m.fields.__setitem__(
                1, PointField(name="y", offset=4, datatype=PointField.FLOAT32, count=0)
            ),
            "has count 0",
        ),
        (lambda m: setattr(m, "row_step", 1), "row_step"),
        (
            lambda m: m.fields.__setitem__(0, PointField(name="x", offset=0, datatype=42, count=1)),
            "unknown PointField datatype",
        ),
    ],
)
def test_malformed_clouds_raise_format_errors(mutate, match):
    msg = create_cloud(np.ones((4, 3), np.float32))
    mutate(msg)
    with pytest.raises(CloudFormatError, match=match):
        read_xyz(msg)


def test_empty_cloud_reads_as_no_points():
    got = read_xyz(create_cloud(np.zeros((0, 3), np.float32)))
    assert got.points.shape == (0, 3) and got.dropped == 0


def test_create_rejects_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        create_cloud(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="rows"):
        create_cloud(np.zeros((5, 3)), height=2)
