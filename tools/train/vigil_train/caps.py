"""Constants of the wire contract (interfaces/src/caps.rs) and the dataset field table
(services/model/src/dataset.rs). Kept in one place; `model.json` and the shard loader check
against them."""

import numpy as np

MAX_AGENTS = 64
HISTORY = 21
HORIZON = 80
DT = 0.1
MAX_LANE_POINTS = 1024
MAX_OBSTACLES = 32
MAX_ROUTE = 64
MODES = 6
MAX_SV = 32
MODEL_AGENTS = 1 + MAX_SV
SV_RADIUS = 60.0
HIDDEN = 64
HEADS = 4
MODEL_LANES = 256
MODEL_ROUTE = 64
MODEL_OBSTACLES = 16
K_AA = 8
K_LA = 16
K_OBS = 4
AGENT_ATTR = 5
LANE_ATTR = 8
ROUTE_ATTR = 5
AA_RADIUS = 50.0
LA_RADIUS = 30.0
OBS_RADIUS = 30.0
CHUNK = 5
CHUNKS = HORIZON // CHUNK

N, H, T, K, D = MODEL_AGENTS, HISTORY, HORIZON, MODES, HIDDEN
L, R, O = MODEL_LANES, MODEL_ROUTE, MODEL_OBSTACLES

# name -> (numpy dtype, per-sample shape), in file order (dataset.rs INPUT_FIELDS).
INPUT_FIELDS = {
    "origin": (np.float32, (2,)),
    "num_agents": (np.uint32, ()),
    "num_lanes": (np.uint32, ()),
    "num_route": (np.uint32, ()),
    "num_obstacles": (np.uint32, ()),
    "agent_index": (np.int32, (N,)),
    "agent_id": (np.uint32, (N,)),
    "agent_xy": (np.float32, (N, H, 2)),
    "agent_valid": (np.float32, (N, H)),
    "agent_yaw": (np.float32, (N,)),
    "agent_attr": (np.float32, (N, AGENT_ATTR)),
    "agent_mask": (np.float32, (N,)),
    "aa_index": (np.int32, (N, K_AA)),
    "la_index": (np.int32, (N, K_LA)),
    "obs_index": (np.int32, (N, K_OBS)),
    "lane_xy": (np.float32, (L, 2)),
    "lane_dir": (np.float32, (L, 2)),
    "lane_attr": (np.float32, (L, LANE_ATTR)),
    "lane_mask": (np.float32, (L,)),
    "route_xy": (np.float32, (R, 2)),
    "route_dir": (np.float32, (R, 2)),
    "route_attr": (np.float32, (R, ROUTE_ATTR)),
    "route_mask": (np.float32, (R,)),
    "obs_xy": (np.float32, (O, 2)),
    "obs_yaw": (np.float32, (O,)),
    "obs_size": (np.float32, (O, 2)),
    "obs_mask": (np.float32, (O,)),
}
TARGET_FIELDS = {
    "fut_xy": (np.float32, (N, T, 2)),
    "fut_valid": (np.float32, (N, T)),
}
META_FIELD = ("meta", np.uint32, (4,))

ALL_FIELDS = dict(INPUT_FIELDS)
ALL_FIELDS.update(TARGET_FIELDS)
ALL_FIELDS[META_FIELD[0]] = (META_FIELD[1], META_FIELD[2])

# The fields the network reads (the counts, ids and origin are bookkeeping).
MODEL_FIELDS = [
    "agent_xy", "agent_valid", "agent_yaw", "agent_attr", "agent_mask",
    "aa_index", "la_index", "obs_index",
    "lane_xy", "lane_dir", "lane_attr", "lane_mask",
    "route_xy", "route_dir", "route_attr", "route_mask",
    "obs_xy", "obs_yaw", "obs_size", "obs_mask",
]

# Lane flags / enums (interfaces/src/enums.rs).
LANE_ROUTE, LANE_INTERSECTION, LANE_END, LANE_STOP_LINE = 1, 2, 4, 8
LIGHT_NONE, LIGHT_GREEN, LIGHT_YELLOW, LIGHT_RED = 0, 1, 2, 3
KIND_LANE, KIND_CONNECTOR, KIND_CROSSWALK, KIND_SHOULDER = 0, 1, 2, 3
AGENT_VEHICLE, AGENT_PEDESTRIAN, AGENT_CYCLIST, AGENT_UNKNOWN = 0, 1, 2, 3
