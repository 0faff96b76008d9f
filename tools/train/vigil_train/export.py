"""Export per MODEL.md "Export": `model.safetensors` (every parameter, f32, state_dict names)
and `model.json` (dimensions, tensor shapes, training provenance).

    python -m vigil_train.export --ckpt $DATA/run/best.pt --out config/model
    python -m vigil_train.export --random --seed 7 --version v1 --out services/model/tests/fixtures/random

model.json holds no absolute path of the machine it was made on: path strings in the training
provenance are written relative to the working directory when below it, else as their last
two components.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess

import torch
from safetensors.torch import load_file, save_file

from . import caps
from .model import VigilNet


def config_dims() -> dict:
    return {
        "hidden": caps.HIDDEN, "heads": caps.HEADS, "modes": caps.MODES,
        "agents": caps.MODEL_AGENTS, "history": caps.HISTORY, "horizon": caps.HORIZON,
        "chunk": caps.CHUNK, "lanes": caps.MODEL_LANES, "route": caps.MODEL_ROUTE,
        "obstacles": caps.MODEL_OBSTACLES, "k_aa": caps.K_AA, "k_la": caps.K_LA,
        "k_obs": caps.K_OBS, "agent_attr": caps.AGENT_ATTR, "lane_attr": caps.LANE_ATTR,
        "route_attr": caps.ROUTE_ATTR,
    }


def git_commit(path: str | None = None) -> str:
    try:
        here = path or os.path.dirname(os.path.abspath(__file__))
        rev = subprocess.check_output(["git", "rev-parse", "HEAD"], cwd=here, text=True).strip()
        top = subprocess.check_output(["git", "rev-parse", "--show-toplevel"], cwd=here, text=True).strip()
        dirty = subprocess.check_output(["git", "status", "--porcelain", "--", "tools/train"], cwd=top, text=True).strip()
        return rev + ("-dirty" if dirty else "")
    except Exception:  # noqa: BLE001
        return "unknown"


def randomize(model: VigilNet, seed: int) -> VigilNet:
    """Seeded random weights for parity work: default init, then LayerNorm gains/biases and
    pos_emb perturbed so every parameter carries information (the same weights for v1 and v2
    settings)."""
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    fresh = VigilNet()
    model.load_state_dict(fresh.state_dict())
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith(("norm1.weight", "norm2.weight", "modes_norm.weight", "fuse_norm.weight", ".1.weight")) and p.dim() == 1:
                p.copy_(1.0 + 0.2 * torch.randn(p.shape, generator=g))
            elif name.endswith(("norm1.bias", "norm2.bias", "modes_norm.bias", "fuse_norm.bias", ".1.bias")) and p.dim() == 1:
                p.copy_(0.1 * torch.randn(p.shape, generator=g))
            elif name == "bb.pos_emb":
                p.copy_(0.5 * torch.randn(p.shape, generator=g))
    return model


VERSION_SETTINGS = {
    "v1": {"sv_chunks": caps.CHUNKS, "decode": "all", "monitor_chunks": 0, "features": "v1"},
    "v2": {"sv_chunks": 6, "decode": "ego_neighbours", "monitor_chunks": 0, "features": "v2"},
    "v3": {"sv_chunks": caps.CHUNKS, "decode": "ego_neighbours", "monitor_chunks": 6, "features": "v2"},
}


def settings_json(model: VigilNet, features: str = "v1") -> dict:
    """version and the version-dependent settings: v1 files carry none of the keys (and stay
    readable as before), v2 files `sv_chunks` and `decode`, v3 files also `monitor_chunks`;
    `features` whenever it is not v1 (absent = v1, as in every file written before)."""
    if model.monitor_chunks:
        cfg = {"version": 3, "monitor_chunks": model.monitor_chunks}
        if model.sv_chunks != caps.CHUNKS:
            cfg["sv_chunks"] = model.sv_chunks
        if model.decode != "all":
            cfg["decode"] = model.decode
    elif model.sv_chunks == caps.CHUNKS and model.decode == "all":
        cfg = {"version": 1}
    else:
        cfg = {"version": 2, "sv_chunks": model.sv_chunks, "decode": model.decode}
    if model.decode_neighbours != caps.K_AA:
        cfg["decode_neighbours"] = model.decode_neighbours
    if features not in ("v1", "v2"):
        raise ValueError(f"feature rules {features!r}, expected v1 or v2")
    if features != "v1":
        cfg["features"] = features
    return cfg


def portable(x, cwd: str | None = None):
    """`x` with every absolute path string made machine-independent: relative to `cwd` when
    below it, else its last two components (a training set's `…/data/train` → `data/train`)."""
    cwd = os.path.abspath(cwd or os.getcwd())
    if isinstance(x, str) and os.path.isabs(x):
        p = os.path.normpath(x)
        if p == cwd or p.startswith(cwd + os.sep):
            return os.path.relpath(p, cwd)
        return os.path.join(*p.split(os.sep)[-2:]) if p.count(os.sep) >= 2 else p.lstrip(os.sep)
    if isinstance(x, dict):
        return {k: portable(v, cwd) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [portable(v, cwd) for v in x]
    return x


def export(model: VigilNet, out: str, train: dict, features: str = "v1") -> dict:
    os.makedirs(out, exist_ok=True)
    sd = {k: v.detach().to(torch.float32).contiguous().cpu() for k, v in model.state_dict().items()}
    save_file(sd, os.path.join(out, "model.safetensors"))
    cfg = settings_json(model, features)
    cfg.update(config_dims())
    cfg["tensors"] = {k: list(v.shape) for k, v in sd.items()}
    cfg["train"] = portable(train)
    with open(os.path.join(out, "model.json"), "w") as f:
        f.write(dumps(cfg))
    return cfg


def _finite(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def dumps(cfg: dict) -> str:
    """JSON with one line per tensor (non-finite numbers written as null)."""
    text = json.dumps(_finite(cfg), indent=1, allow_nan=False)
    return re.sub(r"\[\s*([-\d.e,\s]*?)\s*\]", lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text) + "\n"


def load_exported(d: str) -> VigilNet:
    """A VigilNet from an exported directory, checking model.json against the constants."""
    with open(os.path.join(d, "model.json")) as f:
        cfg = json.load(f)
    for k, v in config_dims().items():
        if cfg.get(k) != v:
            raise ValueError(f"{d}/model.json: `{k}` is {cfg.get(k)}, expected {v}")
    if cfg.get("version") not in (1, 2, 3):
        raise ValueError(f"{d}/model.json: version {cfg.get('version')}, expected 1, 2 or 3")
    sv_chunks, decode = cfg.get("sv_chunks", caps.CHUNKS), cfg.get("decode", "all")
    monitor = cfg.get("monitor_chunks", 0)
    if cfg["version"] == 1 and (sv_chunks, decode) != (caps.CHUNKS, "all"):
        raise ValueError(f"{d}/model.json: version 1 with v2 settings")
    if (cfg["version"] == 3) != (monitor > 0):
        raise ValueError(f"{d}/model.json: monitor_chunks {monitor} with version {cfg['version']}")
    if cfg.get("features", "v1") not in ("v1", "v2"):
        raise ValueError(f"{d}/model.json: features {cfg.get('features')!r}, expected v1 or v2")
    sd = load_file(os.path.join(d, "model.safetensors"))
    m = VigilNet(sv_chunks, decode, monitor, cfg.get("decode_neighbours", caps.K_AA))
    m.features_rules = cfg.get("features", "v1")
    want = m.state_dict()
    for k, v in want.items():
        if k not in sd:
            raise ValueError(f"{d}: tensor `{k}` missing")
        if list(sd[k].shape) != list(v.shape) or sd[k].dtype != torch.float32:
            raise ValueError(f"{d}: tensor `{k}` is {sd[k].dtype} {list(sd[k].shape)}, expected F32 {list(v.shape)}")
        if list(cfg["tensors"][k]) != list(v.shape):
            raise ValueError(f"{d}/model.json: tensor `{k}` listed as {cfg['tensors'][k]}")
    extra = set(sd) - set(want)
    if extra:
        raise ValueError(f"{d}: unexpected tensors {sorted(extra)}")
    m.load_state_dict(sd)
    m.eval()
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", help="a checkpoint written by train.py")
    ap.add_argument("--random", action="store_true", help="seeded random weights (parity fixtures)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--version", choices=sorted(VERSION_SETTINGS), default="v3",
                    help="with --random: the settings (v1: sv_chunks 16, all; v2: 6, ego_neighbours; "
                         "v3: 16, ego_neighbours, monitor_chunks 6, features v2)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    model = VigilNet()
    if a.random:
        randomize(model, a.seed)
        st = VERSION_SETTINGS[a.version]
        model.sv_chunks, model.decode, model.monitor_chunks = st["sv_chunks"], st["decode"], st["monitor_chunks"]
        features = st["features"] if a.version == "v3" else "v1"   # v1/v2 fixtures as committed
        train = {"random_init": True, "seed": a.seed, "samples": 0, "epochs": 0,
                 "commit": git_commit(), "note": "seeded random weights for the parity test, not a trained model"}
    else:
        ck = torch.load(a.ckpt, map_location="cpu", weights_only=False)
        st = ck.get("settings", {"sv_chunks": caps.CHUNKS, "decode": "all"})
        model = VigilNet(st["sv_chunks"], st["decode"], st.get("monitor_chunks", 0),
                         st.get("decode_neighbours", caps.K_AA))
        features = ck.get("features", ck.get("train_info", {}).get("features", "v1"))
        model.load_state_dict(ck["model"])
        train = dict(ck.get("train_info", {}))
        train["commit"] = train.get("commit") or git_commit()
        train["checkpoint_epoch"] = ck.get("epoch")
        train["val"] = ck.get("val", {})
    cfg = export(model, a.out, train, features)
    size = os.path.getsize(os.path.join(a.out, "model.safetensors"))
    print(f"wrote {a.out}/model.safetensors ({size / 1e6:.2f} MB, {len(cfg['tensors'])} tensors) and model.json")


if __name__ == "__main__":
    main()
