#!/usr/bin/env python3
"""Render one moment of a vigil recording (MCAP) to a PNG, the way a viewer shows it.

It reads the file with the `mcap` package and decodes the Foxglove channels (`/scene`,
`/scene/lanes`, `/active`, `/plan/candidates`, `/verdict/predictions`: `foxglove.SceneUpdate`;
`/log`: `foxglove.Log`) from the protobuf schemas embedded in the file with
`mcap-protobuf-support` — the decoding Foxglove itself does — and the `/tick` JSON channel. So
the picture is also a check that the views a person opens are well-formed.

    python tools/record/view/view.py run.mcap --out frame.png [--at SECONDS | --tick N] [--window 40]

Without `--at` it shows the first tick with an event in the log (a danger, a fallback), or the
middle of the run. Needs the packages of requirements.txt.
"""

import argparse
import json
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

# The recording's Foxglove channels (MCAP topics are rooted names: "/" + the name).
SCENE, LANES, ACTIVE, CANDIDATES, PREDICTIONS, LOG, TICK = (
    "/" + n for n in ("scene", "scene/lanes", "active", "plan/candidates", "verdict/predictions", "log", "tick")
)
VIEWS = [SCENE, LANES, ACTIVE, CANDIDATES, PREDICTIONS, LOG]


def rgba(c):
    return (c.r, c.g, c.b, c.a) if c is not None else (0.5, 0.5, 0.5, 1.0)


def yaw_of(q):
    return 2.0 * math.atan2(q.z, q.w)


def box(cube):
    p, s = cube.pose.position, cube.size
    th = yaw_of(cube.pose.orientation)
    c, n = math.cos(th), math.sin(th)
    pts = []
    for dx, dy in [(1, 1), (1, -1), (-1, -1), (-1, 1)]:
        lx, ly = dx * s.x / 2, dy * s.y / 2
        pts.append((p.x + c * lx - n * ly, p.y + n * lx + c * ly))
    return pts


def read(path):
    msgs = {v: [] for v in VIEWS}
    ticks = []
    schemas = set()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=VIEWS):
            schemas.add(schema.name)
            msgs[channel.topic].append((message.log_time, decoded))
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[TICK]):
            ticks.append((message.log_time, json.loads(message.data)))
    return msgs, ticks, schemas


def last_before(seq, t):
    best = None
    for lt, m in seq:
        if lt <= t:
            best = m
        else:
            break
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("file")
    ap.add_argument("--out", required=True)
    ap.add_argument("--at", type=float, help="scene time (s) of the moment shown")
    ap.add_argument("--tick", type=int, help="tick (sequence number) of the moment shown")
    ap.add_argument("--window", type=float, default=40.0, help="metres shown around the ego")
    a = ap.parse_args()

    msgs, ticks, schemas = read(a.file)
    if not msgs[SCENE] or not ticks:
        sys.exit(f"{a.file}: no /scene or /tick messages")
    t0 = ticks[0][0]
    # The axis is scene time: a lockstep recording runs faster than the wall clock.
    xs = [d.get("scene_time_s", (lt - t0) / 1e9) for lt, d in ticks]

    def scene_s(lt):
        best = xs[0]
        for (tl_, _), x in zip(ticks, xs):
            if tl_ <= lt:
                best = x
        return best
    if a.tick is not None:
        t = next((lt for lt, d in ticks if d.get("tick") == a.tick), None)
        if t is None:
            sys.exit(f"{a.file}: no tick {a.tick}")
    elif a.at is not None:
        # --at is scene time: the first tick at or after it.
        t = next((lt for lt, d in ticks if d.get("scene_time_s", 0.0) >= a.at), ticks[-1][0])
    elif msgs[LOG]:
        t = msgs[LOG][0][0]
    else:
        t = ticks[len(ticks) // 2][0]

    fig, (ax, tl) = plt.subplots(2, 1, figsize=(9, 10), gridspec_kw={"height_ratios": [3, 1]})
    lanes = last_before(msgs[LANES], t)
    scene = last_before(msgs[SCENE], t)
    ego = None
    for e in (lanes.entities if lanes else []):
        for line in e.lines:
            ax.plot([p.x for p in line.points], [p.y for p in line.points], color=rgba(line.color), lw=1)
    for e in scene.entities:
        for cube in e.cubes:
            ax.add_patch(Polygon(box(cube), closed=True, color=rgba(cube.color)))
        if e.id == "ego" and e.cubes:
            ego = e.cubes[0].pose.position
    for topic, lw in [(PREDICTIONS, 1.0), (CANDIDATES, 1.0), (ACTIVE, 2.5)]:
        m = last_before(msgs[topic], t)
        for e in (m.entities if m else []):
            for line in e.lines:
                ax.plot([p.x for p in line.points], [p.y for p in line.points],
                        color=rgba(line.color), lw=lw * max(line.thickness / 0.12, 0.5))
    if ego is not None:
        ax.set_xlim(ego.x - a.window / 2, ego.x + a.window * 1.5)
        ax.set_ylim(ego.y - a.window * 0.75, ego.y + a.window * 0.75)
    ax.set_aspect("equal")
    first_log = last_before(msgs[LOG], t)
    what = f" — {first_log.message}" if first_log is not None else ""
    ax.set_title(f"{a.file.split('/')[-1]}, scene time {scene_s(t):.1f} s{what}\n"
                 "lanes (grey, route blue), vehicles (ego green), the monitor's predictions (yellow; red: danger), "
                 "candidates (cyan), trajectory sent (green; red: a stop)", fontsize=8)
    ax.set_xlabel("x (m, scene frame)")


    # Only the episode of the moment shown: scene time starts again with each episode.
    i = max(k for k, (lt, _) in enumerate(ticks) if lt <= t) if ticks[0][0] <= t else 0
    lo = i
    while lo > 0 and xs[lo - 1] <= xs[lo]:
        lo -= 1
    hi = i
    while hi + 1 < len(xs) and xs[hi + 1] >= xs[hi]:
        hi += 1
    t_lo, t_hi = ticks[lo][0], ticks[hi][0]
    ys = [d.get("source_to_active_ms") or 0.0 for _, d in ticks]
    tl.plot(xs[lo:hi + 1], ys[lo:hi + 1], lw=0.8, color="tab:blue", label="scene → trajectory sent (ms)")
    for lt, log in msgs[LOG]:
        if not t_lo <= lt <= t_hi:
            continue
        tl.axvline(scene_s(lt), color="tab:red" if log.level >= 4 else "tab:orange", lw=0.6, alpha=0.6)
    tl.axvline(scene_s(t), color="black", lw=1.2, label="shown above")
    tl.set_xlabel("scene time (s); red/orange lines: /log events (danger, fallback, …)")
    tl.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"{a.out}: {len(ticks)} ticks, {sum(len(v) for v in msgs.values())} Foxglove messages; "
          f"schemas {sorted(schemas)}")


if __name__ == "__main__":
    main()
