"""Synthetic scenes in the dataset shard format, for development before `vigil dataset` exists.

Plausible geometry, not the simulator: a main road of 1–4 lanes (straight or of constant
curvature), optional oncoming lanes, optionally a signalised crossing road with connectors,
stop lines and a crosswalk; vehicles that follow their lane with IDM (leaders, red lights,
pedestrians on the crosswalk, obstacles in the lane), a few lane changes, cyclists near the
kerb, pedestrians on the sidewalk and the crosswalk, parked cars on the shoulder. The ego
drives its route lane with IDM. Featurised with the NumPy port of features.rs and written as
`shard_XXXXX.safetensors` with exactly the tensors of `services/model/src/dataset.rs`.

    python -m vigil_train.synth --out $DATA/synth_train --samples 50000 --seed 1
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import features
from .caps import (AGENT_CYCLIST, AGENT_PEDESTRIAN, AGENT_VEHICLE, HISTORY, HORIZON,
                   KIND_CONNECTOR, KIND_CROSSWALK, KIND_LANE, LANE_END, LANE_INTERSECTION,
                   LANE_ROUTE, LANE_STOP_LINE, LIGHT_GREEN, LIGHT_NONE, LIGHT_RED, LIGHT_YELLOW,
                   MAX_AGENTS, MAX_LANE_POINTS, MAX_OBSTACLES)
from .data import write_shard

DT = 0.1
STEPS = HISTORY + HORIZON          # t = -2.0 … +8.0 s
NOW = HISTORY - 1
LANE_W = 3.5
SPACING = 2.0

SCENARIO_TYPES = ["straight", "curve", "intersection", "stationary", "crosswalk", "obstacle"]


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


# ----------------------------------------------------------------------------- geometry

@dataclass
class Track:
    """A path parameterised by progress σ (m); `lat` is an offset to the left of travel."""
    kind: str                # "road" (main road, curvature kappa) or "line"
    kappa: float = 0.0
    offset: float = 0.0      # lateral offset of the lane from the road centre line (road left)
    direction: int = 1       # +1 along the road's s, -1 against (oncoming)
    origin: tuple = (0.0, 0.0)
    heading0: float = 0.0

    def pose(self, sig, lat):
        sig = np.asarray(sig, float)
        lat = np.broadcast_to(np.asarray(lat, float), sig.shape)
        if self.kind == "line":
            c, s = math.cos(self.heading0), math.sin(self.heading0)
            x = self.origin[0] + c * sig - s * lat
            y = self.origin[1] + s * sig + c * lat
            return x, y, np.full(sig.shape, self.heading0)
        sr = self.direction * sig                       # road arc length
        l = self.offset + self.direction * lat          # offset to the road's left
        k = self.kappa
        psi = k * sr
        if abs(k) < 1e-9:
            x, y = sr, l
        else:
            x = np.sin(psi) / k - l * np.sin(psi)
            y = (1 - np.cos(psi)) / k + l * np.cos(psi)
        hd = psi + (0.0 if self.direction > 0 else np.pi)
        return x, y, hd


@dataclass
class Lanes:
    xy: list = field(default_factory=list)
    lane: list = field(default_factory=list)
    hw: list = field(default_factory=list)
    speed: list = field(default_factory=list)
    flags: list = field(default_factory=list)
    light: list = field(default_factory=list)
    kind: list = field(default_factory=list)
    next_id: int = 1

    def add(self, track: Track, s0: float, s1: float, speed: float, flags=0, light_fn=None,
            kind=KIND_LANE, end_flags=0):
        n = max(2, int(round((s1 - s0) / SPACING)) + 1)
        sig = np.linspace(s0, s1, n)
        x, y, _ = track.pose(sig, 0.0)
        lid = self.next_id
        self.next_id += 1
        for j in range(n):
            f = flags | ((LANE_END | end_flags) if j == n - 1 else 0)
            self.xy.append((x[j], y[j]))
            self.lane.append(lid)
            self.hw.append(LANE_W / 2)
            self.speed.append(speed)
            self.flags.append(f)
            self.light.append(light_fn(sig[j]) if light_fn else LIGHT_NONE)
            self.kind.append(kind)
        return lid


# ----------------------------------------------------------------------------- agents

@dataclass
class Mover:
    track: int
    sig: float
    v: float
    v0: float
    kind: int
    length: float
    width: float
    idm: bool = True
    a_max: float = 1.5
    b: float = 2.0
    headway: float = 1.4
    s_min: float = 2.5
    lc_track: int = -1       # lane change target track
    lc_t0: float = 0.0
    lc_dur: float = 4.0
    lc_delta: float = 0.0
    obeys_light: bool = True


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def simulate(movers, stoppers, tracks):
    """IDM along tracks. stoppers: per track a list of (σ, active(t_index, σ_agent) -> bool)."""
    n = len(movers)
    sig = np.array([m.sig for m in movers], float)
    v = np.array([m.v for m in movers], float)
    v0 = np.array([max(m.v0, 0.1) for m in movers])
    amax = np.array([m.a_max for m in movers])
    bb = np.array([m.b for m in movers])
    hw = np.array([m.headway for m in movers])
    smin = np.array([m.s_min for m in movers])
    ln = np.array([m.length for m in movers])
    idm = np.array([m.idm for m in movers])
    tr0 = np.array([m.track for m in movers])
    lct = np.array([m.lc_track for m in movers])
    lc0 = np.array([m.lc_t0 for m in movers])
    lcd = np.array([m.lc_dur for m in movers])
    out_sig = np.zeros((STEPS, n))
    out_lat_frac = np.zeros((STEPS, n))
    for k in range(STEPS):
        t = (k - NOW) * DT
        frac = np.where(lct >= 0, smoothstep((t - lc0) / lcd), 0.0)
        out_sig[k] = sig
        out_lat_frac[k] = frac
        track = np.where((lct >= 0) & (frac > 0.5), lct, tr0)
        # leaders among movers on the same track (all road lanes of one direction share σ)
        same = track[:, None] == track[None, :]
        gap = sig[None, :] - sig[:, None] - (ln[:, None] + ln[None, :]) / 2
        gap = np.where(same & (gap > -0.5 * ln[:, None]) & ~np.eye(n, dtype=bool), gap, np.inf)
        j = np.argmin(gap, axis=1)
        g = gap[np.arange(n), j]
        vl = np.where(np.isfinite(g), v[j], 0.0)
        # static stoppers (stop lines, crosswalks, obstacles in the lane)
        if stoppers:
            for i in np.nonzero(idm)[0]:
                for (s_stop, active) in stoppers.get(int(track[i]), ()):
                    gs = s_stop - sig[i] - ln[i] / 2
                    if -0.5 < gs < g[i] and active(k, i, sig[i], v[i]):
                        g[i] = gs
                        vl[i] = 0.0
        g = np.maximum(g, 0.1)
        s_star = smin + v * hw + v * (v - vl) / (2 * np.sqrt(amax * bb))
        a = amax * (1 - (v / v0) ** 4 - (np.maximum(s_star, 0) / g) ** 2)
        a = np.clip(a, -8.0, amax)
        a = np.where(idm, a, 0.0)
        v = np.maximum(v + a * DT, 0.0)
        sig = sig + v * DT
    return out_sig, out_lat_frac


def poses(movers, tracks, sig, frac):
    """Scene-frame positions [n, STEPS, 2] and headings [n, STEPS]."""
    n = len(movers)
    xy = np.zeros((n, STEPS, 2))
    yaw = np.zeros((n, STEPS))
    for i, m in enumerate(movers):
        lat = 0.0
        if m.lc_track >= 0:
            lat = frac[:, i] * m.lc_delta
        x, y, hd = tracks[m.track].pose(sig[:, i], lat)
        xy[i, :, 0], xy[i, :, 1] = x, y
        d = np.gradient(xy[i], axis=0)
        sp = np.hypot(d[:, 0], d[:, 1]) / DT
        yaw[i] = np.where(sp > 0.5, np.arctan2(d[:, 1], d[:, 0]), hd)
    return xy, yaw


# ----------------------------------------------------------------------------- scenes

def make_scene(rng: np.random.Generator):
    stype = int(rng.choice(len(SCENARIO_TYPES), p=[0.25, 0.2, 0.25, 0.1, 0.1, 0.1]))
    name = SCENARIO_TYPES[stype]
    curved = name == "curve"
    inter = name == "intersection"
    n_fwd = int(rng.integers(1, 4))
    n_back = int(rng.integers(0, 3)) if n_fwd + 2 <= 4 else int(rng.integers(0, 2))
    limit = float(rng.choice([8.3, 11.1, 13.9, 16.7, 22.2, 27.8]))
    kappa = 0.0
    if curved:
        kappa = float(rng.uniform(1 / 400, 1 / 80) * rng.choice([-1, 1]))
        limit = min(limit, math.sqrt(2.5 / abs(kappa)))
    if inter:
        limit = min(limit, 16.7)
    ego_lane = int(rng.integers(0, n_fwd))
    s_back, s_fwd = -90.0, 60.0 + 10.0 * limit * 1.15

    tracks: list[Track] = []
    fwd_ids, back_ids = [], []
    for l in range(n_fwd):
        tracks.append(Track("road", kappa, offset=-(l + 0.5) * LANE_W + n_fwd * LANE_W / 2, direction=1))
        fwd_ids.append(len(tracks) - 1)
    for l in range(n_back):
        tracks.append(Track("road", kappa, offset=n_fwd * LANE_W / 2 + (l + 0.5) * LANE_W, direction=-1))
        back_ids.append(len(tracks) - 1)
    right_edge = tracks[fwd_ids[-1]].offset - LANE_W / 2
    left_edge = (tracks[back_ids[-1]].offset if back_ids else tracks[fwd_ids[0]].offset) + LANE_W / 2

    lanes = Lanes()
    stoppers: dict[int, list] = {}
    route = []
    main_light = LIGHT_NONE
    s_x = None
    cross_ids = []
    cw_sig = None          # crosswalk position on the main road (road s)
    ped_cross = []         # (mover index) pedestrians on the crosswalk

    if inter:
        s_x = float(rng.uniform(15, 70))
        main_light = int(rng.choice([LIGHT_NONE, LIGHT_GREEN, LIGHT_RED, LIGHT_YELLOW], p=[0.15, 0.4, 0.35, 0.1]))
        cross_light = {LIGHT_NONE: LIGHT_NONE, LIGHT_GREEN: LIGHT_RED, LIGHT_YELLOW: LIGHT_RED,
                       LIGHT_RED: LIGHT_GREEN}[main_light]
        margin = 2.0
        cross_half = LANE_W + margin                       # the crossing road: 2 lanes
        # crossing road: straight, perpendicular at s_x (road frame), one lane each way
        tracks.append(Track("line", origin=(s_x + LANE_W / 2, 0.0), heading0=math.pi / 2))
        tracks.append(Track("line", origin=(s_x - LANE_W / 2, 0.0), heading0=-math.pi / 2))
        cross_ids = [len(tracks) - 2, len(tracks) - 1]
        stop_main = s_x - cross_half
        exit_main = s_x + cross_half

        def mk_light(light, s_stop):
            return lambda sg: light if (s_stop - 40 <= sg <= s_stop + 2 * cross_half + 0.1) else LIGHT_NONE

        for idx in fwd_ids + back_ids:
            tr = tracks[idx]
            if tr.direction > 0:
                a0, a1, b0, b1 = s_back, stop_main, exit_main, s_fwd
            else:
                a0, a1, b0, b1 = -s_fwd, -exit_main, -stop_main, -s_back
            stop_flag = LANE_STOP_LINE if main_light != LIGHT_NONE else 0
            is_route = idx == fwd_ids[ego_lane]
            rf = LANE_ROUTE if is_route else 0
            id_a = lanes.add(tr, a0, a1, limit, rf, mk_light(main_light, a1), end_flags=stop_flag)
            id_c = lanes.add(tr, a1, b0, limit, rf | LANE_INTERSECTION, mk_light(main_light, a1), kind=KIND_CONNECTOR)
            id_b = lanes.add(tr, b0, b1, limit, rf)
            if is_route:
                route = [id_a, id_c, id_b]
            if main_light in (LIGHT_RED, LIGHT_YELLOW):
                stoppers.setdefault(idx, []).append((a1, None))
        y_lo, y_hi = right_edge - margin, left_edge + margin
        for idx in cross_ids:
            tr = tracks[idx]
            sgn = 1 if tr.heading0 > 0 else -1
            a0, a1 = (-80.0, y_lo) if sgn > 0 else (-80.0, -y_hi)
            b0, b1 = (y_hi, 80.0) if sgn > 0 else (-y_lo, 80.0)
            stop_flag = LANE_STOP_LINE if cross_light != LIGHT_NONE else 0
            lanes.add(tr, a0, a1, 13.9, 0, mk_light(cross_light, a1), end_flags=stop_flag)
            lanes.add(tr, a1, b0, 13.9, LANE_INTERSECTION, mk_light(cross_light, a1), kind=KIND_CONNECTOR)
            lanes.add(tr, b0, b1, 13.9, 0)
            if cross_light in (LIGHT_RED, LIGHT_YELLOW):
                stoppers.setdefault(idx, []).append((a1, None))
        if rng.random() < 0.6:
            cw_sig = exit_main + 3.0
    else:
        for idx in fwd_ids + back_ids:
            tr = tracks[idx]
            a0, a1 = (s_back, s_fwd) if tr.direction > 0 else (-s_fwd, -s_back)
            is_route = idx == fwd_ids[ego_lane]
            lid = lanes.add(tr, a0, a1, limit, LANE_ROUTE if is_route else 0)
            if is_route:
                route = [lid]
        if name == "crosswalk":
            cw_sig = float(rng.uniform(15, 60))

    if cw_sig is not None:
        # crosswalk: a "lane" across the road, kind Crosswalk
        cw_track = Track("line", origin=tuple(np.array(tracks[fwd_ids[0]].pose(np.array([cw_sig]), -tracks[fwd_ids[0]].offset)[:2]).ravel()),
                         heading0=float(kappa * cw_sig + math.pi / 2))
        tracks.append(cw_track)
        cw_idx = len(tracks) - 1
        lanes.add(cw_track, right_edge - 1.0, left_edge + 1.0, 2.0, 0, kind=KIND_CROSSWALK)

    # --- movers
    movers: list[Mover] = []
    ego_track = fwd_ids[ego_lane]
    ego_v0 = limit * float(rng.uniform(0.8, 1.05))
    ego_v = ego_v0 * float(rng.uniform(0.5, 1.0)) if name != "stationary" else float(rng.uniform(0, 3))
    movers.append(Mover(ego_track, 0.0, ego_v, ego_v0, AGENT_VEHICLE, 4.8, 1.9, a_max=1.8, b=2.5))

    def add_vehicle(tr, sig, v0, v=None):
        truck = rng.random() < 0.1
        length = float(rng.uniform(8, 12) if truck else rng.uniform(4.0, 5.2))
        width = float(rng.uniform(2.3, 2.6) if truck else rng.uniform(1.7, 2.0))
        if v is None:
            v = v0 * float(rng.uniform(0.6, 1.0))
        movers.append(Mover(tr, sig, v, v0, AGENT_VEHICLE, length, width,
                            a_max=float(rng.uniform(1.0, 2.0)), b=float(rng.uniform(1.5, 3.0)),
                            headway=float(rng.uniform(1.0, 2.0)), s_min=float(rng.uniform(2.0, 3.5)),
                            obeys_light=rng.random() < 0.97))

    density = float(rng.uniform(0.2, 1.0))
    for idx in fwd_ids + back_ids:
        tr = tracks[idx]
        lo, hi = (-70.0, 130.0) if tr.direction > 0 else (-130.0, 70.0)
        sg = lo + float(rng.uniform(0, 20))
        while sg < hi and len(movers) < MAX_AGENTS:
            if rng.random() < density:
                if not (idx == ego_track and abs(sg) < 12.0):
                    v0 = limit * float(rng.uniform(0.7, 1.1))
                    v = None
                    if name == "stationary" and idx == ego_track and sg > 0:
                        v = float(rng.uniform(0, 1.0))
                    add_vehicle(idx, sg, v0, v)
            sg += float(rng.uniform(10, 35))
    for idx in cross_ids:
        sg = -70.0 + float(rng.uniform(0, 20))
        while sg < 70 and len(movers) < MAX_AGENTS:
            if rng.random() < density * 0.7:
                add_vehicle(idx, sg, 11.0 * float(rng.uniform(0.7, 1.1)))
            sg += float(rng.uniform(10, 30))

    # lane changes among forward lanes
    for i, m in enumerate(movers[1:], start=1):
        if m.track in fwd_ids and n_fwd > 1 and rng.random() < 0.12:
            li = fwd_ids.index(m.track)
            tgt = li + int(rng.choice([-1, 1]))
            if 0 <= tgt < n_fwd:
                m.lc_track = fwd_ids[tgt]
                m.lc_t0 = float(rng.uniform(-3.0, 5.0))
                m.lc_dur = float(rng.uniform(3.0, 5.0))
                m.lc_delta = tracks[fwd_ids[tgt]].offset - tracks[m.track].offset

    # cyclists near the right kerb
    if rng.random() < 0.2:
        tr = Track("road", kappa, offset=right_edge + 0.8, direction=1)
        tracks.append(tr)
        for _ in range(int(rng.integers(1, 3))):
            if len(movers) < MAX_AGENTS:
                v0 = float(rng.uniform(3.5, 7.0))
                movers.append(Mover(len(tracks) - 1, float(rng.uniform(-40, 80)), v0 * 0.9, v0,
                                    AGENT_CYCLIST, 1.8, 0.6, a_max=1.0))

    # pedestrians on the sidewalks (constant speed)
    if rng.random() < 0.5:
        for side in (right_edge - 2.5, left_edge + 2.5):
            tr = Track("road", kappa, offset=side, direction=int(rng.choice([-1, 1])))
            tracks.append(tr)
            for _ in range(int(rng.integers(0, 4))):
                if len(movers) < MAX_AGENTS:
                    v = float(rng.uniform(0.8, 1.7))
                    s0 = float(rng.uniform(-40, 70)) * tr.direction
                    movers.append(Mover(len(tracks) - 1, s0, v, v, AGENT_PEDESTRIAN, 0.5, 0.5, idm=False))

    # pedestrians on the crosswalk, and the vehicles that yield to them
    if cw_sig is not None:
        width = left_edge - right_edge + 2.0
        for _ in range(int(rng.integers(1, 4))):
            if len(movers) >= MAX_AGENTS:
                break
            v = float(rng.uniform(1.0, 1.7))
            # start somewhere before or on the crosswalk (in time: −2 s .. +4 s to arrive)
            s0 = right_edge - 1.0 - float(rng.uniform(-width * 0.8, 6.0))
            sgn = int(rng.choice([-1, 1]))
            tr = Track("line", origin=cw_track.origin, heading0=cw_track.heading0 if sgn > 0 else cw_track.heading0 + math.pi)
            tracks.append(tr)
            start = s0 if sgn > 0 else -(left_edge + 1.0 + float(rng.uniform(-width * 0.8, 6.0)))
            movers.append(Mover(len(tracks) - 1, start, v, v, AGENT_PEDESTRIAN, 0.5, 0.5, idm=False))
            ped_cross.append(len(movers) - 1)

    # obstacles: parked cars on the shoulder, sometimes something in a lane
    obs = []
    if rng.random() < 0.5 or name == "obstacle":
        for _ in range(int(rng.integers(1, 6))):
            sg = float(rng.uniform(-30, 120))
            x, y, hd = tracks[fwd_ids[-1]].pose(np.array([sg]), -(LANE_W / 2 + 1.1))
            obs.append((float(x[0]), float(y[0]), float(hd[0]), float(rng.uniform(4.2, 5.0)), 1.9))
    if name == "obstacle":
        li = int(rng.integers(0, n_fwd))
        sg = float(rng.uniform(25, 90))
        x, y, hd = tracks[fwd_ids[li]].pose(np.array([sg]), float(rng.uniform(-0.5, 0.5)))
        obs.append((float(x[0]), float(y[0]), float(hd[0]), float(rng.uniform(0.5, 4.8)), float(rng.uniform(0.5, 2.0))))
        stoppers.setdefault(fwd_ids[li], []).append((sg - 1.5, "always"))

    # --- stopper activation rules
    for idx, lst in stoppers.items():
        new = []
        for (s_stop, kind) in lst:
            if kind == "always":
                new.append((s_stop, lambda k, i, sa, va: True))
            else:
                # stop for the light unless too close to stop comfortably at the start
                decided = {}

                def rule(k, i, sa, va, s_stop=s_stop, decided=decided):
                    if i not in decided:
                        gap = s_stop - sa - movers[i].length / 2
                        decided[i] = movers[i].obeys_light and (gap > 0 and va * va / (2 * max(gap, 0.1)) < 4.0)
                    return decided[i]
                new.append((s_stop, rule))
        stoppers[idx] = new

    # two-pass: pedestrians first (they don't react), then vehicles yield to crosswalk occupancy
    sig, frac = simulate(movers, {}, tracks) if ped_cross else (None, None)
    if ped_cross:
        pxy, _ = poses(movers, tracks, sig, frac)
        occ = np.zeros(STEPS, bool)
        cw_t = tracks[cw_idx]
        for i in ped_cross:
            # projection on the crosswalk axis (σ of the crosswalk track)
            c, s = math.cos(cw_t.heading0), math.sin(cw_t.heading0)
            rel = pxy[i] - np.array(cw_t.origin)
            along = rel[:, 0] * c + rel[:, 1] * s
            occ |= (along > right_edge - 1.5) & (along < left_edge + 1.5)
        for idx in fwd_ids + back_ids:
            tr = tracks[idx]
            s_cw = (cw_sig - 3.0) if tr.direction > 0 else (-cw_sig - 3.0)
            stoppers.setdefault(idx, []).append(
                (s_cw, lambda k, i, sa, va, occ=occ: bool(occ[min(k + 10, STEPS - 1)] or occ[k])))
    sig, frac = simulate(movers, stoppers, tracks)
    xy, yaw = poses(movers, tracks, sig, frac)

    # --- world placement: random rotation and offset
    th = float(rng.uniform(-math.pi, math.pi))
    off = rng.uniform(-800, 800, size=2)
    c, s = math.cos(th), math.sin(th)
    Rm = np.array([[c, -s], [s, c]])

    def place(p):
        return np.asarray(p) @ Rm.T + off

    xy = place(xy)
    yaw = wrap(yaw + th)
    lp_xy = place(np.array(lanes.xy)) if lanes.xy else np.zeros((0, 2))
    ob = np.array(obs) if obs else np.zeros((0, 5))
    if len(ob):
        ob[:, :2] = place(ob[:, :2])
        ob[:, 2] = wrap(ob[:, 2] + th)

    n_lp = min(len(lanes.xy), MAX_LANE_POINTS)
    scene = {
        "ego_hist": np.concatenate((xy[0, :HISTORY], yaw[0, :HISTORY, None]), -1),
        "ego_valid": np.ones(HISTORY, bool),
        "ego_size": (4.8, 1.9),
        "ego_fut": xy[0, HISTORY:],
        "lp_xy": lp_xy[:n_lp],
        "lp_lane": np.array(lanes.lane, np.uint32)[:n_lp],
        "lp_half_width": np.array(lanes.hw, np.float32)[:n_lp],
        "lp_speed": np.array(lanes.speed, np.float32)[:n_lp],
        "lp_flags": np.array(lanes.flags, np.uint8)[:n_lp],
        "lp_light": np.array(lanes.light, np.uint8)[:n_lp],
        "lp_kind": np.array(lanes.kind, np.uint8)[:n_lp],
        "ob_xy": ob[:MAX_OBSTACLES, :2],
        "ob_yaw": ob[:MAX_OBSTACLES, 2],
        "ob_size": ob[:MAX_OBSTACLES, 3:5],
        "route": np.array(route, np.uint32),
    }
    others = movers[1:]
    na = len(others)
    valid = np.ones((na, HISTORY), bool)
    fut_valid = np.ones((na, HORIZON), bool)
    for i in range(na):
        u = rng.random()
        if u < 0.08:
            valid[i, :int(rng.integers(1, HISTORY))] = False
        elif u < 0.11:
            valid[i, int(rng.integers(1, HISTORY - 1))] = False
        if rng.random() < 0.05:
            fut_valid[i, int(rng.integers(5, HORIZON)):] = False
    scene.update({
        "ag_hist": np.concatenate((xy[1:, :HISTORY], yaw[1:, :HISTORY, None]), -1) if na else np.zeros((0, HISTORY, 3)),
        "ag_valid": valid,
        "ag_id": np.arange(100, 100 + na, dtype=np.uint32),
        "ag_kind": np.array([m.kind for m in others], np.uint8),
        "ag_size": np.array([(m.length, m.width) for m in others], np.float32).reshape(na, 2),
        "ag_fut": xy[1:, HISTORY:] if na else np.zeros((0, HORIZON, 2)),
        "ag_fut_valid": fut_valid,
    })
    return scene, stype


def make_sample(seed: int, index: int, edit=None):
    """(input, target, meta) of synthetic sample `index` of `seed`; `edit(scene)` may change
    the scene before featurisation."""
    rng = np.random.default_rng([seed, index])
    scene, stype = make_scene(rng)
    if edit is not None:
        edit(scene)
    inp = features.build(scene)
    tgt = features.build_target(scene, inp)
    meta = np.array([seed, stype, index, 0], np.uint32)
    return inp, tgt, meta


def strip_map(scene: dict) -> None:
    """Remove every lane point, the route and the obstacles (an open area)."""
    for k in ("lp_xy", "lp_lane", "lp_half_width", "lp_speed", "lp_flags", "lp_light", "lp_kind"):
        scene[k] = scene[k][:0]
    scene["route"] = scene["route"][:0]
    for k in ("ob_xy", "ob_yaw", "ob_size"):
        scene[k] = scene[k][:0]


def write_dataset(out: str, samples: int, seed: int, shard_size: int = 1024, start: int = 0,
                  progress: bool = True):
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    shard = []
    k = 0
    it = range(start, start + samples)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc=f"synth {out}", unit="sample")
    for idx in it:
        shard.append(make_sample(seed, idx))
        if len(shard) == shard_size:
            write_shard(os.path.join(out, f"shard_{start // shard_size + k:05d}.safetensors"), shard)
            k += 1
            shard = []
    if shard:
        write_shard(os.path.join(out, f"shard_{start // shard_size + k:05d}.safetensors"), shard)
    return time.time() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--samples", type=int, required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--shard-size", type=int, default=1024)
    ap.add_argument("--start", type=int, default=0, help="first sample index (for parallel writers; a multiple of --shard-size)")
    a = ap.parse_args()
    dt = write_dataset(a.out, a.samples, a.seed, a.shard_size, a.start)
    print(f"wrote {a.samples} samples to {a.out} in {dt:.1f} s")


if __name__ == "__main__":
    main()
