"""``simval sweep SPEC --out DIR``: a validation campaign, one closed-loop episode per (scenario, seed, perception
mode, planner) of a spec (``scenes/sweeps/NAME.toml`` or a path), on local processes or on Ray; one table
(``results.parquet`` + ``results.json``), a report (``report.md`` + PNGs) and the spec's gates.

Running the same command again resumes: finished tasks are never rerun. Exit status: 0 when every gate passes,
1 when one fails, 2 on a bad spec or bad arguments.

``simval sweep compare A B``: what got worse from sweep folder A to sweep folder B, with significance (exit 1 when
something got significantly worse).
"""

from __future__ import annotations

from pathlib import Path

BACKENDS = ("local", "ray")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="a validation campaign over scenarios x seeds x perception modes x planners (resumable); or compare",
        description=__doc__.split("\n\n", 1)[0],
    )
    p.add_argument("spec", metavar="SPEC", help="sweep spec name (scenes/sweeps/) or TOML path; or 'compare'")
    p.add_argument("folders", nargs="*", metavar="A B", help="with 'compare': the two sweep folders")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default runs/sweeps/NAME)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local processes (default) or ray")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="parallel episodes (default: CPU count)")
    p.add_argument("--address", default=None, metavar="ADDR", help="Ray cluster to join (default: a local instance)")
    p.add_argument(
        "--record",
        choices=("failed", "all", "none"),
        default=None,
        help="which episodes keep a rerun recording (default: the spec's, else failed)",
    )
    p.add_argument("--gate", action="append", default=[], metavar="'NAME>=VALUE'", help="extra gate (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--alpha", type=float, default=0.05, help="compare: significance level (default 0.05)")
    p.set_defaults(func=main)


def _executor_factory(args):
    import os

    workers = args.workers
    if args.backend == "ray":
        from simval.sweep.ray_backend import RayExecutor

        return lambda: RayExecutor(workers=workers, address=args.address)
    from simval.sweep.executor import LocalExecutor

    return lambda: LocalExecutor(workers or os.cpu_count() or 1)


def main(args) -> int:
    if args.spec == "compare":
        return _compare(args)
    if args.folders:
        raise ValueError(f"unexpected arguments {' '.join(args.folders)} (only 'compare' takes two folders)")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: must be >= 1, got {args.workers}")
    if args.address and args.backend != "ray":
        raise ValueError("--address: only with --backend ray")
    if args.backend == "ray":
        from simval.sweep.ray_backend import require_ray

        require_ray()  # a missing ray is one line (exit 2) before anything is written
    from dataclasses import replace

    from simval.sweep.aggregate import parse_sweep_gate
    from simval.sweep.report import write_report
    from simval.sweep.runner import run_sweep
    from simval.sweep.spec import load_spec

    spec = load_spec(args.spec)
    extra = []
    for g in args.gate:
        try:
            extra.append(parse_sweep_gate(g))
        except ValueError as exc:
            raise ValueError(f"--gate {g!r}: {exc}") from None
    spec = replace(spec, gates=spec.gates + tuple(extra), record=args.record or spec.record)
    out = args.out or Path("runs/sweeps") / spec.name
    result = run_sweep(spec, out, _executor_factory(args), progress=not args.no_progress)
    report = write_report(out, result.rows, spec, result.gates_failed)
    print(
        f"sweep {spec.name}: {len(result.rows)} of {spec.num_tasks} tasks in {out} ({result.ran} run now, "
        f"{result.skipped} finished before, {result.failed} failed); {report}"
    )
    for msg in result.gates_failed:
        print(f"simval sweep: gate failed: {msg}")
    return 1 if result.gates_failed else 0


def _compare(args) -> int:
    from simval.sweep.compare import compare, print_comparison

    if len(args.folders) != 2:
        raise ValueError(f"compare: expected two sweep folders A B, got {len(args.folders)}")
    a, b = (Path(f) for f in args.folders)
    findings = compare(a, b, alpha=args.alpha)
    print_comparison(findings, a, b, args.alpha)
    return 1 if any(f.significant for f in findings) else 0
