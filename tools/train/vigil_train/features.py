"""A NumPy port of `services/model/src/features.rs` (SceneInput -> ModelInput).

Used only for synthetic data while the simulator's `vigil dataset` does not exist; the real
dataset is featurised by the Rust code, which stays the single source of truth. The selection
rules are the same: ego in slot 0, then the nearest agents within SV_RADIUS (valid now), the
nearest MODEL_LANES lane points, route points from two behind the ego's nearest route point,
the nearest obstacles within SV_RADIUS, and per-agent neighbourhoods (stable sorts by squared
distance, ties by index).

A scene is a dict of NumPy arrays:
  ego_hist [H,3] (x, y, yaw), ego_valid [H] bool, ego_size (length, width)
  ag_hist [A,H,3], ag_valid [A,H] bool, ag_id [A] u32, ag_kind [A] u8, ag_size [A,2]
  lp_xy [P,2], lp_lane [P] u32, lp_half_width [P], lp_speed [P], lp_flags [P] u8,
  lp_light [P] u8, lp_kind [P] u8
  ob_xy [Q,2], ob_yaw [Q], ob_size [Q,2]
  route [r] u32 (lane ids)
and, for targets, ego_fut [T,2], ag_fut [A,T,2], ag_fut_valid [A,T] (scene frame).
"""

from __future__ import annotations

import numpy as np

from .caps import (AA_RADIUS, AGENT_ATTR, AGENT_CYCLIST, AGENT_PEDESTRIAN, AGENT_VEHICLE,
                   INPUT_FIELDS, K_AA, K_LA, K_OBS, KIND_CROSSWALK, LA_RADIUS, LANE_END,
                   LANE_INTERSECTION, LANE_ROUTE, LANE_STOP_LINE, LIGHT_GREEN, LIGHT_RED,
                   LIGHT_YELLOW, MAX_SV, MODEL_AGENTS, MODEL_LANES, MODEL_OBSTACLES,
                   MODEL_ROUTE, OBS_RADIUS, SV_RADIUS, TARGET_FIELDS, H, T)

F32 = np.float32


def empty_input() -> dict:
    out = {k: np.zeros(shape, dtype) for k, (dtype, shape) in INPUT_FIELDS.items()}
    out["agent_index"][:] = -1
    out["aa_index"][:] = -1
    out["la_index"][:] = -1
    out["obs_index"][:] = -1
    return out


def _order(d2: np.ndarray) -> np.ndarray:
    """Indices sorted by distance, ties by index (a stable sort)."""
    return np.argsort(d2.astype(F32), kind="stable")


def _lane_dir(xy, lane, flags, j) -> np.ndarray:
    n = len(lane)
    end = flags[j] & LANE_END != 0
    if not end and j + 1 < n and lane[j + 1] == lane[j]:
        return (xy[j + 1] - xy[j]).astype(F32)
    if j > 0 and lane[j - 1] == lane[j] and flags[j - 1] & LANE_END == 0:
        return (xy[j] - xy[j - 1]).astype(F32)
    return np.zeros(2, F32)


def _light(light: int):
    return [float(light == LIGHT_GREEN), float(light == LIGHT_YELLOW), float(light == LIGHT_RED)]


def build(scene: dict) -> dict:
    out = empty_input()
    origin = scene["ego_hist"][H - 1, :2].astype(F32)
    out["origin"][:] = origin

    def write_agent(slot, valid, hist, attr):
        v = valid.astype(bool)
        out["agent_xy"][slot][v] = (hist[v, :2].astype(F32) - origin)
        out["agent_valid"][slot][v] = 1.0
        out["agent_yaw"][slot] = hist[H - 1, 2]
        out["agent_attr"][slot] = attr
        out["agent_mask"][slot] = 1.0

    el, ew = scene["ego_size"]
    write_agent(0, scene["ego_valid"], scene["ego_hist"], [el, ew, 1.0, 0.0, 0.0])
    out["agent_id"][0] = 0xFFFFFFFF

    a_hist, a_valid = scene["ag_hist"], scene["ag_valid"]
    cand = np.nonzero(a_valid[:, H - 1])[0]
    d2 = ((a_hist[cand, H - 1, :2].astype(F32) - origin) ** 2).sum(-1)
    keep = d2 <= SV_RADIUS * SV_RADIUS
    cand, d2 = cand[keep], d2[keep]
    chosen = cand[_order(d2)][:MAX_SV]
    for slot0, i in enumerate(chosen):
        slot = slot0 + 1
        kind = int(scene["ag_kind"][i])
        onehot = [float(kind == AGENT_VEHICLE), float(kind == AGENT_PEDESTRIAN), float(kind == AGENT_CYCLIST)]
        length, width = scene["ag_size"][i]
        write_agent(slot, a_valid[i], a_hist[i], [length, width] + onehot)
        out["agent_index"][slot] = i
        out["agent_id"][slot] = scene["ag_id"][i]
    n_agents = 1 + len(chosen)
    out["num_agents"][...] = n_agents

    # Lane points.
    lxy, lane, flags = scene["lp_xy"].astype(F32), scene["lp_lane"], scene["lp_flags"]
    d2 = ((lxy - origin) ** 2).sum(-1)
    lanes = _order(d2)[:MODEL_LANES]
    for l, j in enumerate(lanes):
        out["lane_xy"][l] = lxy[j] - origin
        out["lane_dir"][l] = _lane_dir(lxy, lane, flags, j)
        f = int(flags[j])
        out["lane_attr"][l] = [float(f & LANE_ROUTE != 0), float(f & LANE_INTERSECTION != 0),
                               float(scene["lp_kind"][j] == KIND_CROSSWALK)] + _light(int(scene["lp_light"][j])) + [
            scene["lp_speed"][j] / 10.0, scene["lp_half_width"][j] / 2.0]
        out["lane_mask"][l] = 1.0
    n_lanes = len(lanes)
    out["num_lanes"][...] = n_lanes

    # Route.
    route_pts = []
    for rid in scene["route"]:
        route_pts.extend(np.nonzero(lane == rid)[0].tolist())
    if not route_pts:
        ok = np.nonzero(scene["lp_kind"] != KIND_CROSSWALK)[0]
        if len(ok):
            j = ok[np.argmin(d2[ok])]
            route_pts = np.nonzero(lane == lane[j])[0].tolist()
    nearest = start = 0
    if route_pts:
        rp = np.array(route_pts)
        nearest = int(_order(d2[rp])[0])
        start = max(nearest - 2, 0)
        n_route = min(len(rp) - start, MODEL_ROUTE)
        for r in range(n_route):
            j = rp[start + r]
            out["route_xy"][r] = lxy[j] - origin
            out["route_dir"][r] = _lane_dir(lxy, lane, flags, j)
            f = int(flags[j])
            out["route_attr"][r] = _light(int(scene["lp_light"][j])) + [
                scene["lp_speed"][j] / 10.0, float((f & LANE_STOP_LINE != 0) and (f & LANE_END != 0))]
            out["route_mask"][r] = 1.0
        out["num_route"][...] = n_route

    # Obstacles.
    oxy = scene["ob_xy"].astype(F32)
    if len(oxy):
        d2o = ((oxy - origin) ** 2).sum(-1)
        cand = np.nonzero(d2o <= SV_RADIUS * SV_RADIUS)[0]
        obs = cand[_order(d2o[cand])][:MODEL_OBSTACLES]
    else:
        obs = np.zeros(0, int)
    for k, j in enumerate(obs):
        out["obs_xy"][k] = oxy[j] - origin
        out["obs_yaw"][k] = scene["ob_yaw"][j]
        out["obs_size"][k] = scene["ob_size"][j]
        out["obs_mask"][k] = 1.0
    n_obs = len(obs)
    out["num_obstacles"][...] = n_obs

    # Neighbourhoods (the ego's by closest approach / distance to the route ahead, as
    # features.rs: ego_approach, ego_obstacle_key).
    cur = out["agent_xy"][:n_agents, H - 1]
    n_route = int(out["num_route"])
    ahead = min(nearest - start, n_route)
    for i in range(n_agents):
        p = cur[i]
        d2a = ((cur - p) ** 2).sum(-1)
        d2a[i] = np.inf
        if i == 0:
            key = ego_approach(out, n_agents)
            cand = np.arange(1, n_agents)
            nb = cand[_order(key[cand])][:K_AA]
        else:
            cand = np.nonzero(d2a <= AA_RADIUS * AA_RADIUS)[0]
            nb = cand[_order(d2a[cand])][:K_AA]
        out["aa_index"][i, :len(nb)] = nb
        d2l = ((out["lane_xy"][:n_lanes] - p) ** 2).sum(-1)
        cand = np.nonzero(d2l <= LA_RADIUS * LA_RADIUS)[0]
        nb = cand[_order(d2l[cand])][:K_LA]
        out["la_index"][i, :len(nb)] = nb
        if n_obs:
            d2b = ((out["obs_xy"][:n_obs] - p) ** 2).sum(-1)
            if i == 0:
                cand = np.nonzero(d2b <= SV_RADIUS * SV_RADIUS)[0]
                key = np.array([ego_obstacle_key(out, o, ahead, n_route) for o in range(n_obs)], F32)
                nb = cand[_order(key[cand])][:K_OBS]
            else:
                cand = np.nonzero(d2b <= OBS_RADIUS * OBS_RADIUS)[0]
                nb = cand[_order(d2b[cand])][:K_OBS]
            out["obs_index"][i, :len(nb)] = nb
    return out


def _velocity(out, i):
    v = out["agent_valid"][i]
    if v[H - 1] == 0 or v[H - 2] == 0:
        return np.zeros(2, F32)
    return ((out["agent_xy"][i, H - 1] - out["agent_xy"][i, H - 2]) / F32(0.1)).astype(F32)


def ego_approach(out, n_agents):
    """Squared closest approach to the ego under constant velocity over 3 s (t = 0, 0.5, … 3)."""
    key = np.full(n_agents, np.inf, F32)
    p0, v0 = out["agent_xy"][0, H - 1], _velocity(out, 0)
    for j in range(1, n_agents):
        r = out["agent_xy"][j, H - 1] - p0
        u = _velocity(out, j) - v0
        best = np.inf
        for k in range(7):
            t = F32(k * 0.5)
            x, y = r[0] + u[0] * t, r[1] + u[1] * t
            best = min(best, float(F32(x * x + y * y)))
        key[j] = best
    return key


def _seg_d2(q, a, b):
    e = b - a
    l2 = float(e @ e)
    t = min(max(float((q - a) @ e) / l2, 0.0), 1.0) if l2 > 0 else 0.0
    c = a + F32(t) * e
    return float(((q - c) ** 2).sum())


def ego_obstacle_key(out, o, ahead, n_route):
    """Squared distance of obstacle o to the ego or the route polyline ahead (the smaller)."""
    q = out["obs_xy"][o]
    best = float(((q - out["agent_xy"][0, H - 1]) ** 2).sum())
    if ahead < n_route:
        best = min(best, float(((q - out["route_xy"][ahead]) ** 2).sum()))
    for r in range(ahead, n_route - 1):
        best = min(best, _seg_d2(q, out["route_xy"][r], out["route_xy"][r + 1]))
    return best


def build_target(scene: dict, inp: dict) -> dict:
    tgt = {k: np.zeros(shape, dtype) for k, (dtype, shape) in TARGET_FIELDS.items()}
    origin = inp["origin"]
    tgt["fut_xy"][0] = scene["ego_fut"].astype(F32) - origin
    tgt["fut_valid"][0] = 1.0
    for slot in range(1, MODEL_AGENTS):
        i = inp["agent_index"][slot]
        if i < 0:
            continue
        v = scene["ag_fut_valid"][i].astype(bool)
        tgt["fut_xy"][slot][v] = scene["ag_fut"][i][v].astype(F32) - origin
        tgt["fut_valid"][slot][v] = 1.0
    return tgt
