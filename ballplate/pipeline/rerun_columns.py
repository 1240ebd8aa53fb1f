"""Per-frame numbers buffered as rows and sent to Rerun as columns.

One ``rr.log`` call per entity per frame is what made a recorded run slow (each
call builds its arrow arrays and takes the SDK's locks). Here a frame costs one
tuple appended to a list; :meth:`FrameRows.take` turns the buffered frames into
one (n, k) array, from which every entity's column is a slice, sent with one
``rr.send_columns`` call per entity (:func:`send`).
"""

from __future__ import annotations

import numpy as np


class FrameTable:
    """Buffered frames as columns: ``table["name"]`` is one field for every frame."""

    def __init__(self, data: np.ndarray, index: dict[str, int]):
        self.data = data
        self._index = index

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self._index[name]]

    def xy(self, x: str, y: str) -> np.ndarray:
        """Two fields side by side, (n, 2)."""
        return self.data[:, [self._index[x], self._index[y]]]


class FrameRows:
    """One tuple of floats a frame, in the order of ``fields``, until taken as a :class:`FrameTable`."""

    def __init__(self, fields: tuple[str, ...]):
        self.fields = fields
        self._index = {name: i for i, name in enumerate(fields)}
        self.rows: list[tuple] = []

    def add(self, row: tuple) -> None:
        self.rows.append(row)

    def __len__(self) -> int:
        return len(self.rows)

    def take(self) -> FrameTable | None:
        """The buffered frames (None when there are none); the buffer starts again empty."""
        if not self.rows:
            return None
        rows, self.rows = self.rows, []
        return FrameTable(np.array(rows, float).reshape(len(rows), len(self.fields)), self._index)


def send(rr, recording, entity: str, frames, times, columns) -> None:
    """Send ``columns`` of ``entity`` for ``frames`` (sequence) at ``times`` (s) in one call."""
    index = [rr.TimeColumn("frame", sequence=np.asarray(frames, np.int64)),
             rr.TimeColumn("time", duration=np.asarray(times, float))]
    rr.send_columns(entity, indexes=index, columns=columns, recording=recording)


def same_colour(color, n: int) -> np.ndarray:
    """``n`` rows of one RGB colour as the uint8 array the SDK takes as it is (a list of ``n`` tuples it converts
    one by one: the same values, far slower)."""
    return np.tile(np.asarray(color, np.uint8), (n, 1))


def points_columns(rr, positions: np.ndarray, radius: float, color) -> list:
    """One ``Points2D`` point a row, every row with the same radius and colour."""
    n = len(positions)
    return rr.Points2D.columns(positions=positions, radii=np.full(n, radius, np.float32), colors=same_colour(color, n))


def per_row(columns_many, columns_one, count: int, rows: int) -> list:
    """Columns where each of ``rows`` rows holds ``count`` instances of ``columns_many`` and one of ``columns_one``."""
    return [*columns_many.partition(np.full(rows, count, np.int64)), *columns_one]


def trailing_windows(tail: np.ndarray, points: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each new point's trail: it and up to ``length - 1`` points before it (``tail`` holds the earlier ones).

    Returns the trails' points one after another (total, 2), their offsets (n + 1: trail k is
    ``flat[offsets[k]:offsets[k + 1]]``) and the tail for the next batch. One gather for the whole
    batch, not one array a frame.
    """
    pts = np.concatenate([tail, points]) if len(tail) else np.asarray(points)
    ends = np.arange(len(tail), len(pts)) + 1
    starts = np.maximum(0, ends - length)
    lengths = ends - starts
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    index = np.arange(offsets[-1]) - np.repeat(offsets[:-1] - starts, lengths)
    return pts[index], offsets, pts[max(0, len(pts) - (length - 1)):].copy()


def strips_array(rr, flat: np.ndarray, offsets: np.ndarray):
    """Line strips ``flat[offsets[k]:offsets[k + 1]]`` (2D or 3D points) as one arrow array.

    Rerun's own conversion walks the strips one by one in Python; this is one array for all of them.
    """
    import pyarrow as pa
    from rerun.encodings import Vec2DBatch, Vec3DBatch

    flat = np.asarray(flat, np.float32)
    if flat.shape[-1] == 2:
        inner, kind = Vec2DBatch(flat).as_arrow_array(), rr.components.LineStrip2D
    else:
        inner, kind = Vec3DBatch(flat).as_arrow_array(), rr.components.LineStrip3D
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), inner, type=kind.arrow_type())


def equal_strips(rr, strips: np.ndarray):
    """Strips of one length, (n, m, dim), as one arrow array."""
    n, m, dim = strips.shape
    return strips_array(rr, strips.reshape(n * m, dim), np.arange(n + 1) * m)
