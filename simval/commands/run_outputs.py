"""Where ``simval run`` writes, so that no run silently replaces another.

Without ``--out`` every run gets a new folder ``runs/<scenario>-<YYYYmmdd-HHMMSS>/`` (``-2``, ``-3`` ... for runs
started within the same second) and ``runs/latest`` points to the newest finished one: a relative symbolic link, or,
where the file system refuses links, a one-line text file holding the folder's name (``latest_run`` reads either).
An explicit ``--out`` that holds anything is refused unless ``--overwrite``; an overwriting run rewrites every
output, and removes the earlier recording when it records none there itself, so that nothing of the earlier run is
left beside the new report. Other files in the folder are kept.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

RUNS_DIR = Path("runs")  # relative to the working directory, as every other default output of the commands
LATEST = "latest"


def run_folder_name(scenario_name: str, when: float | None = None) -> str:
    """``<scenario>-<YYYYmmdd-HHMMSS>`` in local time; characters other than letters, digits, ``.-_`` become ``_``."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", scenario_name).strip("._") or "scenario"
    return f"{safe}-{time.strftime('%Y%m%d-%H%M%S', time.localtime(when))}"


def new_run_dir(scenario_name: str, runs: Path = RUNS_DIR, when: float | None = None) -> Path:
    """Create and return a folder no earlier run used: ``runs/<scenario>-<timestamp>[-N]``."""
    base = run_folder_name(scenario_name, when)
    runs.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000):
        path = runs / (base if n == 1 else f"{base}-{n}")
        try:
            path.mkdir()  # atomic: two runs started together never share a folder
            return path
        except FileExistsError:
            continue
    raise ValueError(f"{runs}: 999 runs named {base}* already exist")


def check_explicit_out(out: Path, overwrite: bool) -> None:
    """Refuse an ``--out`` folder that holds anything, unless ``overwrite``."""
    if not out.is_dir():
        return  # missing (created later) or a file (refused by the writability check, with its own message)
    entries = sorted(p.name for p in out.iterdir())
    if entries and not overwrite:
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise ValueError(
            f"--out {out}: not empty ({len(entries)} entries: {shown}); choose another folder, leave out --out "
            "for a new runs/<scenario>-<timestamp>/ folder, or pass --overwrite to replace the run there"
        )


def remove_stale_outputs(out: Path, recorded_here: bool) -> list[Path]:
    """After an overwriting run, which rewrote every output but the recording: remove ``out/recording.rrd`` when
    this run recorded nothing there (``--no-record`` or ``--record`` elsewhere); returns what was removed."""
    rrd = out / "recording.rrd"
    if recorded_here or not rrd.is_file():
        return []
    rrd.unlink()
    return [rrd]


def remove_if_empty(path: Path) -> None:
    """Remove a run folder that a refused run left empty."""
    try:
        path.rmdir()
    except OSError:
        pass  # not empty (partial outputs are kept) or already gone


def point_latest(run_dir: Path, runs: Path = RUNS_DIR) -> Path:
    """Make ``runs/latest`` point to ``run_dir`` (a folder inside ``runs``); returns the link's path.

    A real folder named ``latest`` (written by earlier versions, which ran into ``runs/latest`` itself) is renamed to
    ``latest-before-<its timestamp>`` first and the new name printed, never removed."""
    latest = runs / LATEST
    if latest.is_dir() and not latest.is_symlink():
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(latest.stat().st_mtime))
        kept = runs / f"{LATEST}-before-{stamp}"
        latest.rename(kept)
        print(f"note: moved the earlier output folder {latest} to {kept} ({latest} is now a link to the newest run)")
    tmp = runs / f".{LATEST}-{os.getpid()}"
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    try:
        tmp.symlink_to(run_dir.name, target_is_directory=True)
    except OSError:  # no symbolic links on this file system: a text file with the folder's name
        tmp.write_text(run_dir.name + "\n")
    os.replace(tmp, latest)  # atomic: a reader sees the old or the new target, never none
    return latest


def latest_run(runs: Path = RUNS_DIR) -> Path | None:
    """The folder ``runs/latest`` points to (link or text file); None when there is none."""
    latest = runs / LATEST
    if latest.is_symlink():
        return runs / os.readlink(latest)
    if latest.is_file():
        return runs / latest.read_text().strip()
    return None
