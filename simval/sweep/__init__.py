"""Validation campaigns: many closed-loop episodes over scenarios x seeds x perception modes x planners.

- ``spec``: the TOML spec (``scenes/sweeps/*.toml``) -> ``SweepSpec`` -> ``Task`` list (``tasks``: plain data);
- ``episode``: one task in a worker (``execute``), the same for every backend;
- ``executor``: the executor interface and the local backend (spawned processes); ``ray_backend``: Ray;
- ``runner``: the driver (resume, retries, progress, table); ``store``: the output folder;
- ``aggregate`` / ``stats``: rates with Wilson intervals, gates, tests; ``report`` and ``compare``.

See docs/sweeps.md; ``simval sweep`` is the command line (``simval.commands.sweep``).
"""
