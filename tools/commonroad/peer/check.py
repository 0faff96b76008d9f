#!/usr/bin/env python3
"""KS feasibility of CommonRoad solution files, with the drivability checker.

    python check.py SOLUTION_DIR SCENE.xml...

For each scene the solution file is SOLUTION_DIR/<benchmark_id>.xml (benchmark_id = the scenario's benchmarkID);
failing that, the only file in SOLUTION_DIR whose name contains the benchmark ID (e.g. the writer's default
``solution_KS2:SM1:<benchmark_id>:2020a.xml``). It is read with CommonRoadSolutionReader and checked with
``commonroad_dc.feasibility.solution_checker.solution_feasible(solution, scenario.dt, planning_problem_set)``: every
transition between consecutive trajectory states must be reachable by the solution's vehicle model (KS here) with
admissible inputs. Only feasibility is checked (no collision, road or goal test).

Prints one line per scene, ``<benchmark_id>  feasible: yes|no ...`` with the first infeasible step, and a summary.
Exit code: 0 if every scene's solution is feasible, 1 otherwise (also for a missing or unreadable file),
2 on usage errors. Independent of reactive.py: it checks any planner's solution files.
"""

import argparse
import glob
import os
import sys

from commonroad.common.file_reader import CommonRoadFileReader
from commonroad.common.solution import CommonRoadSolutionReader
from commonroad_dc.feasibility.solution_checker import solution_feasible


def find_solution(sol_dir, bid):
    exact = os.path.join(sol_dir, f"{bid}.xml")
    if os.path.isfile(exact):
        return exact
    hits = [p for p in glob.glob(os.path.join(glob.escape(sol_dir), "*.xml")) if bid in os.path.basename(p)]
    return hits[0] if len(hits) == 1 else None


def _cause(e):
    msgs = []
    while e is not None and len(msgs) < 4:
        text = str(e).strip().splitlines()
        msgs.append(f"{type(e).__name__}: {text[0] if text else ''}")
        e = e.__cause__ or e.__context__
    return " <- ".join(msgs)


def check_scene(sol_dir, scene_path):
    """Returns (feasible, line)."""
    try:
        scenario, pps = CommonRoadFileReader(scene_path).open()
    except Exception as e:  # noqa: BLE001
        return False, f"{os.path.basename(scene_path)}  feasible: no  (scene unreadable: {_cause(e)})"
    bid = str(scenario.scenario_id)
    path = find_solution(sol_dir, bid)
    if path is None:
        # An id outside CommonRoad's grammar (e.g. ZAM-Ramp-1_1-T-1) is rewritten by
        # commonroad-io; the file's own benchmarkID is what a solution writer names it by.
        import xml.etree.ElementTree as ET
        raw = ET.parse(scene_path).getroot().get("benchmarkID", "")
        path = find_solution(sol_dir, raw) if raw else None
    if path is None:
        return False, f"{bid}  feasible: no  (no solution file {bid}.xml in {sol_dir})"
    try:
        solution = CommonRoadSolutionReader.open(path)
    except Exception as e:  # noqa: BLE001
        return False, f"{bid}  feasible: no  (solution unreadable: {_cause(e)})"
    parts = []
    all_ok = True
    for pps_ in solution.planning_problem_solutions:
        pid = pps_.planning_problem_id
        traj = pps_.trajectory
        n = len(traj.state_list)
        head = (f"pp {pid} {pps_.vehicle_model.name}/{pps_.vehicle_type.name} states={n} "
                f"steps {traj.initial_time_step}..{traj.final_state.time_step}")
        if pid not in pps.planning_problem_dict:
            all_ok = False
            parts.append(f"{head}: planning problem {pid} not in the scene")
            continue
        if n == 1:  # nothing driven (e.g. the goal held at the initial state): no transition to check
            parts.append(f"{head} (one state: no transition to check)")
            continue
        single = type(solution)(solution.scenario_id, [pps_])
        try:
            res = solution_feasible(single, scenario.dt, pps)
            feasible, inputs, _ = res[pid]
        except Exception as e:  # noqa: BLE001 - FeasibilityException / SolutionCheckerException: not feasible
            all_ok = False
            parts.append(f"{head}: checker raised {_cause(e)}")
            continue
        if feasible:
            parts.append(head)
        else:
            all_ok = False
            m = len(inputs.state_list)  # inputs up to and including the first transition that failed
            k = traj.state_list[m].time_step if m < n else traj.final_state.time_step
            parts.append(f"{head}: first infeasible step {k} (transition {k - 1} -> {k})")
    if not parts:
        return False, f"{bid}  feasible: no  (solution has no planning problem solution)"
    return all_ok, f"{bid}  feasible: {'yes' if all_ok else 'no'}  " + "; ".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Check CommonRoad solution files for KS feasibility "
                                             "(commonroad_dc solution_feasible).")
    ap.add_argument("solution_dir", metavar="SOLUTION_DIR")
    ap.add_argument("scenes", nargs="+", metavar="SCENE.xml")
    args = ap.parse_args(argv)  # exits 2 on usage errors
    if not os.path.isdir(args.solution_dir):
        ap.print_usage(sys.stderr)
        print(f"check.py: error: {args.solution_dir} is not a directory", file=sys.stderr)
        return 2
    n_ok = 0
    for scene in args.scenes:
        ok, line = check_scene(args.solution_dir, scene)
        n_ok += ok
        print(line, flush=True)
    print(f"checked: {len(args.scenes)}  feasible: {n_ok}  infeasible: {len(args.scenes) - n_ok}", flush=True)
    return 0 if n_ok == len(args.scenes) else 1


if __name__ == "__main__":
    sys.exit(main())
