"""numpy <-> sensor_msgs/PointCloud2.

Reading views the message buffer as a numpy structured array without copying (any field layout,
padding, organised clouds, either byte order, every PointField datatype, fields with count > 1).
Writing packs x, y, z plus any extra fields into one contiguous buffer.

Works on rclpy messages and on any object with the same attributes (e.g. rosbags' dataclasses).
"""

from __future__ import annotations

import array
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

# PointField datatype constant -> numpy scalar type (byte order applied separately).
DATATYPES: dict[int, type[np.generic]] = {
    PointField.INT8: np.int8,
    PointField.UINT8: np.uint8,
    PointField.INT16: np.int16,
    PointField.UINT16: np.uint16,
    PointField.INT32: np.int32,
    PointField.UINT32: np.uint32,
    PointField.FLOAT32: np.float32,
    PointField.FLOAT64: np.float64,
}
_NUMPY_TO_DATATYPE = {np.dtype(v): k for k, v in DATATYPES.items()}


class CloudFormatError(ValueError):
    """The PointCloud2 message cannot be interpreted (layout, size or missing fields)."""


@dataclass(frozen=True)
class XYZ:
    """Finite points of a cloud, in the order of the message, and how many were dropped."""

    points: np.ndarray  # (N, 3), dtype of the message's x field
    dropped: int  # points with a NaN or infinite coordinate


def cloud_dtype(fields, point_step: int, is_bigendian: bool) -> np.dtype:
    """The structured dtype of one point, padding included, for a message's field list. Fields
    must lie inside point_step without overlapping, each with a count of at least 1; packed
    (unaligned) offsets are allowed, as PointCloud2 allows them."""
    order = ">" if is_bigendian else "<"
    names, formats, offsets, spans = [], [], [], []
    for f in fields:
        if f.datatype not in DATATYPES:
            raise CloudFormatError(f"field '{f.name}' has unknown PointField datatype {f.datatype}")
        if f.name in names:
            raise CloudFormatError(f"field '{f.name}' appears twice")
        if f.count < 1:
            raise CloudFormatError(
                f"field '{f.name}' has count {f.count}; every field holds at least one value"
            )
        base = np.dtype(DATATYPES[f.datatype]).newbyteorder(order)
        size = base.itemsize * int(f.count)
        if int(f.offset) + size > point_step:
            raise CloudFormatError(
                f"field '{f.name}' (offset {f.offset}, {size} bytes) runs past point_step {point_step}"
            )
        names.append(f.name)
        formats.append(base if f.count == 1 else np.dtype((base, (int(f.count),))))
        offsets.append(int(f.offset))
        spans.append((int(f.offset), int(f.offset) + size, f.name))
    spans.sort()
    for (_, end, a), (start, _, b) in zip(spans, spans[1:]):
        if start < end:
            raise CloudFormatError(f"fields '{a}' and '{b}' overlap")
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def structured(msg) -> np.ndarray:
    """The cloud as a (height, width) structured array viewing the message buffer (no copy)."""
    height, width, step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    dtype = cloud_dtype(msg.fields, step, bool(msg.is_bigendian))
    if height == 0 or width == 0:
        return np.zeros((height, width), dtype=dtype)
    if row_step < width * step:
        raise CloudFormatError(f"row_step {row_step} is smaller than width*point_step = {width * step}")
    raw = np.frombuffer(msg.data, dtype=np.uint8)  # bytes, array.array('B') or a uint8 ndarray
    if raw.size < (height - 1) * row_step + width * step:
        raise CloudFormatError(
            f"data holds {raw.size} bytes, fewer than height={height} rows of row_step={row_step} need"
        )
    # Rows may carry padding after width*point_step bytes, hence strides rather than a reshape.
    return np.ndarray(shape=(height, width), dtype=dtype, buffer=raw, strides=(row_step, step))


def read_xyz(msg, skip_nans: bool = True) -> XYZ:
    """x, y, z of every point as an (N, 3) array in native byte order; non-finite points dropped."""
    names = [f.name for f in msg.fields]
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise CloudFormatError(f"cloud has no {'/'.join(missing)} field (fields: {names or 'none'})")
    cloud = structured(msg).reshape(-1)  # validates the layout first
    types = {f.name: f.datatype for f in msg.fields if f.name in "xyz"}
    if len(set(types.values())) != 1 or any(f.count > 1 for f in msg.fields if f.name in "xyz"):
        raise CloudFormatError(f"x, y, z must be scalar fields of one datatype, got {types}")
    dtype = np.dtype(DATATYPES[types["x"]])
    points = np.empty((cloud.shape[0], 3), dtype=dtype)
    for i, c in enumerate("xyz"):
        points[:, i] = cloud[c]  # converts byte order; the only copy
    if not skip_nans or dtype.kind != "f":
        return XYZ(points, 0)
    finite = np.isfinite(points).all(axis=1)
    dropped = int(points.shape[0] - finite.sum())
    return XYZ(points[finite] if dropped else points, dropped)


def read_field(msg, name: str) -> np.ndarray:
    """One field of every point, flattened to (N,) or (N, count), in native byte order."""
    cloud = structured(msg).reshape(-1)
    if name not in cloud.dtype.names:
        raise CloudFormatError(f"cloud has no field '{name}' (fields: {list(cloud.dtype.names)})")
    values = cloud[name]
    return values.astype(values.dtype.newbyteorder("="))


def _packed(columns: Mapping[str, np.ndarray], n: int) -> tuple[list[PointField], np.ndarray]:
    """The PointFields of the columns, in order, and the columns packed little-endian, a record
    per point."""
    fields, descr, offset = [], [], 0
    for name, values in columns.items():
        base = values.dtype.newbyteorder("<")
        if np.dtype(values.dtype.type) not in _NUMPY_TO_DATATYPE:
            raise ValueError(f"field '{name}' has dtype {values.dtype}, not a PointField datatype")
        count = 1 if values.ndim == 1 else int(np.prod(values.shape[1:]))
        datatype = _NUMPY_TO_DATATYPE[np.dtype(values.dtype.type)]
        fields.append(PointField(name=name, offset=offset, datatype=datatype, count=count))
        descr.append((name, base.str, (count,)) if count > 1 else (name, base.str))
        offset += base.itemsize * count
    packed = np.empty(n, dtype=np.dtype(descr))
    for name, values in columns.items():
        packed[name] = values.reshape(n, -1) if values.ndim > 1 else values
    return fields, packed


def create_cloud(
    points: np.ndarray,
    frame_id: str = "",
    stamp=None,
    extra: Mapping[str, np.ndarray] | None = None,
    height: int = 1,
    header: Header | None = None,
) -> PointCloud2:
    """A dense little-endian PointCloud2 from (N, 3) points and optional per-point extra fields.

    `points` float32 or float64; each extra array has N rows (any PointField-representable
    dtype, 1-D or (N, count)). `height` > 1 makes an organised cloud of N / height columns.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if points.dtype not in (np.float32, np.float64):
        points = points.astype(np.float32)
    n = points.shape[0]
    columns: dict[str, np.ndarray] = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    for name, values in (extra or {}).items():
        values = np.asarray(values)
        if values.shape[0] != n:
            raise ValueError(f"extra field '{name}' has {values.shape[0]} rows for {n} points")
        columns[name] = values
    if height < 1 or n % height:
        raise ValueError(f"{n} points do not split into {height} rows")

    fields, packed = _packed(columns, n)
    msg = PointCloud2()
    if header is not None:
        msg.header = header
    else:
        msg.header.frame_id = frame_id
        if stamp is not None:
            msg.header.stamp = stamp
    msg.height, msg.width = height, n // height
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = packed.dtype.itemsize
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = bool(np.isfinite(points).all())
    data = array.array("B")
    data.frombytes(packed.data.cast("B") if packed.size else b"")
    msg.data = data
    return msg
