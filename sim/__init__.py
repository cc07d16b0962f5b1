"""Closed-loop simulation of the certified design (paper Section IV).

Public API::

    from sim import (SimError, reference, Reference, control_law, baseline_gains, ClosedLoop, RunResult,
                     prepare, run_sweep, simulate_batch, write_outputs, torque_floor, reachability, reach_times,
                     Point, points)

``python -m sim [SPEC] --out DIR [--cert CERT.json]`` runs every controller × trajectory × parameter case of any
arm (:mod:`sim.cases`).
"""

from .cases import Point, points
from .closedloop import ClosedLoop, RunResult, output_grid
from .controllers import LAWS, ControlLaw, baseline_gains, control_law
from .errors import SimError
from .metrics import in_certified_box, peak_torque, reach_times, reachability, run_metrics, run_name, torque_floor
from .sweep import Setup, Sweep, prepare, references, run_sweep, simulate_batch, write_outputs
from .trajectories import Reference, end_effector, reference, world_path

__all__ = [
    "SimError", "Reference", "reference", "world_path", "end_effector",
    "ControlLaw", "LAWS", "control_law", "baseline_gains",
    "ClosedLoop", "RunResult", "output_grid", "Point", "points",
    "reach_times", "reachability", "peak_torque", "torque_floor", "in_certified_box", "run_name", "run_metrics",
    "Setup", "Sweep", "prepare", "references", "run_sweep", "simulate_batch", "write_outputs",
]
