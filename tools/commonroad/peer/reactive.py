#!/usr/bin/env python3
"""Closed-loop peer baseline: CommonRoad's reactive planner (commonroad-reactive-planner) on scenario files.

    python reactive.py --out DIR [--timing FILE.json] SCENE.xml...

For each scene: the first planning problem (first in ``planning_problem_dict`` iteration order) is driven
closed loop by ``commonroad_rp.reactive_planner.ReactivePlanner`` with its default configuration
(``ReactivePlannerConfiguration()``: 6 s horizon at 0.1 s, replanning every 3 steps, BMW 320i = vehicle
type 2), set up as in the package's own example (route + reference path with
``create_initial_ref_path``, curvilinear frame with ``create_coordinate_system``). The ego executes the
planned states; the other vehicles replay their recording (they do not react). What the ego drove is
written as a CommonRoad solution file ``DIR/<benchmark_id>.xml`` (KS, BMW_320i, SM1; positions at the
vehicle centre, at the scenario's integer time steps).

See README.md beside this file for the two workarounds (CLCS exception, time steps above 0.25 s).
"""

import argparse
import copy
import json
import logging
import math
import os
import sys
import time
import traceback
from typing import List, Optional

import numpy as np

from commonroad.common.file_reader import CommonRoadFileReader
from commonroad.common.solution import (CommonRoadSolutionWriter, CostFunction, PlanningProblemSolution,
                                        Solution, VehicleModel, VehicleType)
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.obstacle import DynamicObstacle
from commonroad.scenario.state import CustomState, InitialState, KSState
from commonroad.scenario.trajectory import Trajectory

from commonroad_rp.reactive_planner import ReactivePlanner
from commonroad_rp.state import ReactivePlannerState
from commonroad_rp.utility.config import ReactivePlannerConfiguration
from commonroad_rp.utility.utils_coordinate_system import (CoordinateSystem, create_coordinate_system,
                                                           create_initial_ref_path)

try:  # the exceptions commonroad-clcs >= 2025 raises where the planner expects None
    from commonroad_clcs.pycrccosy import (CurvilinearProjectionDomainLateralError,
                                           CurvilinearProjectionDomainLongitudinalError)
    _CLCS_DOMAIN_ERRORS = (CurvilinearProjectionDomainLongitudinalError, CurvilinearProjectionDomainLateralError)
except ImportError:  # older commonroad-clcs returned None / raised ValueError
    _CLCS_DOMAIN_ERRORS = (ValueError,)

EGO_TWIN_M = 0.5         # a recorded vehicle this close to the initial state (and EGO_TWIN_RAD in heading) at the
EGO_TWIN_RAD = 0.5       # initial step is the ego's own recording: removed, as vigil's closed loop does
PLAN_DT = 0.1            # the planner's default time step; scenes at another step are replayed on 0.1 s sub-steps
STOP_DECEL = 3.0         # m/s^2, the comfortable stop after the planner finds no feasible trajectory
TIME_LIMIT_S = 60.0      # only for scenes with neither a goal time nor a recording to end the run
LEAD_INS = [(5.0, 1.0), (10.0, 1.0), (5.0, 0.25), (10.0, 0.1), (3.0, 1.0)]  # (m, point spacing m), workaround 3
_EPS = 1e-9


# ---------------------------------------------------------------------------------------------------------------
# Workaround (1): a curvilinear sample beyond the reference path must be infeasible, not an exception
# ---------------------------------------------------------------------------------------------------------------
class DomainSafeCoordinateSystem(CoordinateSystem):
    """The planner's CoordinateSystem whose ``convert_to_cartesian_coords`` returns None outside the projection
    domain, as ``ReactivePlanner._check_kinematics`` expects ("Out of projection domain" -> sample infeasible).
    commonroad-clcs 2025.2 raises CurvilinearProjectionDomainLongitudinalError ('Longitudinal coordinate outside
    of curvilinear projection domain') there instead, which ends the whole planning call."""

    domain_rejections = 0

    def convert_to_cartesian_coords(self, s, d, *args, **kwargs):
        try:
            return super().convert_to_cartesian_coords(s, d, *args, **kwargs)
        except _CLCS_DOMAIN_ERRORS:
            self.domain_rejections += 1
            return None


def _projects(cosys, xy) -> bool:
    try:
        cosys.convert_to_curvilinear_coords(float(xy[0]), float(xy[1]))
        return True
    except Exception:  # noqa: BLE001 - CartesianProjectionDomainError (clcs 2025) / ValueError (older)
        return False


def make_coordinate_system(scenario, planning_problem, b: float):
    """Route + reference path + curvilinear frame exactly as the package's helpers build them, then the
    domain-safe conversion above (same object, same C++ frame; only the Python method differs).

    Workaround (3), only where needed: the planner's state is the REAR AXLE, b behind the initial position, but the
    route (and so the reference path) may begin at the start of the lanelet the vehicle centre is on, less than b
    behind it (USA_Peach-4_8_T-1: 0.65 m). ``_compute_initial_states`` then fails with
    CartesianProjectionDomainError ('x and/or y coordinate outside of Cartesian projection domain'). In that case
    the package's reference path gets a short straight lead-in along its first metre before it is handed to
    create_coordinate_system. The spline smoothing of create_coordinate_system reacts to the lead-in's point spacing
    (one of them, 10 m at 0.5 m, left a hole in the projection domain at the ego), so the candidates in
    LEAD_INS are tried in order and the first whose frame projects both the centre and the rear axle is kept.
    Returns (coordinate system, metres of lead-in added)."""
    ref_path = np.asarray(create_initial_ref_path(scenario.lanelet_network, planning_problem), dtype=float)
    init = planning_problem.initial_state
    centre = np.asarray(init.position, float)
    rear = centre - b * np.array([math.cos(init.orientation), math.sin(init.orientation)])
    cosys = create_coordinate_system(ref_path)
    added = 0.0
    if not (_projects(cosys, rear) and _projects(cosys, centre)):
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref_path, axis=0), axis=1))])
        j = min(max(1, int(np.searchsorted(arc, 1.0))), len(ref_path) - 1)
        h = ref_path[j] - ref_path[0]
        h = h / max(float(np.linalg.norm(h)), 1e-9)
        for length, spacing in LEAD_INS:
            back = np.arange(length, 1e-9, -spacing)
            candidate = create_coordinate_system(np.vstack([ref_path[0] - np.outer(back, h), ref_path]))
            if _projects(candidate, rear) and _projects(candidate, centre):
                cosys, added = candidate, float(length)
                break
    cosys.__class__ = DomainSafeCoordinateSystem
    return cosys, added


# ---------------------------------------------------------------------------------------------------------------
# Workaround (2): scenes whose step is not 0.1 s are replayed on 0.1 s sub-steps
# ---------------------------------------------------------------------------------------------------------------
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _obstacle_states(obs):
    states = [obs.initial_state]
    if obs.prediction is not None and isinstance(obs.prediction, TrajectoryPrediction):
        states += list(obs.prediction.trajectory.state_list)
    return states


def _interp_obstacle_state(s0, s1, u):
    p = (1.0 - u) * np.asarray(s0.position, dtype=float) + u * np.asarray(s1.position, dtype=float)
    th = s0.orientation + u * _wrap(s1.orientation - s0.orientation)
    out = {"position": p, "orientation": th}
    v0, v1 = getattr(s0, "velocity", None), getattr(s1, "velocity", None)
    if v0 is not None and v1 is not None:
        out["velocity"] = (1.0 - u) * v0 + u * v1
    return out


def substep_scenario(scenario, t0: float):
    """A copy of ``scenario`` at dt = 0.1 s whose time step n is the time t0 + n * 0.1 s (t0 = the planning
    problem's initial time). Recorded vehicles are linearly interpolated (position, orientation along the shorter
    arc, velocity) between their recorded states; a vehicle exists on exactly the sub-steps inside its recording."""
    dt = scenario.dt
    sub = copy.deepcopy(scenario)
    for obs in list(sub.dynamic_obstacles):
        sub.remove_obstacle(obs)
    for obs in scenario.dynamic_obstacles:
        states = [s for s in _obstacle_states(obs) if getattr(s, "time_step", None) is not None]
        if not states:
            continue
        steps = np.array([int(s.time_step) for s in states])
        times = steps * dt
        n_first = max(0, math.ceil((times[0] - t0) / PLAN_DT - 1e-6))
        n_last = math.floor((times[-1] - t0) / PLAN_DT + 1e-6)
        if n_last < n_first:
            continue
        new_states = []
        for n in range(n_first, n_last + 1):
            tau = t0 + n * PLAN_DT
            i = int(np.searchsorted(times, tau - 1e-9, side="right")) - 1
            i = min(max(i, 0), len(states) - 1)
            if i == len(states) - 1 or abs(tau - times[i]) < 1e-9:
                vals = _interp_obstacle_state(states[i], states[i], 0.0)
            else:
                u = (tau - times[i]) / (times[i + 1] - times[i])
                vals = _interp_obstacle_state(states[i], states[i + 1], min(max(u, 0.0), 1.0))
            new_states.append((n, vals))
        n0, v0 = new_states[0]
        init = InitialState(time_step=n0, position=v0["position"], orientation=v0["orientation"],
                            velocity=v0.get("velocity", 0.0), acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
        prediction = None
        if len(new_states) > 1:
            traj_states = [CustomState(time_step=n, **vals) for n, vals in new_states[1:]]
            prediction = TrajectoryPrediction(Trajectory(new_states[1][0], traj_states), obs.obstacle_shape)
        sub.add_objects(DynamicObstacle(obs.obstacle_id, obs.obstacle_type, obs.obstacle_shape, init, prediction))
    sub.dt = PLAN_DT
    return sub


# ---------------------------------------------------------------------------------------------------------------
# From the planner's states (rear axle, planner grid) to solution states (vehicle centre, scenario steps)
# ---------------------------------------------------------------------------------------------------------------
def to_centre(state: ReactivePlannerState, b: float, time_step: int) -> KSState:
    """ReactivePlannerState positions are at the REAR AXLE (commonroad_rp/state.py; the planner shifts the
    initial state by -b and its collision check by +b). CommonRoad solutions and the drivability checker's KS
    model use the vehicle centre (rear axle = position - b*(cos, sin)(orientation)). Same shift as the package's
    own ``ReactivePlannerState.shift_state_to_center``."""
    th = float(state.orientation)
    return KSState(time_step=int(time_step),
                   position=np.array([state.position[0] + b * math.cos(th), state.position[1] + b * math.sin(th)]),
                   steering_angle=float(state.steering_angle), velocity=float(state.velocity), orientation=th)


def _hermite(p0, p1, m0, m1, u):
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1)


def interp_rear(s0: ReactivePlannerState, s1: ReactivePlannerState, u: float, h: float) -> ReactivePlannerState:
    """Rear-axle state at fraction u of a driven sub-step of length h: cubic Hermite position with the rear axle's
    velocity vectors (v * heading) as tangents, linear orientation / speed / steering angle. Exact at u = 0, 1."""
    if u <= 1e-12:
        return s0
    if u >= 1.0 - 1e-12:
        return s1
    p0, p1 = np.asarray(s0.position, float), np.asarray(s1.position, float)
    m0 = h * s0.velocity * np.array([math.cos(s0.orientation), math.sin(s0.orientation)])
    m1 = h * s1.velocity * np.array([math.cos(s1.orientation), math.sin(s1.orientation)])
    return ReactivePlannerState(
        time_step=s0.time_step, position=_hermite(p0, p1, m0, m1, u),
        orientation=s0.orientation + u * (s1.orientation - s0.orientation),
        velocity=(1 - u) * s0.velocity + u * s1.velocity,
        steering_angle=(1 - u) * s0.steering_angle + u * s1.steering_angle,
        acceleration=(1 - u) * (s0.acceleration or 0.0) + u * (s1.acceleration or 0.0), yaw_rate=0.0)


class Timeline:
    """Maps the driven planner states onto scenario time steps and applies the goal / end tests there.

    native (scenario dt == 0.1 s): planner step == scenario step.
    substep: planner step n is time t0 + n * 0.1 s; scenario step k is time k * dt; the solution states at the
    scenario steps are interpolated between the driven 0.1 s states (exactly the driven states when dt is a
    multiple of 0.1 s)."""

    def __init__(self, dt: float, native: bool, k0: int, b: float, goal, end_step: Optional[int]):
        self.dt, self.native, self.k0, self.b, self.goal, self.end_step = dt, native, k0, b, goal, end_step
        self.t0 = k0 * dt
        self.driven: List[ReactivePlannerState] = []
        self.out: List[KSState] = []
        self.goal_reached = False
        self.ended = False

    def _tau(self, n):
        return self.t0 + n * PLAN_DT

    def _emit(self, st: KSState) -> bool:
        self.out.append(st)
        if self.goal.is_reached(st):
            self.goal_reached = True
            return True
        if self.end_step is not None and st.time_step >= self.end_step:
            self.ended = True
            return True
        return False

    def push(self, state: ReactivePlannerState) -> bool:
        """Add the next driven planner state; True when the run is over (goal reached or end step reached)."""
        self.driven.append(state)
        if self.native:
            return self._emit(to_centre(state, self.b, state.time_step))
        if len(self.driven) == 1:
            return self._emit(to_centre(state, self.b, self.k0))
        s0, s1 = self.driven[-2], self.driven[-1]
        n0 = len(self.driven) - 2
        ta, tb = self._tau(n0), self._tau(n0 + 1)
        k = self.out[-1].time_step + 1
        while k * self.dt <= tb + 1e-9:
            u = (k * self.dt - ta) / PLAN_DT
            if self._emit(to_centre(interp_rear(s0, s1, min(max(u, 0.0), 1.0), PLAN_DT), self.b, k)):
                return True
            k += 1
        return False


# ---------------------------------------------------------------------------------------------------------------
# Comfortable stop after "no feasible trajectory"
# ---------------------------------------------------------------------------------------------------------------
def comfortable_stop(current: ReactivePlannerState, path: List[ReactivePlannerState], decel: float, a_max: float,
                     wheelbase: float):
    """States every 0.1 s of a stop at ``decel`` (more if the path is too short, at most a_max) along the rear-axle
    path of the last planned trajectory from the current state on. Orientation and steering angle are taken from the
    path at the same arc length, so the motion stays kinematically consistent. With no last trajectory the stop runs
    along the arc of the current steering angle (KS model with constant steering)."""
    v0 = float(current.velocity)
    if v0 <= 0.01:
        return []
    pts = [np.asarray(current.position, float)]
    th = [float(current.orientation)]
    dl = [float(current.steering_angle)]
    for st in path:
        p = np.asarray(st.position, float)
        if np.linalg.norm(p - pts[-1]) > 1e-6:
            pts.append(p)
            th.append(float(st.orientation))
            dl.append(float(st.steering_angle))
    th = list(np.unwrap(th))
    s = [0.0]
    for i in range(1, len(pts)):
        s.append(s[-1] + float(np.linalg.norm(pts[i] - pts[i - 1])))
    need = v0 * v0 / (2.0 * decel)
    if s[-1] < need + 1.0:  # extend along the arc of the last steering angle
        kappa = math.tan(dl[-1]) / wheelbase
        ds = 0.5
        while s[-1] < need + 1.0:
            t_mid = th[-1] + 0.5 * ds * kappa
            pts.append(pts[-1] + ds * np.array([math.cos(t_mid), math.sin(t_mid)]))
            th.append(th[-1] + ds * kappa)
            dl.append(dl[-1])
            s.append(s[-1] + ds)
    a = min(max(decel, v0 * v0 / (2.0 * max(s[-1], 1e-6))), a_max)
    s, P, th, dl = np.array(s), np.array(pts), np.array(th), np.array(dl)
    out = []
    j = 0
    t_stop = v0 / a
    while True:
        j += 1
        t = min(j * PLAN_DT, t_stop)
        v = 0.0 if j * PLAN_DT >= t_stop else max(v0 - a * t, 0.0)
        dist = v0 * t - 0.5 * a * t * t
        x = np.interp(dist, s, P[:, 0])
        y = np.interp(dist, s, P[:, 1])
        out.append(ReactivePlannerState(time_step=current.time_step + j, position=np.array([x, y]),
                                        orientation=float(np.interp(dist, s, th)), velocity=v,
                                        steering_angle=float(np.interp(dist, s, dl)),
                                        acceleration=-a if v > 0 else 0.0, yaw_rate=0.0))
        if v <= 0.0:
            return out


# ---------------------------------------------------------------------------------------------------------------
# One scene
# ---------------------------------------------------------------------------------------------------------------
def remove_ego_twin(scenario, pp) -> Optional[int]:
    """Removes the recorded vehicle that IS the ego and returns its id, with the rule of vigil's
    ``Scenario::remove_ego_twin`` (tools/commonroad/src/scenario.rs): the first dynamic obstacle in file order with a
    state at the planning problem's initial step within EGO_TWIN_M of its position and EGO_TWIN_RAD of its heading.
    highD, inD, MONA and some ZAM conversions keep the vehicle the planning problem was cut from; left in, it
    overlaps the ego at every step and the planner finds no collision-free sample at all."""
    init = pp.initial_state
    k = int(init.time_step)
    p0 = np.asarray(init.position, float)
    for obs in scenario.dynamic_obstacles:
        for st in _obstacle_states(obs):
            if getattr(st, "time_step", None) is None or int(st.time_step) != k:
                continue
            if (float(np.linalg.norm(np.asarray(st.position, float) - p0)) <= EGO_TWIN_M
                    and abs(_wrap(float(st.orientation) - float(init.orientation))) <= EGO_TWIN_RAD):
                scenario.remove_obstacle(obs)
                return int(obs.obstacle_id)
    return None


def _end_steps(scenario, pp):
    rec_end = None
    for obs in scenario.dynamic_obstacles:
        last = max(int(s.time_step) for s in _obstacle_states(obs) if getattr(s, "time_step", None) is not None)
        rec_end = last if rec_end is None else max(rec_end, last)
    goal_end = None
    for st in pp.goal.state_list:
        ts = getattr(st, "time_step", None)
        if ts is not None:
            end = int(ts.end) if hasattr(ts, "end") else int(ts)
            goal_end = end if goal_end is None else max(goal_end, end)
    return rec_end, goal_end


def write_solution(out_dir, bid, scenario, pp_id, states: List[KSState], wall_s, processor):
    traj = Trajectory(initial_time_step=states[0].time_step, state_list=states)
    pps = PlanningProblemSolution(planning_problem_id=pp_id, vehicle_model=VehicleModel.KS,
                                  vehicle_type=VehicleType.BMW_320i, cost_function=CostFunction.SM1,
                                  trajectory=traj)
    sol = Solution(scenario.scenario_id, [pps], computation_time=float(wall_s), processor_name=processor)
    CommonRoadSolutionWriter(sol).write_to_file(output_path=out_dir, filename=f"{bid}.xml", overwrite=True)
    return os.path.join(out_dir, f"{bid}.xml")


def run_scene(path: str, out_dir: str, args, processor: str) -> dict:
    rec = {"benchmark_id": None, "file": path, "planning_problem_id": None, "stop": None, "goal_reached": False,
           "steps": 0, "wall_s": None, "plan_calls": 0, "plan_ms_mean": None, "plan_ms_max": None, "error": None,
           "dt": None, "mode": None, "ego_twin": None, "initial_step": None, "final_step": None, "end_step": None,
           "no_feasible_step": None, "no_feasible_detail": None, "fallback_steps": 0, "clcs_domain_rejections": 0,
           "ref_path_lead_in_m": 0.0, "mode_switch_fix": bool(args.mode_switch_fix), "mode_switch_recomputed": 0,
           "standstill_workaround": 0, "solution": None}
    plan_times = []
    timeline = None
    cosys = None
    t_loop = None
    try:
        scenario, pps = CommonRoadFileReader(path).open()
        # The file's own benchmarkID names the solution (commonroad-io rewrites an id outside
        # its grammar, e.g. ZAM-Ramp-1_1-T-1 -> ZAM_ZAMRamp11T1-1; vigil names files by the raw one).
        import xml.etree.ElementTree as _ET
        raw_id = _ET.parse(path).getroot().get("benchmarkID") or str(scenario.scenario_id)
        rec["benchmark_id"] = bid = raw_id
        pp = next(iter(pps.planning_problem_dict.values()))
        rec["planning_problem_id"] = pp.planning_problem_id
        dt = float(scenario.dt)
        rec["dt"] = dt
        k0 = int(pp.initial_state.time_step)
        rec["initial_step"] = k0
        native = abs(dt - PLAN_DT) < 1e-9
        rec["mode"] = "native" if native else "substep"

        if not args.keep_ego_twin:
            rec["ego_twin"] = remove_ego_twin(scenario, pp)
        rec_end, goal_end = _end_steps(scenario, pp)
        candidates = [(goal_end, "goal_time_over"), (rec_end, "recording_end")]
        candidates = [c for c in candidates if c[0] is not None]
        if candidates:
            end_step, end_reason = min(candidates, key=lambda c: c[0])  # tie -> goal_time_over (listed first)
        else:
            end_step, end_reason = k0 + int(round(TIME_LIMIT_S / dt)), "time_limit"
        rec["end_step"] = end_step

        t_loop = time.perf_counter()
        # the planner's own copies: ReactivePlannerState.create_from_initial_state edits the initial state in place
        plan_pp = copy.deepcopy(pp)
        if native:
            plan_scenario = scenario
        else:
            plan_scenario = substep_scenario(scenario, k0 * dt)
            plan_pp.initial_state.time_step = 0
        if getattr(plan_pp.initial_state, "yaw_rate", None) is None:
            plan_pp.initial_state.yaw_rate = 0.0

        config = ReactivePlannerConfiguration()          # the dataclass defaults
        config.debug.multiproc = bool(args.multiproc)    # debug setting only: same trajectories, no 6 forks per call
        config.debug.logging_level = "ERROR"
        config.update(scenario=plan_scenario, planning_problem=plan_pp)
        config.planning_problem_set = pps
        freq = config.planning.replanning_frequency
        b = config.vehicle.wb_rear_axle

        cosys, rec["ref_path_lead_in_m"] = make_coordinate_system(plan_scenario, plan_pp, b)
        planner = ReactivePlanner(config)
        planner.set_reference_path(coordinate_system=cosys)

        timeline = Timeline(dt, native, k0, b, pp.goal, end_step)
        planner.record_state_and_input(planner.x_0)
        done = timeline.push(planner.x_0)
        optimal = None
        cur_idx = 0
        stop = None
        cl_low = False  # mode of the curvilinear state the planner starts from (plan() computes the first one
        # before it sets its low-velocity mode, i.e. in high-velocity form)
        while not done:
            current_count = len(planner.record_state_list) - 1
            if current_count % freq == 0:
                planner.set_desired_velocity(current_speed=planner.x_0.velocity)
                t0 = time.perf_counter()
                if args.mode_switch_fix:
                    low = planner.x_0.velocity < config.planning.low_vel_mode_threshold
                    if planner.x_0_cl is None or low != cl_low:
                        # lateral curvilinear state in the wrong representation: let the planner recompute it
                        # from the Cartesian state in the mode plan() is about to use
                        planner._low_vel_mode = low
                        planner.x_0_cl = planner._compute_initial_states(planner.x_0)
                        rec["mode_switch_recomputed"] += 1
                try:
                    result = planner.plan()
                except TypeError as e:
                    # Workaround (4): at standstill (v <= 0.05) with no kinematically feasible sample, plan() builds
                    # its standstill trajectory and then dies formatting a log line ('{relative_costs:.3f}' with
                    # relative_costs None): "unsupported format string passed to NoneType.__format__". The result
                    # it meant to return is that standstill trajectory.
                    if "NoneType.__format__" not in str(e) or planner.x_0.velocity > 0.05:
                        raise
                    result = planner._create_output(planner._compute_standstill_trajectory())
                    rec["standstill_workaround"] += 1
                finally:
                    plan_times.append(time.perf_counter() - t0)
                cl_low = planner._low_vel_mode
                if not result:
                    stop = "no_feasible"
                    rec["no_feasible_step"] = timeline.out[-1].time_step
                    # the planner's own counters, for its last (densest) sampling level
                    rec["no_feasible_detail"] = {
                        "v": round(float(planner.x_0.velocity), 3),
                        "samples": int(planner.total_count_samples),
                        "infeasible_kinematics": int(planner.infeasible_count_kinematics),
                        "infeasible_collision": int(planner.infeasible_count_collision),
                        "kinematic_reasons": {k: int(v) for k, v in planner.infeasible_reason_dict.items()}}
                    last_path = optimal[0].state_list[cur_idx + 1:] if optimal is not None else []
                    for st in comfortable_stop(planner.record_state_list[-1], last_path, args.stop_decel,
                                               config.vehicle.a_max, config.vehicle.wheelbase):
                        rec["fallback_steps"] += 1
                        if timeline.push(st):
                            break
                    break
                optimal = result
                cur_idx = 1
            else:
                cur_idx = 1 + current_count % freq
            st = optimal[0].state_list[cur_idx]
            planner.record_state_and_input(st)
            planner.reset(initial_state_cart=st, initial_state_curv=(optimal[1][cur_idx], optimal[2][cur_idx]),
                          collision_checker=planner.collision_checker, coordinate_system=planner.coordinate_system)
            done = timeline.push(st)
        if stop is None:
            stop = "goal" if timeline.goal_reached else end_reason
        rec["stop"] = stop
    except Exception as e:  # noqa: BLE001 - a scene that throws must not stop the run
        msg = f"{type(e).__name__}: {e}".strip().replace("\n", " ")
        rec["stop"] = f"error: {msg}"
        rec["error"] = msg
        if args.verbose:
            traceback.print_exc()
    if cosys is not None:
        rec["clcs_domain_rejections"] = int(getattr(cosys, "domain_rejections", 0))
    if t_loop is not None:
        rec["wall_s"] = round(time.perf_counter() - t_loop, 4)
    rec["plan_calls"] = len(plan_times)
    if plan_times:
        rec["plan_ms_mean"] = round(1000.0 * float(np.mean(plan_times)), 2)
        rec["plan_ms_max"] = round(1000.0 * float(np.max(plan_times)), 2)
    if timeline is not None and timeline.out:
        rec["goal_reached"] = bool(timeline.goal_reached)
        rec["final_step"] = timeline.out[-1].time_step
        rec["steps"] = timeline.out[-1].time_step - timeline.out[0].time_step
        # a goal met by the initial state gives a one-state solution (nothing to drive); an error before the first
        # step gives none
        if len(timeline.out) >= 2 or timeline.goal_reached:
            try:
                rec["solution"] = write_solution(out_dir, rec["benchmark_id"], scenario, rec["planning_problem_id"],
                                                 timeline.out, rec["wall_s"], processor)
            except Exception as e:  # noqa: BLE001
                msg = f"writing solution: {type(e).__name__}: {e}"
                rec["error"] = msg if rec["error"] is None else rec["error"] + "; " + msg
                if not rec["stop"].startswith("error"):
                    rec["stop"] = f"error: {msg}"
    return rec


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def scene_line(r):
    return (f"{r['benchmark_id'] or os.path.basename(r['file']):<32} pp={r['planning_problem_id']} "
            f"dt={r['dt']} {r['mode'] or '-'} steps={r['steps']} goal={'yes' if r['goal_reached'] else 'no'} "
            f"stop={r['stop']} wall={_fmt(r['wall_s'], '.2f')}s calls={r['plan_calls']} "
            f"plan_ms mean={_fmt(r['plan_ms_mean'], '.1f')} max={_fmt(r['plan_ms_max'], '.1f')}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Run commonroad-reactive-planner closed loop on CommonRoad scenes "
                                             "and write CommonRoad solution files.")
    ap.add_argument("--out", required=True, help="directory for the solution files DIR/<benchmark_id>.xml")
    ap.add_argument("--timing", help="write the per-scene records (list of objects) to this JSON file")
    ap.add_argument("--stop-decel", type=float, default=STOP_DECEL,
                    help="deceleration (m/s^2) of the stop after 'no feasible trajectory' (default %(default)s)")
    ap.add_argument("--multiproc", action="store_true",
                    help="use the planner's multiprocessing kinematic check (config.debug.multiproc; 6 workers)")
    ap.add_argument("--keep-ego-twin", action="store_true",
                    help="keep a recorded vehicle that coincides with the ego's initial state (by default it is "
                         "removed as the ego's own recording, like vigil's closed loop does)")
    ap.add_argument("--mode-switch-fix", action="store_true",
                    help="at a replanning step where the planner switches between its high- and low-velocity mode "
                         "(v below planning.low_vel_mode_threshold = 4 m/s), recompute the curvilinear start state "
                         "from the Cartesian one in the new mode instead of reusing the last plan's (whose lateral "
                         "derivatives are per second in one mode and per metre in the other). Off: the example loop")
    ap.add_argument("-v", "--verbose", action="store_true", help="print tracebacks of scenes that throw")
    ap.add_argument("scenes", nargs="+", metavar="SCENE.xml")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    logging.getLogger("RP_LOGGER").setLevel(logging.ERROR)
    # commonroad-io's writer names the processor itself ("auto"), as for a benchmark upload.
    processor = "auto"

    records = []
    for path in args.scenes:
        r = run_scene(path, args.out, args, processor)
        records.append(r)
        print(scene_line(r), flush=True)
        if args.timing:  # rewritten after every scene, so a long run can be watched / survives a kill
            with open(args.timing, "w") as f:
                json.dump(records, f, indent=1)
    n_err = sum(1 for r in records if r["error"])
    n_goal = sum(1 for r in records if r["goal_reached"])
    n_nf = sum(1 for r in records if r["stop"] == "no_feasible")
    print(f"scenes: {len(records)}  errors: {n_err}  goal_reached: {n_goal}  no_feasible: {n_nf}  "
          f"solutions: {sum(1 for r in records if r['solution'])}", flush=True)
    return 1 if n_err else 0


if __name__ == "__main__":
    sys.exit(main())
