"""``simval generate``: sequences of a scenario suite in the native format (see docs/formats.md, docs/datasets.md)."""

from __future__ import annotations

from pathlib import Path

# simval.io.kitti_export.Box2D's values (literal here: the parser is built without importing the export)
BOX2D_CHOICES = ("visible", "silhouette", "projected")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "generate",
        help="generate sequences of a scenario suite (resumable)",
        description="Simulate the sequences of a suite (scenes/suites/NAME.toml) and write them in the native format. "
        "Running the same command again completes an interrupted run.",
    )
    p.add_argument(
        "--suite",
        required=True,
        help="suite name (default, crowd, street, corridor, night, miscalibrated, smoke) or path to a suite TOML",
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--sequences", type=int, default=None, metavar="N", help="number of sequences (suite default)")
    p.add_argument("--frames", type=int, default=None, metavar="M", help="frames per sequence (suite default)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="run seed; sequence i draws from (S, i)")
    p.add_argument("--workers", type=int, default=1, metavar="W", help="processes (spawned), or Ray tasks at once")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local processes (default) or Ray tasks (the same bytes; docs/scaling.md)",
    )
    p.add_argument("--address", default=None, metavar="ADDR", help="Ray cluster to join (default: a local instance)")
    p.add_argument(
        "--image-format",
        choices=("jpeg", "png"),
        default="jpeg",
        help="camera image encoding (jpeg q95 by default; png is lossless, ~10x larger, slower)",
    )
    p.add_argument(
        "--no-verify",
        action="store_true",
        help="on resume, trust completed sequences without re-hashing their files (default: verify, regenerate "
        "damaged ones)",
    )
    p.add_argument(
        "--kitti",
        type=Path,
        default=None,
        metavar="DIR",
        help="also export the run to KITTI object (DIR/object) and tracking (DIR/tracking) layouts",
    )
    p.add_argument(
        "--kitti-box2d",
        choices=BOX2D_CHOICES,
        default=BOX2D_CHOICES[0],
        help="the exported 2-D boxes: the visible pixels' extent (default), the 3-D box's silhouette cut at the image "
        "border, or its 8 projected corners clipped",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    from simval.datasets.generate import GenerateConfig, generate

    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    cfg = GenerateConfig(
        suite=args.suite,
        out=args.out,
        sequences=args.sequences,
        frames=args.frames,
        seed=args.seed,
        workers=args.workers,
        image_format=args.image_format,
        verify=not args.no_verify,
        backend=args.backend,
        address=args.address,
    )
    manifest = generate(cfg)
    from perception.prediction.config import SIM, WHEELCHAIR
    from simval.datasets.summary import print_summary, summarize

    try:
        print_summary(summarize(args.out, rtmct_configs=(WHEELCHAIR, SIM)))
    except ValueError as exc:  # sequences too short for trajectory samples: counts without them
        print(f"({exc})")
        print_summary(summarize(args.out))
    if args.kitti is not None:
        from simval.datasets.export import export_kitti
        from simval.io.kitti_export import Box2D, KittiExportConfig

        n = export_kitti(args.out, args.kitti, KittiExportConfig(box2d=Box2D(args.kitti_box2d)))
        print(f"exported {n} frames of {len(manifest['sequences'])} sequences to {args.kitti}")
    return 0
