"""Reading a rerun recording (``.rrd``, as ``simval.record.Recorder`` writes) back into numpy.

Through the recording's chunks (``rerun.chunk.RrdReader``; rerun-sdk 0.46 has no ``rerun.dataframe``, and its
DataFusion reader needs the optional ``datafusion`` package). A component is named as rerun names its column,
``ARCHETYPE:FIELD``::

    from simval.recording_reader import Recording

    rec = Recording("runs/latest/recording.rrd")
    frames, speed = rec.scalars("metrics/robot_speed")            # (R,) frame indexes, (R,) values
    frames, centres = rec.rows("world/truth", "Boxes3D:centers")   # per row an (N, 3) array
    K = rec.static("world/camera", "Pinhole:image_from_camera")[0]  # (3, 3)
    _, jpegs = rec.rows("world/camera/image", "EncodedImage:blob")  # per row [uint8 array of the JPEG file]

Values per row, by the column's Arrow type: numbers -> (N,) array; fixed-size lists -> (N, K) arrays, and 3x3
matrices (``Pinhole:image_from_camera``, ``Transform3D:mat3x3``, stored column-major) -> (N, 3, 3) row-major; lists
of points (line strips) -> a list of (M, K) arrays; blobs -> a list of uint8 arrays; strings -> a list of str.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MATRIX_COMPONENTS = ("rerun.components.PinholeProjection", "rerun.components.TransformMat3x3")
_NS = 1e-9  # s per ns: the ``sim_time`` (duration) index is read back in seconds


def _values(arr):
    """A pyarrow array -> numpy (numbers, fixed-size lists of numbers) or a Python list (anything else)."""
    import pyarrow as pa

    t = arr.type
    if pa.types.is_fixed_size_list(t):
        inner = _values(arr.flatten())
        if isinstance(inner, np.ndarray):
            return inner.reshape(len(arr), t.list_size)
        return [inner[i * t.list_size : (i + 1) * t.list_size] for i in range(len(arr))]
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return _split(arr)
    if pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_boolean(t):
        return arr.to_numpy(zero_copy_only=False)
    return arr.to_pylist()


def _split(arr) -> list:
    """A list array -> one entry per row (None for a null row)."""
    offsets = arr.offsets.to_numpy()
    inner = _values(arr.values)
    null = arr.is_null().to_numpy(zero_copy_only=False)
    return [None if null[i] else inner[offsets[i] : offsets[i + 1]] for i in range(len(arr))]


class Recording:
    """Every chunk of the first recording in an ``.rrd`` file, grouped by entity (entity paths without the leading
    ``/``)."""

    def __init__(self, path: Path | str):
        import rerun.chunk as rrc

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such recording")
        try:
            chunks = rrc.RrdReader(self.path).stream().to_chunks()
        except Exception as exc:  # the reader raises its own types for files that are not recordings
            raise ValueError(f"{self.path}: not a readable rerun recording ({exc})") from None
        self.batches: dict[str, list] = {}  # entity -> [(static, pyarrow RecordBatch)]
        for chunk in chunks:
            entry = (chunk.is_static, chunk.to_record_batch())
            self.batches.setdefault(chunk.entity_path.lstrip("/"), []).append(entry)

    @property
    def entities(self) -> list[str]:
        return sorted(self.batches)

    def _batches(self, entity: str) -> list:
        try:
            return self.batches[entity.lstrip("/")]
        except KeyError:
            raise KeyError(f"{self.path}: no entity {entity!r}; it has {', '.join(self.entities)}") from None

    def components(self, entity: str) -> list[str]:
        """The component columns logged on ``entity``."""
        names = {f.name for _, b in self._batches(entity) for f in b.schema if f.metadata and _kind(f) == "data"}
        return sorted(names)

    def _column(self, entity: str, component: str, static: bool, index: str):
        out = []
        for is_static, batch in self._batches(entity):
            names = batch.schema.names
            if is_static != static or component not in names or not (static or index in names):
                continue
            field = batch.schema.field(component)
            rows = _split(batch.column(component))
            if (field.metadata or {}).get(b"rerun:component_type", b"").decode() in MATRIX_COMPONENTS:
                rows = [None if r is None else r.reshape(-1, 3, 3).transpose(0, 2, 1) for r in rows]
            times = None if static else batch.column(index).cast("int64").to_numpy()
            out.append((times, rows))
        if not out:
            what = "static" if static else f"on the {index!r} timeline"
            raise KeyError(
                f"{self.path}: entity {entity!r} has no component {component!r} {what}; "
                f"it has {', '.join(self.components(entity))}"
            )
        return out

    def rows(self, entity: str, component: str, index: str = "frame") -> tuple[np.ndarray, list]:
        """(R,) index values in increasing order (``frame``: int; ``sim_time``: s) and the component's values of
        each row (see the module doc). Rows without this component are left out."""
        parts = self._column(entity, component, static=False, index=index)
        times = np.concatenate([t for t, _ in parts])
        rows = [r for _, rs in parts for r in rs]
        order = np.argsort(times, kind="stable")
        keep = [i for i in order if rows[i] is not None]
        values = times[keep] * _NS if index == "sim_time" else times[keep]
        return values, [rows[i] for i in keep]

    def scalars(self, entity: str, index: str = "frame") -> tuple[np.ndarray, np.ndarray]:
        """A one-value-per-row ``rr.Scalars`` series: (R,) index values, (R,) values."""
        times, rows = self.rows(entity, "Scalars:scalars", index)
        bad = [i for i, r in enumerate(rows) if len(r) != 1]
        if bad:
            raise ValueError(
                f"{self.path}: {entity}: row {bad[0]} has {len(rows[bad[0]])} scalars; scalars() reads series with "
                "one value per row (use rows() for others)"
            )
        return times, np.array([r[0] for r in rows], dtype=np.float64)

    def static(self, entity: str, component: str):
        """The static value of ``component`` on ``entity`` (the last one logged)."""
        return self._column(entity, component, static=True, index="")[-1][1][-1]


def _kind(field) -> str:
    return field.metadata.get(b"rerun:kind", b"").decode()
