"""UniMT files: the config as plain data, training checkpoints (atomic, resumable) and small shipped weights.

A file records the full ``UniMTConfig`` as a dict; loading checks it against the config asked for and refuses a
mismatch with a message naming the file and the first differing fields (another config, another class set, an
ablation variant). Every reader raises ``ValueError`` naming the file for empty, truncated or foreign content.
"""

from __future__ import annotations

import dataclasses
import enum
import os
import typing
from pathlib import Path

import torch

from perception.core.files import load_torch_file
from perception.detection.config import UniMTConfig

CHECKPOINT_FORMAT = "simval-unimt-checkpoint"
WEIGHTS_FORMAT = "simval-unimt-weights"
FORMAT_VERSION = 1
DECODING_ONLY = ("post",)  # config fields that do not shape the weights (top-k, score threshold, NMS)


def config_to_dict(cfg) -> dict:
    """A frozen config dataclass -> nested dict of JSON types (enums by name, tuples as lists)."""

    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, enum.Enum):
            return v.name
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        return v

    return plain(cfg)


def _build(tp, value, where: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected a table, got {value!r}")
        hints = typing.get_type_hints(tp)
        unknown = set(value) - {f.name for f in dataclasses.fields(tp)}
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}")
        kw = {k: _build(hints[k], v, f"{where}.{k}") for k, v in value.items()}
        return tp(**kw)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp[value]
        except KeyError:
            raise ValueError(f"{where}: unknown {tp.__name__} {value!r}") from None
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], x, f"{where}[{i}]") for i, x in enumerate(value))
        return tuple(_build(a, x, f"{where}[{i}]") for i, (a, x) in enumerate(zip(args, value, strict=True)))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return value
    return tp(value) if tp in (int, float, bool, str) else value


def config_from_dict(d: dict, where: str = "config") -> UniMTConfig:
    """Inverse of :func:`config_to_dict` (validated)."""
    return _build(UniMTConfig, d, where).validate()


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted paths where two config dicts differ, with both values."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {vb!r} in the file, {va!r} expected")
    return out


def _load(path: Path, fmt: str) -> dict:
    path = Path(path)
    blob = load_torch_file(path, "UniMT weights")
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise ValueError(f"{path}: not a {fmt} file (format {got!r})")
    return blob


def check_config(path: Path, blob: dict, cfg: UniMTConfig) -> None:
    """Refuse a file of another config or class set, naming the file and the differences (the decoding settings
    may differ: they do not shape the weights)."""
    want = {k: v for k, v in config_to_dict(cfg).items() if k not in DECODING_ONLY}
    have = blob.get("config", {})
    try:  # fields added after the file was written take their defaults (a file differs only where it says so)
        have = config_to_dict(config_from_dict(have, f"{path}: config"))
    except (ValueError, TypeError):
        pass  # an unreadable config is reported field by field below
    have = {k: v for k, v in have.items() if k not in DECODING_ONLY}
    diff = config_differences(want, have)
    if diff:
        shown = "; ".join(diff[:4]) + (f"; and {len(diff) - 4} more" if len(diff) > 4 else "")
        raise ValueError(f"{path}: made for another UniMT config ({shown})")


def atomic_save(obj, path: Path) -> None:
    """torch.save to a temporary file beside ``path``, fsync, then rename: an interrupted save leaves the old file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        torch.save(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(path: Path, cfg: UniMTConfig, state: dict) -> None:
    """A training checkpoint: the config plus ``state`` (model, optimiser, step, RNG states, ...)."""
    atomic_save({"format": CHECKPOINT_FORMAT, "version": FORMAT_VERSION, "config": config_to_dict(cfg), **state}, path)


def load_checkpoint(path: Path, cfg: UniMTConfig) -> dict:
    blob = _load(path, CHECKPOINT_FORMAT)
    check_config(path, blob, cfg)
    return blob


def export_weights(path: Path, cfg: UniMTConfig, model: torch.nn.Module, meta: dict) -> None:
    """Shipped weights: config + float16 parameters and buffers + metadata (command, figures)."""
    state = {k: v.detach().cpu().half() if v.is_floating_point() else v.cpu() for k, v in model.state_dict().items()}
    atomic_save(
        {
            "format": WEIGHTS_FORMAT,
            "version": FORMAT_VERSION,
            "config": config_to_dict(cfg),
            "model": state,
            "meta": meta,
        },
        path,
    )


def read_weights(path: Path, cfg: UniMTConfig | None = None) -> tuple[UniMTConfig, dict, dict]:
    """-> (config, float32 state dict, meta) of a weights file or a training checkpoint; with ``cfg`` the file
    must have been made for exactly that config."""
    path = Path(path)
    try:
        blob = _load(path, WEIGHTS_FORMAT)
    except ValueError as exc:
        if "not a simval-unimt-weights file" not in str(exc):
            raise
        blob = _load(path, CHECKPOINT_FORMAT)
    if cfg is not None:
        check_config(path, blob, cfg)
    file_cfg = config_from_dict(blob["config"], f"{path}: config")
    state = {k: v.float() if v.is_floating_point() else v for k, v in blob["model"].items()}
    return file_cfg, state, blob.get("meta", {})
