"""Dataset shards (services/model/src/dataset.rs): one safetensors tensor per ModelInput field
with a leading sample dimension, plus `fut_xy` [B,33,80,2], `fut_valid` [B,33,80] and `meta`
[B,4] u32.

Shards are opened as NumPy memory maps (the header is parsed here, every tensor's dtype and
shape is checked against the field table, naming file and tensor on mismatch). `ShardDataset`
either keeps the maps (the page cache holds what is used) or concatenates everything into RAM
(`in_ram=True`, ≈ 61 kB per sample, 3 GB for 50 000); batches are gathered as NumPy and
converted to torch per batch, so the stored dtypes are kept as they are on disk.
"""

from __future__ import annotations

import glob
import json
import os
import struct

import numpy as np
import torch

from .caps import ALL_FIELDS, INPUT_FIELDS, MODEL_FIELDS, TARGET_FIELDS

_DTYPES = {"F32": np.float32, "I32": np.int32, "U32": np.uint32, "F64": np.float64,
           "I64": np.int64, "U8": np.uint8}
_NAMES = {np.dtype(v): k for k, v in _DTYPES.items()}


class ShardError(ValueError):
    pass


def shard_features(path: str) -> str | None:
    """The feature rules a shard's inputs were built with (`vigil dataset --features`, the
    safetensors metadata `features`: "v1" | "v2"); None for shards written before it was
    recorded."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
    return (header.get("__metadata__") or {}).get("features")


def open_shard(path: str) -> dict:
    """Memory-map every tensor of a shard; check names, dtypes and shapes."""
    with open(path, "rb") as f:
        raw = f.read(8)
        if len(raw) != 8:
            raise ShardError(f"{path}: not a safetensors file (too short)")
        n = struct.unpack("<Q", raw)[0]
        try:
            header = json.loads(f.read(n))
        except Exception as e:  # noqa: BLE001
            raise ShardError(f"{path}: not a safetensors file: {e}") from e
    base = 8 + n
    if "meta" not in header:
        raise ShardError(f"{path}: tensor `meta` missing")
    b = header["meta"]["shape"][0]
    arrays = {}
    for name, (dtype, shape) in ALL_FIELDS.items():
        info = header.get(name)
        if info is None:
            raise ShardError(f"{path}: tensor `{name}` missing")
        dt = _DTYPES.get(info["dtype"])
        if dt is None or np.dtype(dt) != np.dtype(dtype):
            raise ShardError(f"{path}: tensor `{name}` has dtype {info['dtype']}, expected {_NAMES[np.dtype(dtype)]}")
        want = [b, *shape]
        if list(info["shape"]) != want:
            raise ShardError(f"{path}: tensor `{name}` has shape {info['shape']}, expected {want}")
        start, end = info["data_offsets"]
        if end - start != int(np.prod(want)) * np.dtype(dtype).itemsize:
            raise ShardError(f"{path}: tensor `{name}` has {end - start} bytes for shape {want}")
        if b == 0:
            arrays[name] = np.zeros(want, dtype)
        else:
            arrays[name] = np.memmap(path, dtype=dtype, mode="r", offset=base + start, shape=tuple(want))
    return arrays


def write_shard(path: str, samples, features: str | None = None) -> None:
    """Write [(input dict, target dict, meta [4] u32), …] as one shard (atomically), with the
    feature rules of its inputs (metadata `features`) when given."""
    from safetensors.numpy import save_file

    tensors = {}
    for name, (dtype, shape) in INPUT_FIELDS.items():
        tensors[name] = np.ascontiguousarray(np.stack([s[0][name] for s in samples]).astype(dtype).reshape(len(samples), *shape))
    for name, (dtype, shape) in TARGET_FIELDS.items():
        tensors[name] = np.ascontiguousarray(np.stack([s[1][name] for s in samples]).astype(dtype))
    tensors["meta"] = np.ascontiguousarray(np.stack([s[2] for s in samples]).astype(np.uint32))
    tmp = path + ".tmp"
    save_file(tensors, tmp, metadata=None if features is None else {"features": features})
    os.replace(tmp, path)


def shard_paths(d: str) -> list[str]:
    """The shards of a directory, or of its subdirectories (one level) when it has none."""
    paths = sorted(glob.glob(os.path.join(d, "*.safetensors")))
    if not paths:
        paths = sorted(glob.glob(os.path.join(d, "*", "*.safetensors")))
    if not paths:
        raise ShardError(f"{d}: no *.safetensors shards")
    return paths


class ShardDataset:
    """All samples of one or more shard directories."""

    def __init__(self, dirs, in_ram: bool | None = None, limit: int | None = None):
        if isinstance(dirs, str):
            dirs = [dirs]
        self.paths = [p for d in dirs for p in shard_paths(d)]
        rules = {shard_features(p) for p in self.paths}
        if len(rules) > 1:
            raise ShardError(f"{dirs}: shards built with different feature rules {sorted(map(str, rules))}")
        # The feature rules of every shard ("v1" | "v2"), None when the shards do not say.
        self.features = rules.pop()
        self.shards = [open_shard(p) for p in self.paths]
        sizes = np.array([s["meta"].shape[0] for s in self.shards])
        total = int(sizes.sum())
        self.n = total if limit is None else min(limit, total)
        bytes_per = sum(int(np.prod(shape)) * np.dtype(dt).itemsize for dt, shape in ALL_FIELDS.values())
        if in_ram is None:
            in_ram = self.n * bytes_per < 8 * 2**30
        self.in_ram = in_ram
        self.bytes = self.n * bytes_per
        if in_ram:
            self.data = {k: np.concatenate([s[k] for s in self.shards])[: self.n] for k in ALL_FIELDS}
            self.shards = None
        else:
            self.starts = np.concatenate(([0], np.cumsum(sizes)))

    def __len__(self) -> int:
        return self.n

    def batch(self, idx) -> dict:
        """NumPy arrays of the samples `idx` (in that order)."""
        idx = np.asarray(idx, dtype=np.int64)
        if self.in_ram:
            return {k: v[idx] for k, v in self.data.items()}
        sh = np.searchsorted(self.starts, idx, side="right") - 1
        out = {k: np.empty((len(idx), *shape), dt) for k, (dt, shape) in ALL_FIELDS.items()}
        for s in np.unique(sh):
            sel = np.nonzero(sh == s)[0]
            local = idx[sel] - self.starts[s]
            order = np.argsort(local)
            for k in ALL_FIELDS:
                out[k][sel[order]] = self.shards[s][k][local[order]]
        return out

    def meta(self) -> np.ndarray:
        if self.in_ram:
            return self.data["meta"]
        return np.concatenate([s["meta"] for s in self.shards])[: self.n]


def to_torch(batch: dict, device="cpu") -> dict:
    """The model's inputs and the targets as torch tensors (f32; index arrays int64)."""
    out = {}
    for k in MODEL_FIELDS + list(TARGET_FIELDS):
        if k not in batch:
            continue
        v = batch[k]
        t = torch.from_numpy(np.ascontiguousarray(v))
        if v.dtype == np.int32:
            t = t.long()
        out[k] = t.to(device)
    return out
