"""Export of a generated run (native format) to the KITTI object and tracking layouts."""

from __future__ import annotations

from pathlib import Path

from perception.data.native import open_dataset
from simval.io.kitti_export import KittiExportConfig, export_object, export_tracking


def export_kitti(native_root: Path | str, out: Path | str, config: KittiExportConfig | None = None) -> int:
    """Write ``out/object`` (KITTI object) and ``out/tracking`` (KITTI tracking) from a native run; returns frames.

    ``config``: which objects are labelled, which become DontCare, which 2-D box (``simval.io.kitti_export``)."""
    seqs = open_dataset(native_root)
    out = Path(out)
    export_tracking(((s[i] for i in range(len(s))) for s in seqs), out / "tracking", config=config)
    ids = export_object((s[i] for s in seqs for i in range(len(s))), out / "object", config=config)
    return len(ids)
